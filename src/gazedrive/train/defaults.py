"""The constants behind `gazedrive train`'s options: the tasks, each task's defaults, the bounds.

Defaults differ by task. RoadSal gets the paper's values (section 2.3): SGD, lr 1e-3,
momentum 0.9, Keras decay 0.005, batch 300. The paper gives no hyper-parameters for the
drivers or Net1; all three drivers (Model1/2/3) share ours: Adam, lr 1e-3, batch 64; Net1
trains with Adam, lr 3e-3, batch 64.
"""

from __future__ import annotations

from typing import Any

from gazedrive.models.attention import INPUT_KINDS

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
# bf16: the tasks whose bf16 runs matched fp32's within fp32's own seed-to-seed spread.
# RoadSal: validation loss equal to 1e-4 after 3 epochs (benchmarks/train.py), ×2–3 faster.
# The drivers: benchmarks/precision.py --seeds 5 --dagger on the racing oracle's data
# (BENCHMARKS.md, 2026-12-21): validation MSE, closed-loop reward and laps, before and after
# DAgger, paired by seed, all within fp32's spread, ×1.6 faster per epoch. (An earlier check
# on the pursuit oracle's data had one bf16 seed of three whose last hidden layer died;
# fp32's drivers run on 2–9 of those 10 units too.) Net1 and SalFCN are not validated.
BF16_AUTO_TASKS = ("roadsal", "driver")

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
