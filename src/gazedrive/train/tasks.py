"""The three things `gazedrive train` can fit: RoadSal, a driver (Model1/2/3), Net1.

A task loads its fit / validation tensors, builds the module to train, and defines
``per_sample(model, batch)``: a dict of per-sample values whose ``"loss"`` entry is the
training objective (its batch mean is the paper's loss), and ``batch(data, indices)``: the
tensors of those samples. The loop turns them into gradients, validation means and metrics;
the task also names the model saved as the run's weights.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from gazedrive.data import datasets
from gazedrive.data.frames import MODEL_SIZE, frames_to_input, history_index
from gazedrive.data.reader import DatasetReader
from gazedrive.data.rowcache import DiskRows
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.models import losses
from gazedrive.models.attention import (
    NET_INPUTS,
    TRAINING_ONLY_FUSIONS,
    attention_map,
    map_floor,
)
from gazedrive.models.autotasksal import AutoTaskSal, Net1
from gazedrive.models.driver import Driver, normalise_speed
from gazedrive.models.io import ATTENTION_FILE, WEIGHTS_FILE, load_model, save_model
from gazedrive.models.roadsal import RoadSal, RoadSalConfig
from gazedrive.models.salfcn import SalFCN
from gazedrive.train.config import TrainConfig
from gazedrive.train.driver_inputs import (
    ATTENTION_BATCH,
    attention_row_bytes,
    driver_config,
    driver_input,
    precompute_attention,
    precompute_attention_on_disk,
)
from gazedrive.train.net2 import load_net2

FRAME_BYTES = MODEL_SIZE * MODEL_SIZE * 3  # one uint8 frame as the models see it
DRIVING_ROW_BYTES = FRAME_BYTES + 4 * 3 + 4 + 4  # + actions, speed, episode id


def model_input(frames: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    x = frames_to_input(frames)
    return x if dtype == torch.float32 else x.to(dtype)


class Task:
    """Shared plumbing; subclasses set ``module``, ``saved``, ``fit_data``, ``val_data``."""

    module: nn.Module  # what the optimizer trains (may hold frozen parts)
    saved: nn.Module  # what weights.safetensors holds
    fit_data: dict[str, datasets.Column]  # tensors, or DiskRows read batch by batch
    val_data: dict[str, datasets.Column]
    cache: Path | None = None  # the row cache folder when the data is read from disk
    data_loading: dict[str, Any]  # config.json's record of that choice
    resolved: dict[str, Any]  # config values the task resolved (e.g. the salmaps hash)
    metric_keys: tuple[str, ...] = ("loss",)  # the keys per_sample returns
    frame_shape: list[int]  # raw frames (H, W, 3) as the camera renders them
    hud_rows: int
    camera: str  # "top" or "hood": what closed-loop driving must render for this model

    def _read_dataset_info(self, reader: DatasetReader) -> None:
        """What a run records of its dataset (meta/info.json): frames, HUD and camera."""
        info = reader.dataset_info
        self.frame_shape, self.hud_rows = list(info.frame_shape), info.hud_rows
        self.camera = info.camera

    def _choose_storage(
        self, config: TrainConfig, reader: DatasetReader, rows: int, row_bytes: int
    ) -> None:
        """In memory, or the row cache: by the arrays' size against --memory-budget-gb."""
        self.cache, self.data_loading = datasets.choose_storage(
            reader.root, rows * row_bytes, config.memory_budget_gb
        )

    def _load_driving_splits(
        self, config: TrainConfig, progress: bool, extra_row_bytes: int = 0
    ) -> None:
        """Frames and actions of the fit and validation episodes (drivers and Net1 share
        them); ``extra_row_bytes``: what the task adds per frame (maps, attention)."""
        reader = DatasetReader(config.data)
        self._read_dataset_info(reader)
        fit, val = datasets.split_episodes(reader, config.val_fraction, config.split_seed)
        self.episodes = {"fit": fit, "val": val}
        rows = datasets.episode_rows(reader, fit + val)
        self._choose_storage(config, reader, rows, DRIVING_ROW_BYTES + extra_row_bytes)
        self.fit_data = datasets.load_driving(reader, fit, progress, self.cache)
        self.val_data = datasets.load_driving(reader, val, progress, self.cache)

    def batch(
        self, data: dict[str, datasets.Column], indices: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """The samples ``indices`` of ``data`` (the fit or validation tensors)."""
        return datasets.take(data, indices)

    def per_sample(
        self, model: nn.Module, batch: dict[str, torch.Tensor], dtype: torch.dtype
    ) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def write_extra_files(self, run: Path) -> None:
        """Files beside the weights that the run needs at inference time."""

    def constants(self) -> dict[str, float]:
        """Fixed reference numbers logged with every epoch's metrics."""
        return {}


class RoadSalTask(Task):
    """RoadSal on the eq. 1 maps averaged to 48×48 (cosine loss, eq. 2)."""

    def make_module(self) -> nn.Module:
        return RoadSal()

    def __init__(self, config: TrainConfig, progress: bool = False) -> None:
        reader = DatasetReader(config.data)
        self._read_dataset_info(reader)
        salmaps = SalmapsReader(reader.root, config.salmaps)
        fit, val = datasets.split_episodes(reader, config.val_fraction, config.split_seed)
        self.episodes = {"fit": fit, "val": val}
        size = RoadSalConfig().output_size
        rows = datasets.episode_rows(reader, fit + val)
        if config.include_aug:
            rows += datasets.crop_rows(salmaps, fit)
        self._choose_storage(config, reader, rows, FRAME_BYTES + 4 * size * size)
        self.fit_data = datasets.load_saliency(
            reader, salmaps, fit, size, config.include_aug, progress, self.cache
        )
        self.val_data = datasets.load_saliency(
            reader, salmaps, val, size, False, progress, self.cache
        )
        torch.manual_seed(config.seed)
        self.module = self.saved = self.make_module()
        self.resolved = {"salmaps": salmaps.hash}

    def per_sample(self, model, batch, dtype):
        predicted = model(model_input(batch["frames"], dtype))
        return {"loss": losses.cosine_loss(predicted, batch["targets"], reduction="none")}  # eq. 2


class SalFCNTask(RoadSalTask):
    """SalFCN on the same data as RoadSal (48×48 targets, the same crops), KLD − CC."""

    def make_module(self) -> nn.Module:
        return SalFCN()

    def per_sample(self, model, batch, dtype):
        log_density = model(model_input(batch["frames"], dtype))
        return {"loss": losses.kld_cc_loss(log_density, batch["targets"], reduction="none")}


class DriverTask(Task):
    def __init__(self, config: TrainConfig, progress: bool = False) -> None:
        self.kind, self.fusion = config.input, config.fusion
        self.attention: nn.Module | None = None
        extra = 8 * config.history if config.history > 1 else 0  # the stacks' row index
        if self.kind in NET_INPUTS:
            self.attention = self._attention_net(config)
            extra += attention_row_bytes(self.attention)
        elif self.kind == "gaze":
            extra += 2 * 96 * 96  # float16 maps
        self._load_driving_splits(config, progress, extra)
        self.floor = map_floor(
            config.input, config.fusion, config.roadsal_floor, config.fusion_floor
        )
        self.resolved: dict[str, Any] = {}
        if self.attention is not None:
            self._precompute_attention()
        elif self.kind == "gaze":  # the true gaze maps: in the loss, or beside the frame
            reader = DatasetReader(config.data)
            salmaps = SalmapsReader(reader.root, config.salmaps)
            for name, data in (("fit", self.fit_data), ("val", self.val_data)):
                data["gaze"] = datasets.load_gaze_maps(
                    reader, salmaps, self.episodes[name], 96, progress, self.cache
                )
            self.resolved = {"salmaps": salmaps.hash}
        self.history = config.history
        if config.history > 1:  # each sample's stacked frames, by row index (oldest first)
            for data in (self.fit_data, self.val_data):
                rows = history_index(data["episode"].numpy(), config.history, config.history_stride)
                data["history"] = torch.from_numpy(rows)
        torch.manual_seed(config.seed)
        self.module = self.saved = Driver(driver_config(config))
        if config.init:  # DAgger rounds fine-tune the previous round's driver
            start = load_model(Path(config.init) / WEIGHTS_FILE)
            if not isinstance(start, Driver) or start.config != self.module.config:
                raise GazedriveError(
                    f"{Path(config.init) / WEIGHTS_FILE}: --init needs a driver of the same "
                    f"architecture ({self.module.config}), got {getattr(start, 'config', start)}"
                )
            self.module.load_state_dict(start.state_dict())
        self.speed_weight = config.speed_loss_weight
        self.coverage_weight, self.keep_min = config.coverage_weight, config.gaze_keep_min
        self.gaze_reg_weight, self.gaze_reg_beta = config.gaze_reg_weight, config.gaze_reg_beta
        if config.speed_head:
            self.metric_keys = (*self.metric_keys, "speed_loss")
        if self.fusion == "coverage-loss":
            self.metric_keys = (*self.metric_keys, "coverage_loss")
        if self.fusion == "gaze-reg":
            self.metric_keys = (*self.metric_keys, "gaze_reg_loss")

    def _attention_net(self, config: TrainConfig) -> nn.Module:
        """The frozen RoadSal / Net1 / SalFCN of --input roadsal / autotasksal / salfcn."""
        source = Path(
            {"roadsal": config.roadsal, "autotasksal": config.net1}.get(self.kind, config.salfcn)
        )
        expected = {"roadsal": RoadSal, "autotasksal": Net1, "salfcn": SalFCN}[self.kind]
        attention = load_model(source / WEIGHTS_FILE)
        if not isinstance(attention, expected):
            raise GazedriveError(
                f"{source / WEIGHTS_FILE}: holds a {type(attention).__name__}; "
                f"--input {self.kind} needs a {expected.__name__} run"
            )
        return attention

    def _precompute_attention(self) -> None:
        """The attention net's low-resolution output for every frame (on disk, into the
        row cache, when the frames are there)."""
        for name, data in (("fit", self.fit_data), ("val", self.val_data)):
            if self.cache is not None and isinstance(data["frames"], DiskRows):
                data["attn"] = precompute_attention_on_disk(
                    self.attention, data["frames"], self.episodes[name], self.cache, ATTENTION_BATCH
                )
            else:
                data["attn"] = precompute_attention(
                    self.attention, data["frames"], ATTENTION_BATCH, data["episode"]
                )

    metric_keys = ("loss", "mse_steer", "mse_gas", "mse_brake")

    def batch(self, data, indices):
        """With a frame history, ``frames`` (and ``attn``) come as (B, K, ...): each sample's
        K stacked frames, gathered by the precomputed row index."""
        if self.history == 1:
            return datasets.take(data, indices)
        per_row = {k: v for k, v in data.items() if k not in ("history", "frames", "attn")}
        out = datasets.take(per_row, indices)
        rows = data["history"].index_select(0, indices)
        for key in ("frames", "attn"):
            if key in data:
                picked = data[key].index_select(0, rows.reshape(-1))
                out[key] = picked.reshape(*rows.shape, *data[key].shape[1:])
        return out

    def per_sample(self, model, batch, dtype):
        x = driver_input(batch, self.kind, self.floor, self.fusion).to(dtype)
        keep = None
        if self.fusion == "gaze-dropout":
            keep = losses.gaze_keep(self.training_map(batch), self.keep_min).to(dtype)
        predicted, speed, coverage, features = model.predict(x, batch["speed"], keep)
        sq = losses.per_action_mse(predicted, batch["actions"], reduction="none")
        out = {
            "loss": losses.action_mse(predicted, batch["actions"], reduction="none"),  # eq. 4
            "mse_steer": sq[:, 0],
            "mse_gas": sq[:, 1],
            "mse_brake": sq[:, 2],
        }
        # With an auxiliary loss, "loss" (the training objective) is the action MSE plus the
        # weighted auxiliary terms; Table 1 reads the mse_* keys.
        if speed is not None:
            out["speed_loss"] = losses.speed_loss(
                speed, normalise_speed(batch["speed"]), reduction="none"
            )
            out["loss"] = out["loss"] + self.speed_weight * out["speed_loss"]
        if coverage is not None:
            out["coverage_loss"] = losses.coverage_loss(coverage, self.training_map(batch), "none")
            out["loss"] = out["loss"] + self.coverage_weight * out["coverage_loss"]
        if self.fusion == "gaze-reg":  # GABRIL: the last conv's own map toward the gaze map
            out["gaze_reg_loss"] = losses.gaze_reg_loss(
                features, self.training_map(batch), self.gaze_reg_beta, "none"
            )
            out["loss"] = out["loss"] + self.gaze_reg_weight * out["gaze_reg_loss"]
        return out

    def training_map(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The map the training-only fusions use, (B, 96, 96): the true gaze map, or the
        attention net's map of the (current) frame."""
        if "gaze" in batch:
            return batch["gaze"].float()
        attn = batch["attn"]
        if batch["frames"].ndim == 5:  # a frame history: the current frame's map
            attn = attn[:, -1]
        return attention_map(self.kind, attn, batch["frames"].shape[-3:-1])[:, 0]

    def write_extra_files(self, run: Path) -> None:
        if self.attention is not None and self.fusion not in TRAINING_ONLY_FUSIONS:
            save_model(run / ATTENTION_FILE, self.attention, {"input": self.kind})


class AutoTaskSalTask(Task):
    def __init__(self, config: TrainConfig, progress: bool = False) -> None:
        self._load_driving_splits(config, progress)
        net2 = load_net2(Path(config.net2))
        torch.manual_seed(config.seed)
        self.module = AutoTaskSal(Net1(), net2)
        self.saved = self.module.net1
        self.lambda1, self.lambda2, self.loss1 = config.lambda1, config.lambda2, config.loss1
        height = self.fit_data["frames"].shape[1]  # 96: kept share of the non-HUD rows
        self.visible_rows = height - round(self.hud_rows * height / self.frame_shape[0])
        self.resolved = {}
        self._net2_raw_mse = raw_mse(net2, self.val_data, config.eval_batch_size)

    def per_sample(self, model, batch, dtype):
        return model.losses(  # eqs. 3–5, per sample
            model_input(batch["frames"], dtype),
            batch["actions"],
            self.lambda1,
            self.lambda2,
            self.loss1,
            speed=batch["speed"],
            visible_rows=self.visible_rows,
            reduction="none",
        )

    metric_keys = ("loss", "loss1", "loss2", "kept")

    def constants(self) -> dict[str, float]:
        return {"net2_raw_mse": self._net2_raw_mse}

    def write_extra_files(self, run: Path) -> None:
        save_model(run / "net2.safetensors", self.module.net2, {"role": "frozen Net2"})


@torch.inference_mode()
def raw_mse(driver: nn.Module, data: dict[str, datasets.Column], batch_size: int) -> float:
    """Net2's (Model1's) action MSE on raw frames: the reference LOSS2 is compared with."""
    total, n = 0.0, 0
    for start in range(0, datasets.data_size(data), batch_size):
        x = frames_to_input(data["frames"][start : start + batch_size])
        predicted = driver(x, data["speed"][start : start + batch_size])
        sq = losses.action_mse(predicted, data["actions"][start : start + batch_size], "none")
        total, n = total + float(sq.sum()), n + len(sq)
    return total / max(n, 1)


def make_task(config: TrainConfig, progress: bool = False) -> Task:
    cls = {
        "roadsal": RoadSalTask,
        "driver": DriverTask,
        "autotasksal": AutoTaskSalTask,
        "salfcn": SalFCNTask,
    }[config.task]
    return cls(config, progress)
