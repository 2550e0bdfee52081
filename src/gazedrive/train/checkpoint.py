"""Per-epoch checkpoints: tensors in safetensors, everything else in JSON, no pickles.

``RUN/checkpoint/epoch_0003.safetensors`` holds the fp32 model weights (``model.*``) and the
optimizer's tensors (``optim.<param>.<name>``); ``RUN/checkpoint/epoch_0003.json`` holds the
epoch, the optimizer's scalar state and param groups, the RNG states, the best validation
result so far and the metrics history. The JSON is written last and is the commit point: a
kill at any moment leaves the previous complete checkpoint usable, and ``--resume`` loads
the newest epoch whose two files are both there. The two newest checkpoints are kept.
"""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from gazedrive.errors import GazedriveError
from gazedrive.io import TMP_PREFIX, atomic_path, write_json

CHECKPOINT_DIR = "checkpoint"
KEEP = 2


def checkpoint_paths(run: Path, epoch: int) -> tuple[Path, Path]:
    stem = run / CHECKPOINT_DIR / f"epoch_{epoch:04d}"
    return stem.with_suffix(".safetensors"), stem.with_suffix(".json")


def save_checkpoint(
    run: Path, epoch: int, tensors: dict[str, torch.Tensor], state: dict[str, Any]
) -> None:
    tensor_path, json_path = checkpoint_paths(run, epoch)
    contiguous = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    with atomic_path(tensor_path) as tmp:
        save_file(contiguous, str(tmp))
    write_json(json_path, {"epoch": epoch, **state})
    for old in sorted(_complete_epochs(run))[:-KEEP]:
        for path in checkpoint_paths(run, old):
            path.unlink(missing_ok=True)


def _complete_epochs(run: Path) -> list[int]:
    epochs = []
    for path in (run / CHECKPOINT_DIR).glob("epoch_*.json"):
        if path.name.startswith(TMP_PREFIX):
            continue
        try:
            epoch = int(path.stem.split("_")[1])
        except (IndexError, ValueError):
            continue
        if checkpoint_paths(run, epoch)[0].is_file():
            epochs.append(epoch)
    return epochs


def has_checkpoint(run: Path) -> bool:
    return bool(_complete_epochs(run))


def last_complete_epoch(run: Path) -> int | None:
    """The newest epoch whose checkpoint is whole (0 = the untrained one), None if none: how
    far a run got, which its weights.safetensors (written from epoch 0 on) does not tell."""
    return max(_complete_epochs(run), default=None)


def load_latest(run: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]] | None:
    """(tensors, state) of the newest complete checkpoint, or None when there is none."""
    epochs = sorted(_complete_epochs(run))
    if not epochs:
        return None
    tensor_path, json_path = checkpoint_paths(run, epochs[-1])
    try:
        state = json.loads(json_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise GazedriveError(f"{json_path}: unreadable checkpoint state ({exc})") from exc
    try:
        tensors = load_file(str(tensor_path))
    except (SafetensorError, OSError) as exc:
        raise GazedriveError(f"{tensor_path}: unreadable checkpoint tensors ({exc})") from exc
    return tensors, state


# --- optimizer state ----------------------------------------------------------------------


def optimizer_state(
    optimizer: torch.optim.Optimizer,
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Split ``optimizer.state_dict()`` into tensors (for safetensors) and JSON scalars."""
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for index, entry in sd["state"].items():
        for name, value in entry.items():
            if torch.is_tensor(value):
                tensors[f"optim.{index}.{name}"] = value
            else:
                scalars.setdefault(str(index), {})[name] = value
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def load_optimizer_state(
    optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], saved: dict[str, Any]
) -> None:
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("optim."):
            _, index, name = key.split(".", 2)
            state.setdefault(int(index), {})[name] = value
    for index, entry in saved["scalars"].items():
        state.setdefault(int(index), {}).update(entry)
    optimizer.load_state_dict({"state": state, "param_groups": saved["param_groups"]})


# --- RNG state ----------------------------------------------------------------------------


def rng_state() -> dict[str, Any]:
    """Every RNG a training step might touch, as JSON-able values."""
    np_state = np.random.get_state()
    state: dict[str, Any] = {
        "torch": torch.get_rng_state().tolist(),
        "python": [random.getstate()[0], list(random.getstate()[1]), random.getstate()[2]],
        "numpy": [np_state[0], np_state[1].tolist(), *map(_plain, np_state[2:])],
    }
    if torch.cuda.is_available():
        state["cuda"] = [s.tolist() for s in torch.cuda.get_rng_state_all()]
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    name, keys, *rest = state["numpy"]
    np.random.set_state((name, np.array(keys, dtype=np.uint32), *rest))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([torch.tensor(s, dtype=torch.uint8) for s in state["cuda"]])


def _plain(value: Any) -> Any:
    return value.item() if hasattr(value, "item") else value
