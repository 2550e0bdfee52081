"""TrainOptions: the fields of `gazedrive train`, each with its default, help and CLI metadata.

TrainConfig (gazedrive.train.config) adds their validation; the CLI builds its flags from
these fields' metadata.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gazedrive.config import StageConfig
from gazedrive.models.attention import FUSIONS
from gazedrive.models.losses import GAZE_REG_BETA, GAZE_REG_WEIGHT, LOSS1_KINDS
from gazedrive.train.defaults import (
    DEFAULT_LAMBDA1,
    DEFAULT_LAMBDA2,
    DEFAULT_ROADSAL_FLOOR,
    MAX_DECAY,
    MAX_LOSS_WEIGHT,
    MAX_LR,
    PRECISIONS,
    TASKS,
    TRAIN_INPUTS,
)
from gazedrive.train.schedules import OPTIMIZERS


@dataclass(frozen=True)
class TrainOptions(StageConfig):
    task: str = field(
        metadata={
            "help": "roadsal, driver, autotasksal or salfcn (the subcommand)",
            "choices": TASKS,
        }
    )
    data: str = field(metadata={"help": "dataset folder (from `gazedrive collect`)"})
    input: str = field(
        default="raw",
        metadata={
            "help": "raw frames (Model1), × RoadSal map (Model2), × Net1 map (Model3), "
            "× SalFCN map (the saliency model that beats the mean map); "
            "gaze: the dataset's true gaze maps (with coverage-loss, gaze-dropout or gaze-reg they shape "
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
            "gaze-dropout (dropout keeping more near the gaze), gaze-reg (GABRIL: the last "
            "conv activations' map pulled toward the gaze map); the last three use the map in "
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
            "range": (0, 1),
            "open": "high",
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
    gaze_reg_weight: float = field(
        default=GAZE_REG_WEIGHT,
        metadata={
            "help": "--fusion gaze-reg: weight λ of the gaze regulariser beside the action MSE "
            "(10, GABRIL's default)",
            "tasks": ("driver",),
            "range": (0, MAX_LOSS_WEIGHT),
        },
    )
    gaze_reg_beta: float = field(
        default=GAZE_REG_BETA,
        metadata={
            "help": "--fusion gaze-reg: softmax temperature β of the activation map (50, "
            "GABRIL's default; smaller: a sharper map)",
            "tasks": ("driver",),
            "range": (0, 1e6),
            "open": "low",
        },
    )
    gaze_keep_min: float = field(
        default=0.3,
        metadata={
            "help": "gaze dropout: the keep probability far from the gaze (1 at the gaze peak)",
            "tasks": ("driver",),
            "range": (0, 1),
            "open": "low",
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
    lr: float = field(
        default=1e-3, metadata={"help": "learning rate", "positive": True, "range": (None, MAX_LR)}
    )
    momentum: float = field(
        default=0.0, metadata={"help": "keras_sgd momentum", "range": (0, 1), "open": "high"}
    )
    decay: float = field(
        default=0.0,
        metadata={"help": "keras_sgd time decay: lr/(1+decay·step)", "range": (0, MAX_DECAY)},
    )
    seed: int = field(
        default=0,
        metadata={"help": "seed of the initial weights and batch order", "range": (0, None)},
    )
    val_fraction: float = field(
        default=0.2,
        metadata={
            "help": "share of non-test episodes for validation",
            "range": (0, 1),
            "open": "both",
        },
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
            "and it was validated (RoadSal, the drivers) and is timed faster, else fp32; the run "
            "saves fp32 or bf16",
            "choices": PRECISIONS,
            "default_text": "auto",
        },
    )
    channels_last: bool = field(
        default=True,
        metadata={"help": "use the channels_last memory layout (on CPU faster than NCHW)"},
    )
    threads: int = field(
        default=0,
        metadata={
            "help": "torch threads; the run saves the count used",
            "positive": True,
            "unset": 0,  # the default: not given, torch's own count (resolved at run time)
            "default_text": "torch's; torchrun sets 1",
        },
    )
    memory_budget_gb: float = field(
        default=0.0,
        metadata={
            "help": "training data up to this many GB (frames, targets, maps) is held in "
            "memory; a larger dataset is written once, episode by episode, to an uncompressed "
            "row cache (DATA/.cache/rows; for a read-only dataset $GAZEDRIVE_CACHE_DIR or "
            "~/.cache/gazedrive) and each batch is read from it: the same batches bit "
            "for bit, with memory bounded by the model and a batch, not the dataset; the "
            "run's config.json records the choice under data_loading",
            "range": (0, 1e6),  # up to a petabyte of rows: beyond any machine's memory
            "open": "low",
            "unset": 0,  # the default: decided at run time from the RAM available
            "metavar": "GB",
            "default_text": "half the RAM available at start",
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
            "positive": True,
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
            "range": (0, 1),
            "open": "high",
        },
    )
    eval_batch_size: int = field(
        default=64,
        metadata={
            # Measured on 2 AVX2 cores: the driver validates at 3,300 frames/s in batches of
            # 64, 2,200 in batches of 500 (its activations then outgrow the caches).
            "help": "validation batch",
            "positive": True,
        },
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
