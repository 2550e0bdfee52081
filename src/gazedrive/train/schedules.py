"""Optimizers, learning-rate decay and the bf16 compute copy used by the training loop.

``KerasSGD`` is SGD with the semantics of the Keras optimizer the paper used
(``SGD(lr=1e-3, momentum=0.9, decay=0.005)``): at update k (0-based) the rate is
``lr / (1 + decay·k)``, and the velocity carries the rate inside it —
``v ← momentum·v − lr_k·g``, ``p ← p + v`` — which differs from ``torch.optim.SGD`` (rate
applied after the momentum sum) as soon as the rate changes.

``ComputeCopy`` implements mixed precision with fp32 master weights: forward and backward
run on a bf16 copy of the model (oneDNN's native bf16 kernels on CPUs with AVX512-BF16 or
AMX), the gradients are cast back to fp32, the optimizer updates the fp32 master weights and
the copy is refreshed. The master weights are what is validated, checkpointed and saved.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable

import torch
from torch import nn

OPTIMIZERS = ("keras_sgd", "adam")


def keras_lr(lr: float, decay: float, iteration: int) -> float:
    """Keras' time-based decay: the rate of update ``iteration`` (0-based)."""
    return lr / (1.0 + decay * iteration)


class KerasSGD(torch.optim.Optimizer):
    """SGD with momentum and Keras' ``decay`` (see module docstring)."""

    def __init__(
        self,
        params: Iterable[torch.Tensor],
        lr: float = 1e-3,
        momentum: float = 0.9,
        decay: float = 0.0,
    ) -> None:
        if lr <= 0 or not 0 <= momentum < 1 or decay < 0:
            raise ValueError(
                f"need lr > 0, 0 ≤ momentum < 1, decay ≥ 0; got {lr}, {momentum}, {decay}"
            )
        super().__init__(params, {"lr": lr, "momentum": momentum, "decay": decay, "iterations": 0})

    @torch.no_grad()
    def step(self, closure=None):
        for group in self.param_groups:
            rate = keras_lr(group["lr"], group["decay"], group["iterations"])
            params = [p for p in group["params"] if p.grad is not None]
            if params:
                velocity = []
                for p in params:
                    state = self.state[p]
                    if "velocity" not in state:
                        state["velocity"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    velocity.append(state["velocity"])
                grads = [p.grad for p in params]
                torch._foreach_mul_(velocity, group["momentum"])
                torch._foreach_add_(velocity, grads, alpha=-rate)
                torch._foreach_add_(params, velocity)
            group["iterations"] += 1
        return None


def make_optimizer(
    name: str, params: Iterable[torch.Tensor], lr: float, momentum: float, decay: float
) -> torch.optim.Optimizer:
    if name == "keras_sgd":
        return KerasSGD(params, lr=lr, momentum=momentum, decay=decay)
    if name == "adam":
        return torch.optim.Adam(params, lr=lr, foreach=True)  # `decay` applies to keras_sgd only
    raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {name!r}")


class ComputeCopy:
    """The model the forward/backward pass runs on: the fp32 master itself, or a bf16 copy."""

    def __init__(self, master: nn.Module, dtype: torch.dtype = torch.float32) -> None:
        self.master = master
        self.dtype = dtype
        self.model = master if dtype == torch.float32 else copy.deepcopy(master).to(dtype)
        pairs = [(m, c) for m, c in zip(master.parameters(), self.model.parameters(), strict=True)]
        self._trainable = [(m, c) for m, c in pairs if m.requires_grad]
        self._all = pairs

    @property
    def is_copy(self) -> bool:
        return self.model is not self.master

    def zero_grad(self) -> None:
        for m, c in self._trainable:
            m.grad = None
            c.grad = None

    def grads_to_master(self) -> None:
        """fp32 gradients on the master parameters (zeros where backward gave none)."""
        for m, c in self._trainable:
            g = c.grad
            m.grad = (
                torch.zeros_like(m) if g is None else (g if g.dtype == m.dtype else g.to(m.dtype))
            )

    @torch.no_grad()
    def refresh(self) -> None:
        """Copy the master weights into the compute copy after an update (or a load)."""
        if self.is_copy:
            torch._foreach_copy_([c for _, c in self._all], [m for m, _ in self._all])
