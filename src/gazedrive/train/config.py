"""TrainConfig: every option of `gazedrive train`, validated, resolved and saved as config.json.

The fields and their help are TrainOptions' (gazedrive.train.options), the task defaults and
bounds gazedrive.train.defaults'; this module checks a configuration and fills one in.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from typing import Any

import torch

from gazedrive.models.attention import TRAINING_ONLY_FUSIONS
from gazedrive.train.defaults import (
    TASK_DEFAULTS,
    TASKS,
)
from gazedrive.train.options import TrainOptions
from gazedrive.train.precision import resolve_precision


@dataclass(frozen=True)
class TrainConfig(TrainOptions):
    def __post_init__(self) -> None:
        # Each field's own bounds (choices, positive, range, open ends) are its metadata's,
        # checked by StageConfig before this; here only the rules across fields.
        if self.optimizer != "keras_sgd" and self.decay != 0:
            raise ValueError("decay applies to optimizer keras_sgd only")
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


# The options that name a folder: saved absolute, so a run's config.json (and a resume, a
# DAgger run or an evaluation built on it) means the same folders from any working directory.
PATH_OPTIONS = ("data", "roadsal", "net1", "net2", "salfcn", "init")


def absolute_paths(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` with each folder option (:data:`PATH_OPTIONS`) made absolute."""
    return {
        k: os.path.abspath(v) if k in PATH_OPTIONS and isinstance(v, str) and v else v
        for k, v in values.items()
    }


def resolve_config(task: str, data: str, **options: Any) -> TrainConfig:
    """Fill options left as None with the task's defaults; resolve precision and threads;
    make the folder options absolute."""
    if task not in TASK_DEFAULTS:
        raise ValueError(f"task must be one of {', '.join(TASKS)}, got {task!r}")
    given = {k: v for k, v in options.items() if v is not None}
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(given) - names)
    if unknown:
        raise ValueError(f"unknown training option(s): {', '.join(unknown)}")
    values = absolute_paths({**TASK_DEFAULTS[task], **given, "task": task, "data": str(data)})
    device = "cuda" if torch.cuda.is_available() else "cpu"
    values["threads"] = int(values.get("threads") or torch.get_num_threads())
    # Checked first (a bad --threads or --precision is refused by name), then auto is
    # decided on the validated thread count.
    config = TrainConfig(**{"precision": "auto", **values})
    precision = resolve_precision(task, config.precision, device, config.threads)
    return dataclasses.replace(config, precision=precision)
