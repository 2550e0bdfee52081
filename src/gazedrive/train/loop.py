"""The one training loop behind `gazedrive train roadsal | driver | autotasksal`.

Per epoch: a seeded shuffle (a function of seed and epoch only), batches indexed straight
out of uint8 tensors, forward/backward on the compute copy (fp32, or bf16 with fp32 master
weights), gradient all-reduce across torchrun ranks, optimizer step; then validation with
the fp32 master weights, ``weights.safetensors`` replaced when validation improves, a
checkpoint, and one line in ``metrics.jsonl``. Epoch 0 of the metrics is the untrained
model. Resuming loads the newest checkpoint and replays the rest exactly.

Run folder::

    RUN/config.json            resolved TrainConfig (+ model architecture, episodes, versions)
    RUN/weights.safetensors    best-on-validation weights (metadata: model kind + config)
    RUN/attention.safetensors  Model2/3 only: the RoadSal / Net1 the driver was trained with
    RUN/net2.safetensors       autotasksal only: the frozen Net2
    RUN/checkpoint/epoch_NNNN.{safetensors,json}   the last two epochs (resume)
    RUN/metrics.jsonl          one JSON object per epoch (epoch 0 = before training)
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from gazedrive import machine
from gazedrive.config import ResumeRule, check_resume, option_names
from gazedrive.data import datasets
from gazedrive.data.folders import CONFIG_FILE  # one name for run and stage configs
from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_write, write_json
from gazedrive.models.io import WEIGHTS_FILE, save_model
from gazedrive.train import distributed
from gazedrive.train.checkpoint import (
    CHECKPOINT_DIR,
    has_checkpoint,
    load_latest,
    load_optimizer_state,
    optimizer_state,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from gazedrive.train.config import TrainConfig, absolute_paths
from gazedrive.train.distributed import DistContext
from gazedrive.train.options import TrainOptions
from gazedrive.train.precision import precision_record
from gazedrive.train.schedules import ComputeCopy, make_optimizer
from gazedrive.train.tasks import Task, make_task

METRICS_FILE = "metrics.jsonl"
RUN_FILES = (CONFIG_FILE, WEIGHTS_FILE, METRICS_FILE, "attention.safetensors", "net2.safetensors")


class Trainer:
    """A task, its optimizer and compute copy; ``train_step`` is the loop's hot path."""

    def __init__(self, config: TrainConfig, task: Task, ctx: DistContext | None = None) -> None:
        self.config, self.task = config, task
        self.ctx = ctx or DistContext()
        self.module = task.module
        if config.channels_last:
            self.module.to(memory_format=torch.channels_last)
        self.module.to(self.ctx.device)
        self.dtype = torch.bfloat16 if config.precision == "bf16" else torch.float32
        self.compute = ComputeCopy(self.module, self.dtype)
        self.params = [p for p in self.module.parameters() if p.requires_grad]
        self.optimizer = make_optimizer(
            config.optimizer, self.params, config.lr, config.momentum, config.decay
        )

    def _to_device(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        if self.ctx.device.type == "cpu":
            return batch
        return {k: v.to(self.ctx.device, non_blocking=True) for k, v in batch.items()}

    def train_step(self, indices: torch.Tensor) -> float:
        """One global batch: this rank's shard forward/backward, all-reduce, update.
        Returns the sum of the per-sample losses of this rank's shard."""
        local = datasets.shard(indices, self.ctx.rank, self.ctx.world)
        self.compute.zero_grad()
        total = 0.0
        if len(local):
            model = self.compute.model.train()
            out = self.task.per_sample(
                model, self._to_device(self.task.batch(self.task.fit_data, local)), self.dtype
            )
            loss_sum = out["loss"].sum()
            # Dividing by the global batch size makes the all-reduced sum the full-batch mean.
            (loss_sum / len(indices)).backward()
            total = float(loss_sum.detach())
        self.compute.grads_to_master()
        distributed.all_reduce_gradients(self.ctx, self.params, 1.0)
        self.optimizer.step()
        self.compute.refresh()
        return total

    @torch.inference_mode()
    def evaluate(self) -> dict[str, float]:
        """Validation means of every per-sample value, with the fp32 master weights."""
        data, size = self.task.val_data, datasets.data_size(self.task.val_data)
        mine = datasets.shard(torch.arange(size), self.ctx.rank, self.ctx.world)
        keys = self.task.metric_keys
        sums = torch.zeros(len(keys) + 1, dtype=torch.float64)
        model = self.module.eval()
        for idx in datasets.batch_indices(mine, self.config.eval_batch_size):
            out = self.task.per_sample(
                model, self._to_device(self.task.batch(data, idx)), torch.float32
            )
            sums[:-1] += torch.stack([out[k].double().sum().cpu() for k in keys])
        sums[-1] = len(mine)
        totals = distributed.all_reduce_sum(self.ctx, sums)
        count = max(float(totals[-1]), 1.0)
        return {f"val_{k}": float(totals[i]) / count for i, k in enumerate(keys)}

    def state_tensors(self) -> dict[str, torch.Tensor]:
        tensors = {f"model.{k}": v for k, v in self.module.state_dict().items()}
        optim_tensors, _ = optimizer_state(self.optimizer)
        return {**tensors, **optim_tensors}

    def checkpoint_state(self) -> dict[str, Any]:
        _, optim_scalars = optimizer_state(self.optimizer)
        return {"optimizer": optim_scalars, "rng": rng_state()}

    def load_state(self, tensors: dict[str, torch.Tensor], state: dict[str, Any]) -> None:
        with torch.no_grad():
            for name, value in self.module.state_dict().items():
                value.copy_(tensors[f"model.{name}"])
        load_optimizer_state(self.optimizer, tensors, state["optimizer"])
        set_rng_state(state["rng"])
        self.compute.refresh()


def fit(
    config: TrainConfig,
    out: str | Path,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    ctx: DistContext | None = None,
) -> list[dict[str, Any]]:
    """Train ``config`` into the run folder ``out``; return the metrics rows (epoch 0..N)."""
    ctx = ctx or DistContext()
    run = Path(out)
    check_run(run, resume, overwrite)
    torch.set_num_threads(config.threads)
    task = make_task(config, progress=progress and ctx.is_main)
    # Only once the data loaded: a run that cannot start (no dataset, bad input) writes nothing.
    prepare_run(run, resume, overwrite, ctx)
    config = TrainConfig.from_dict({**config.to_dict(), **task.resolved, "world_size": ctx.world})
    trainer = Trainer(config, task, ctx)
    saved = load_latest(run) if resume else None
    if saved is not None:
        tensors, state = saved
        check_resume_config(run, state["config"], config)
        trainer.load_state(tensors, state)
        rows, best, start = state["metrics"], state["best"], state["epoch"]
    else:
        rows, best, start = [], None, 0
    if ctx.is_main:
        write_json(run / CONFIG_FILE, run_description(config, task))
        task.write_extra_files(run)
    if saved is None:
        row = {"epoch": 0, **trainer.evaluate(), **task.constants()}
        rows, best = [row], {"epoch": 0, "val_loss": row["val_loss"]}
        _end_epoch(run, trainer, rows, best, improved=True)
    for epoch in range(start + 1, config.epochs + 1):
        row = _train_epoch(trainer, epoch, progress)
        rows.append(row)
        improved = row["val_loss"] < best["val_loss"] or config.select == "last"
        if improved:
            best = {"epoch": epoch, "val_loss": row["val_loss"]}
        _end_epoch(run, trainer, rows, best, improved)
        if ctx.is_main and progress:
            tqdm.write(format_row(row))
    return rows


def _train_epoch(trainer: Trainer, epoch: int, progress: bool) -> dict[str, Any]:
    """One pass over the fit samples in this epoch's seeded order; the epoch's metrics row."""
    config, task, ctx = trainer.config, trainer.task, trainer.ctx
    n = datasets.data_size(task.fit_data)
    started = time.perf_counter()
    batches = datasets.batch_indices(datasets.epoch_order(n, epoch, config.seed), config.batch_size)
    bar = tqdm(
        batches,
        desc=f"{config.task} epoch {epoch}/{config.epochs}",
        leave=False,
        disable=not (progress and ctx.is_main),
        unit="batch",
    )
    loss_sum = 0.0
    for step, indices in enumerate(bar):
        loss_sum += trainer.train_step(indices)
        if step % 10 == 0:
            bar.set_postfix(loss=f"{loss_sum / max(1, (step + 1) * config.batch_size):.4f}")
    train_seconds = time.perf_counter() - started
    total = distributed.all_reduce_sum(ctx, torch.tensor([loss_sum], dtype=torch.float64))
    return {
        "epoch": epoch,
        "train_loss": float(total[0]) / n,
        **trainer.evaluate(),
        **task.constants(),
        "lr": current_lr(trainer.optimizer),
        "train_seconds": round(train_seconds, 3),
        "images_per_s": round(n / train_seconds, 1),
    }


def _end_epoch(
    run: Path, trainer: Trainer, rows: list[dict[str, Any]], best: dict[str, Any], improved: bool
) -> None:
    """Rank 0: best weights (when improved), checkpoint, metrics; then every rank waits."""
    epoch = rows[-1]["epoch"]
    if trainer.ctx.is_main:
        if improved:
            save_model(
                run / WEIGHTS_FILE,
                trainer.task.saved,
                {"epoch": epoch, "val_loss": best["val_loss"]},
            )
        state = {
            **trainer.checkpoint_state(),
            "metrics": rows,
            "best": best,
            "config": trainer.config.to_dict(),
        }
        save_checkpoint(run, epoch, trainer.state_tensors(), state)
        text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows)
        atomic_write(run / METRICS_FILE, lambda p: p.write_text(text))
    distributed.barrier(trainer.ctx)


def check_run(run: Path, resume: bool, overwrite: bool) -> None:
    """Refuse to start over an existing run unless told to resume or overwrite (no writes)."""
    exists = (run / CONFIG_FILE).exists() or has_checkpoint(run)
    # --resume without a complete checkpoint (killed before epoch 0 was saved) starts afresh.
    if exists and not resume and not overwrite:
        raise GazedriveError(
            f"{run}: already holds a training run; use --resume to continue it or --overwrite to replace it"
        )


def prepare_run(run: Path, resume: bool, overwrite: bool, ctx: DistContext) -> None:
    check_run(run, resume, overwrite)
    if overwrite and ctx.is_main:
        shutil.rmtree(run / CHECKPOINT_DIR, ignore_errors=True)
        for name in RUN_FILES:
            (run / name).unlink(missing_ok=True)
    distributed.barrier(ctx)
    if ctx.is_main:
        run.mkdir(parents=True, exist_ok=True)


# A run resumes with more (or fewer) --epochs, which do not change the epochs already trained,
# and with another --memory-budget-gb (in memory or on disk, the batches are the same);
# an option its checkpoint lacks predates that option: the run used its default.
TRAIN_RESUME = ResumeRule(
    "training",
    ignored=frozenset({"epochs", "memory_budget_gb"}),  # storage leaves every batch as it is
    missing="default",
    option_names=option_names(TrainOptions, exclude=("task", "world_size")),
    hint="use the original ones or train into another --out",
)


def check_resume_config(run: Path, saved: dict[str, Any], config: TrainConfig) -> None:
    """Refuse to continue ``run``'s checkpoint with another config; a run saved before
    folders were stored absolute names them relative to where it was trained from."""
    check_resume(run / CHECKPOINT_DIR, absolute_paths(saved), config.to_dict(), TRAIN_RESUME)


def run_description(config: TrainConfig, task: Task) -> dict[str, Any]:
    from gazedrive import __version__

    saved = task.saved
    return {
        "config": "TrainConfig",
        **config.to_dict(),
        "model": {
            "kind": type(saved).__name__,
            "config": saved.config.to_dict(),
            "parameters": sum(p.numel() for p in saved.parameters()),
        },
        "episodes": task.episodes,
        "frame_shape": task.frame_shape,  # as the camera renders them (the pipeline's input)
        "hud_rows": task.hud_rows,
        "camera": task.camera,
        # In memory or from the row cache, and why (a task built by hand holds tensors).
        "data_loading": getattr(task, "data_loading", {"storage": "memory"}),
        "fit_samples": datasets.data_size(task.fit_data),
        "val_samples": datasets.data_size(task.val_data),
        "versions": {"gazedrive": __version__, "torch": torch.__version__},
        # What decided --precision auto (gazedrive.train.precision), and where it ran.
        "precision_choice": precision_record(
            config.task, "cuda" if torch.cuda.is_available() else "cpu", config.threads
        ),
        "cpu": {"name": machine.cpu_name(), **machine.cpu_features()},
    }


def current_lr(optimizer: torch.optim.Optimizer) -> float:
    group = optimizer.param_groups[0]
    if "iterations" in group:
        return group["lr"] / (1.0 + group["decay"] * group["iterations"])
    return group["lr"]


def format_row(row: dict[str, Any]) -> str:
    parts = [f"epoch {row['epoch']}"]
    parts += [
        f"{k} {v:.5g}"
        for k, v in row.items()
        if k.startswith(("train_loss", "val_")) and isinstance(v, float)
    ]
    if "images_per_s" in row:
        parts.append(f"{row['images_per_s']} img/s")
    return "  ".join(parts)
