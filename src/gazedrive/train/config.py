"""TrainConfig: every option of `gazedrive train`, resolved and saved as the run's config.json.

Defaults differ by task. RoadSal gets the paper's values (section 2.3): SGD, lr 1e-3,
momentum 0.9, Keras decay 0.005, batch 300. The paper gives no hyper-parameters for the
drivers or Net1; all three drivers (Model1/2/3) share ours: Adam, lr 1e-3, batch 64; Net1
trains with Adam, lr 3e-3, batch 64.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import torch

from gazedrive.config import StageConfig
from gazedrive.machine import native_bf16
from gazedrive.models.attention import FUSIONS, INPUT_KINDS, TRAINING_ONLY_FUSIONS
from gazedrive.models.losses import LOSS1_KINDS
from gazedrive.train.schedules import OPTIMIZERS

TASKS = ("roadsal", "driver", "autotasksal", "salfcn")
# The map sources a driver can be trained with: the attention nets, or the true gaze maps of
# the dataset's salmaps (with an input-time fusion: the perfect-gaze upper bound, which drives
# with the synthetic driver's map of the true state).
TRAIN_INPUTS = INPUT_KINDS
PRECISIONS = ("auto", "fp32", "bf16")

TASK_DEFAULTS: dict[str, dict[str, Any]] = {
    "roadsal": {
        "epochs": 20,
        "batch_size": 300,
        "optimizer": "keras_sgd",
        "lr": 1e-3,
        "momentum": 0.9,
        "decay": 0.005,
    },
    "driver": {
        "epochs": 20,
        "batch_size": 64,
        "optimizer": "adam",
        "lr": 1e-3,
        "momentum": 0.0,
        "decay": 0.0,
    },
    "autotasksal": {
        "epochs": 10,
        "batch_size": 64,
        "optimizer": "adam",
        # Net1 moves its attention from "keep all" towards the pixels Net2 needs; at 1e-3 Adam
        # needs thousands of steps to move the output bias, which small datasets do not have.
        "lr": 3e-3,
        "momentum": 0.0,
        "decay": 0.0,
    },
    # SalFCN (beyond the paper): Adam as current saliency models train; batch 64.
    "salfcn": {
        "epochs": 10,
        "batch_size": 64,
        "optimizer": "adam",
        "lr": 1e-3,
        "momentum": 0.0,
        "decay": 0.0,
    },
}

# Where `--precision auto` trains in bf16 (with fp32 master weights) on a CPU with native
# bf16: the tasks whose validation loss matched fp32 in benchmarks/train.py (RoadSal: equal
# to 1e-4 after 3 epochs, ×2–3 faster). The driver also trains ×2 faster in bf16 but its
# validation MSE moved by up to 8 % against fp32, so drivers and Net1 stay fp32 by default.
BF16_AUTO_TASKS = ("roadsal",)

# λ1, λ2 of eq. 5, chosen by the sweep in benchmarks/lambda_sweep.py (see train_readme).
DEFAULT_LAMBDA1 = 0.1
DEFAULT_LAMBDA2 = 1.0

# Model2's map floor. The default is the paper's pure product (floor 0), which is what the
# README's default-scale numbers use. On 10 episodes × 400 frames (8 epochs, one seed) a floor
# lifted Model2's val MSE from 0.060 (floor 0) to 0.041 (0.25) or 0.045 (0.5); Model1 0.032.
# It is a departure from the paper, so it stays an option (--roadsal-floor).
DEFAULT_ROADSAL_FLOOR = 0.0

# Upper bounds of the numeric options, beyond any setting that trains at all: an lr above 10
# or a Keras decay above 10 per step diverges or freezes the weights at once, and a loss
# weight above 1000 buries the action MSE (the losses are O(1)) or overflows in bf16.
MAX_LR = 10.0
MAX_DECAY = 10.0
MAX_LOSS_WEIGHT = 1000.0


@dataclass(frozen=True)
class TrainConfig(StageConfig):
    task: str = field(metadata={"help": "roadsal, driver or autotasksal (the subcommand)"})
    data: str = field(metadata={"help": "dataset folder (from `gazedrive collect`)"})
    input: str = field(
        default="raw",
        metadata={
            "help": "raw frames (Model1), × RoadSal map (Model2), × Net1 map (Model3), "
            "× SalFCN map (the saliency model that beats the mean map); "
            "gaze: the dataset's true gaze maps (with coverage-loss or gaze-dropout they shape "
            "training only; with the other fusions the driver is the perfect-gaze upper "
            "bound, given the synthetic gaze map of the true state when it drives)",
            "choices": TRAIN_INPUTS,
            "tasks": ("driver",),
        },
    )
    fusion: str = field(
        default="multiply",
        metadata={
            "help": "how the map enters the driver: multiply (the paper), floor (× α + "
            "(1 − α)·map), channel (a 4th input channel), two-stream (raw and × map, features "
            "averaged: AGIL), coverage-loss (an auxiliary loss on the conv activations), "
            "gaze-dropout (dropout keeping more near the gaze); the last two use the map in "
            "training only",
            "choices": FUSIONS,
            "tasks": ("driver",),
        },
    )
    fusion_floor: float = field(
        default=0.25,
        metadata={
            "help": "α of --fusion floor: the darkest the periphery gets",
            "tasks": ("driver",),
        },
    )
    coverage_weight: float = field(
        default=0.01,
        metadata={
            "help": "weight of the coverage loss beside the action MSE (0.01, the CGL "
            "reference code's default)",
            "tasks": ("driver",),
            "range": (0, MAX_LOSS_WEIGHT),
        },
    )
    gaze_keep_min: float = field(
        default=0.3,
        metadata={
            "help": "gaze dropout: the keep probability far from the gaze (1 at the gaze peak)",
            "tasks": ("driver",),
        },
    )
    roadsal: str | None = field(
        default=None,
        metadata={
            "help": "RoadSal run folder (--input roadsal)",
            "metavar": "RUN",
            "tasks": ("driver",),
        },
    )
    net1: str | None = field(
        default=None,
        metadata={
            "help": "AutoTaskSal run folder (--input autotasksal)",
            "metavar": "RUN",
            "tasks": ("driver",),
        },
    )
    salfcn: str | None = field(
        default=None,
        metadata={
            "help": "SalFCN run folder (--input salfcn: `gazedrive train salfcn`)",
            "metavar": "RUN",
            "tasks": ("driver",),
        },
    )
    net2: str | None = field(
        default=None,
        metadata={
            "help": "trained Model1 run folder (the frozen Net2)",
            "metavar": "RUN",
            "tasks": ("autotasksal",),
        },
    )
    salmaps: str | None = field(
        default=None,
        metadata={
            "help": "salmaps/<hash> folder to read (hash or prefix; a driver reads it for "
            "the true gaze maps); the run saves the hash used",
            "metavar": "HASH",
            "default_text": "the newest",
            "tasks": ("roadsal", "salfcn", "driver"),
        },
    )
    epochs: int = field(
        default=20, metadata={"help": "passes over the fit episodes", "positive": True}
    )
    batch_size: int = field(
        default=64, metadata={"help": "global batch, split across ranks", "positive": True}
    )
    optimizer: str = field(
        default="adam",
        metadata={
            "help": "keras_sgd: SGD with momentum and Keras time decay; adam: Adam",
            "choices": OPTIMIZERS,
        },
    )
    lr: float = field(default=1e-3, metadata={"help": "learning rate", "range": (None, MAX_LR)})
    momentum: float = field(default=0.0, metadata={"help": "keras_sgd momentum"})
    decay: float = field(
        default=0.0,
        metadata={"help": "keras_sgd time decay: lr/(1+decay·step)", "range": (0, MAX_DECAY)},
    )
    seed: int = field(
        default=0,
        metadata={"help": "seed of the initial weights and batch order", "range": (0, None)},
    )
    val_fraction: float = field(
        default=0.2, metadata={"help": "share of non-test episodes for validation"}
    )
    split_seed: int = field(
        default=0,
        metadata={
            "help": "seed of the episode split (keep it fixed across models)",
            "range": (0, None),
        },
    )
    precision: str = field(
        default="fp32",
        metadata={
            "help": "auto: bf16 compute with fp32 master weights where the CPU has native bf16 "
            "and it was validated (RoadSal), else fp32; the run saves fp32 or bf16",
            "choices": PRECISIONS,
            "default_text": "auto",
        },
    )
    channels_last: bool = field(
        default=True, metadata={"help": "channels_last memory layout (on CPU faster than NCHW)"}
    )
    threads: int = field(
        default=0,
        metadata={
            "help": "torch threads; the run saves the count used",
            "positive": True,
            "default_text": "torch's; torchrun sets 1",
        },
    )
    include_aug: bool = field(
        default=True,
        metadata={
            "help": "add the central-bias corner crops of the fit episodes (section 2.2)",
            "tasks": ("roadsal", "salfcn"),
        },
    )
    lambda1: float = field(
        default=DEFAULT_LAMBDA1,
        metadata={
            "help": "weight of LOSS1, mean attention (eq. 5; the choice of the λ sweep in "
            "benchmarks/lambda_sweep.py)",
            "tasks": ("autotasksal",),
            "range": (0, MAX_LOSS_WEIGHT),
        },
    )
    lambda2: float = field(
        default=DEFAULT_LAMBDA2,
        metadata={
            "help": "weight of LOSS2, action MSE (eq. 5)",
            "tasks": ("autotasksal",),
            "range": (None, MAX_LOSS_WEIGHT),
        },
    )
    loss1: str = field(
        default="mean",
        metadata={
            "help": "LOSS1: eq. 3's mean attention, or the text's mean of squares",
            "choices": LOSS1_KINDS,
            "tasks": ("autotasksal",),
        },
    )
    roadsal_floor: float = field(
        default=DEFAULT_ROADSAL_FLOOR,
        metadata={
            "help": "Model2: multiply by floor + (1 − floor)·map, the map ÷ its max (0: the "
            "paper's pure product, which blanks all but the salient blob; 0.25 keeps some "
            "context)",
            "tasks": ("driver",),
        },
    )
    eval_batch_size: int = field(
        default=500, metadata={"help": "validation batch", "positive": True}
    )
    world_size: int = field(
        default=1, metadata={"help": "data-parallel processes (set by torchrun)"}
    )
    speed_input: bool = field(
        default=False,
        metadata={
            "help": "also give the driver the car's measured speed (a frame with the HUD "
            "masked does not show it; conditional imitation learning feeds it to the FC part)",
            "tasks": ("driver",),
        },
    )
    speed_head: bool = field(
        default=False,
        metadata={
            "help": "auxiliary head predicting the speed from the image features, against "
            "inertia (Codevilla et al. 2019)",
            "tasks": ("driver",),
        },
    )
    speed_loss_weight: float = field(
        default=0.1,
        metadata={
            "help": "weight of the speed head's loss beside the action MSE",
            "tasks": ("driver",),
            "range": (0, MAX_LOSS_WEIGHT),
        },
    )
    history: int = field(
        default=1,
        metadata={
            "help": "frames the driver sees per step, stacked on the channels: the current "
            "one and history−1 earlier ones (1: the paper's single frame; 4 with stride 4 "
            "shows the last 0.24 s at 50 steps/s)",
            "positive": True,
            "tasks": ("driver",),
        },
    )
    history_stride: int = field(
        default=1,
        metadata={
            "help": "simulator steps between the stacked frames of --history",
            "positive": True,
            "tasks": ("driver",),
        },
    )
    select: str = field(
        default="best",
        metadata={
            "help": "which weights the run keeps: best on validation, or the last epoch's "
            "(DAgger rounds keep the last: their validation episodes are mostly the oracle's "
            "own states, which fine-tuning on the driver's states may not improve)",
            "choices": ("best", "last"),
        },
    )
    init: str | None = field(
        default=None,
        metadata={
            "help": "start from this driver run's weights (same architecture; DAgger rounds "
            "fine-tune this way)",
            "metavar": "RUN",
            "tasks": ("driver",),
        },
    )

    def __post_init__(self) -> None:
        checks = [
            (self.task in TASKS, f"task must be one of {', '.join(TASKS)}, got {self.task!r}"),
            (self.optimizer in OPTIMIZERS, f"optimizer must be one of {', '.join(OPTIMIZERS)}"),
            (self.select in ("best", "last"), f"select must be best or last, got {self.select!r}"),
            (self.precision in PRECISIONS, f"precision must be one of {', '.join(PRECISIONS)}"),
            (self.loss1 in LOSS1_KINDS, f"loss1 must be one of {', '.join(LOSS1_KINDS)}"),
            (self.epochs >= 1, f"epochs must be ≥ 1, got {self.epochs}"),
            (self.history >= 1, f"history must be ≥ 1, got {self.history}"),
            (self.history_stride >= 1, f"history_stride must be ≥ 1, got {self.history_stride}"),
            (self.batch_size >= 1, f"batch_size must be ≥ 1, got {self.batch_size}"),
            (self.eval_batch_size >= 1, "eval_batch_size must be ≥ 1"),
            (math.isfinite(self.lr) and self.lr > 0, f"lr must be > 0, got {self.lr}"),
            (self.lr <= MAX_LR, f"lr must be ≤ {MAX_LR:g}, got {self.lr}"),
            (self.seed >= 0 and self.split_seed >= 0, "seed and split_seed must be ≥ 0"),
            (0 <= self.momentum < 1, f"momentum must be in [0, 1), got {self.momentum}"),
            (
                0 <= self.decay <= MAX_DECAY,
                f"decay must be in [0, {MAX_DECAY:g}], got {self.decay}",
            ),
            (0 < self.val_fraction < 1, f"val_fraction must be in (0, 1), got {self.val_fraction}"),
            (self.lambda1 >= 0 and self.lambda2 > 0, "need lambda1 ≥ 0 and lambda2 > 0"),
            (
                max(self.lambda1, self.lambda2, self.speed_loss_weight, self.coverage_weight)
                <= MAX_LOSS_WEIGHT,
                f"loss weights (lambda1, lambda2, speed_loss_weight, coverage_weight) must be "
                f"≤ {MAX_LOSS_WEIGHT:g}",
            ),
            (
                0 <= self.roadsal_floor < 1,
                f"roadsal_floor must be in [0, 1), got {self.roadsal_floor}",
            ),
            (
                math.isfinite(self.speed_loss_weight) and self.speed_loss_weight >= 0,
                "speed_loss_weight must be a finite number ≥ 0",
            ),
            (
                self.optimizer == "keras_sgd" or self.decay == 0,
                "decay applies to optimizer keras_sgd only",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        self._check_fusion()
        if self.task == "driver" and self.input == "roadsal" and not self.roadsal:
            raise ValueError(
                "--input roadsal needs --roadsal RUN (a `gazedrive train roadsal` run)"
            )
        if self.task == "driver" and self.input == "autotasksal" and not self.net1:
            raise ValueError(
                "--input autotasksal needs --net1 RUN (a `gazedrive train autotasksal` run)"
            )
        if self.task == "driver" and self.input == "salfcn" and not self.salfcn:
            raise ValueError("--input salfcn needs --salfcn RUN (a `gazedrive train salfcn` run)")
        if self.task == "autotasksal" and not self.net2:
            raise ValueError(
                "autotasksal needs --net2 RUN (a trained Model1: `train driver --input raw`)"
            )

    def _check_fusion(self) -> None:
        checks = [
            (self.input in TRAIN_INPUTS, f"input must be one of {', '.join(TRAIN_INPUTS)}"),
            (self.fusion in FUSIONS, f"fusion must be one of {', '.join(FUSIONS)}"),
            (
                0.0 <= self.fusion_floor < 1.0,
                f"fusion_floor must be in [0, 1), got {self.fusion_floor}",
            ),
            (
                math.isfinite(self.coverage_weight) and self.coverage_weight >= 0,
                "coverage_weight must be a finite number ≥ 0",
            ),
            (
                0.0 < self.gaze_keep_min <= 1.0,
                f"gaze_keep_min must be in (0, 1], got {self.gaze_keep_min}",
            ),
            (
                self.fusion == "multiply" or self.input != "raw",
                f"--fusion {self.fusion} needs a map: --input roadsal, autotasksal, salfcn or gaze",
            ),
            (
                self.input != "gaze" or self.fusion in TRAINING_ONLY_FUSIONS or self.history == 1,
                "--input gaze with an input-time fusion (the perfect-gaze bound) takes one "
                "frame per sample: --history 1",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)


def resolve_config(task: str, data: str, **options: Any) -> TrainConfig:
    """Fill options left as None with the task's defaults; resolve precision and threads."""
    if task not in TASK_DEFAULTS:
        raise ValueError(f"task must be one of {', '.join(TASKS)}, got {task!r}")
    given = {k: v for k, v in options.items() if v is not None}
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(given) - names)
    if unknown:
        raise ValueError(f"unknown training option(s): {', '.join(unknown)}")
    values = {**TASK_DEFAULTS[task], **given, "task": task, "data": str(data)}
    device = "cuda" if torch.cuda.is_available() else "cpu"
    values["precision"] = resolve_precision(task, values.get("precision", "auto"), device)
    values["threads"] = int(values.get("threads") or torch.get_num_threads())
    return TrainConfig(**values)


def bf16_supported(device: str = "cpu") -> bool:
    """bf16 that is computed, not emulated: oneDNN reports bf16 support on any AVX-512 CPU
    (it emulates it there, and RoadSal then trained no faster than fp32), so on the CPU it
    also takes AVX512-BF16 or AMX in the CPU flags."""
    if device == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return bool(
        torch.backends.mkldnn.is_available()
        and torch.ops.mkldnn._is_mkldnn_bf16_supported()
        and native_bf16()
    )


def resolve_precision(task: str, precision: str, device: str = "cpu") -> str:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision == "auto":
        return "bf16" if task in BF16_AUTO_TASKS and bf16_supported(device) else "fp32"
    return precision
