"""Watch a trained driver drive: closed loop on one track, written as an MP4 or a GIF.

Each video frame shows the raw camera frame beside the frame with the driver's attention map
(RoadSal for Model2, Net1 for Model3) drawn over it in red, scaled up for viewing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from gazedrive.data.frames import FrameHistory
from gazedrive.data.video import playback_fps, video_format, write_video
from gazedrive.errors import GazedriveError
from gazedrive.eval.closed_loop import DriveResult, drive
from gazedrive.models.backend import BackendPolicy
from gazedrive.models.pipeline import Pipeline
from gazedrive.train.policy import policy_for


class RecordingPolicy:
    """A pipeline that also keeps every frame and its attention map for the video; its
    actions come from ``infer`` (a backend's ``act``, default ``pipeline.act``)."""

    def __init__(self, pipeline: Pipeline, every: int, infer=None) -> None:
        self.pipeline, self.every, self.step = pipeline, every, 0
        self.infer = pipeline.act if infer is None else infer
        k, stride = pipeline.history
        self.stack = FrameHistory(k, stride) if k > 1 else None  # what a drive stacks
        self.frames: list[np.ndarray] = []
        self.maps: list[np.ndarray | None] = []
        self.speeds: list[float] = []  # of the frames kept for the video
        self.all_speeds: list[float] = []

    def reset(self, sim) -> None:
        self.step = 0
        if self.stack is not None:
            self.stack.reset()

    def act(self, frame: np.ndarray, speed: float) -> np.ndarray:
        self.all_speeds.append(float(speed))
        if self.step % self.every == 0:
            self.frames.append(frame)
            self.speeds.append(float(speed))
            att = self.pipeline.attention_map(frame[None])
            self.maps.append(None if att is None else att[0])
        self.step += 1
        return self.infer(frame if self.stack is None else self.stack.push(frame), speed)


def watch_policy(run: str | Path, backend: str = "torch") -> BackendPolicy:
    """The policy a watched drive acts with: :func:`gazedrive.train.policy.policy_for`'s
    interactive choice on ``backend`` (``auto``: the fastest within its tolerance). A
    perfect-gaze driver is refused: its map comes from the synthetic-gaze env of closed-loop
    evaluation, which the one-track drive does not step."""
    policy = policy_for(run, backend, "interactive")
    if policy.takes_gaze:
        raise GazedriveError(
            f"{run}: a perfect-gaze driver drives only in closed-loop evaluation (gazedrive "
            "evaluate or study fusion), with the synthetic gaze env's map; it cannot be watched"
        )
    assert isinstance(policy, BackendPolicy)  # every other run's interactive choice
    return policy


def compose(
    frame: np.ndarray, attention: np.ndarray | None, zoom: int = 3, speed: float | None = None
) -> np.ndarray:
    """Frame and attention overlay side by side, uint8, each scaled up by ``zoom``; with
    ``speed``, a strip below them shows the speed the driver was given."""
    left = frame.astype(np.float32) / 255
    right = left.copy()
    if attention is not None:
        a = np.clip(attention, 0, 1)[..., None] * 0.7
        right = (1 - a) * right + a * np.array([1.0, 0.0, 0.0])
    both = np.concatenate([left, np.ones((frame.shape[0], 2, 3)), right], axis=1)
    both = np.kron(both, np.ones((zoom, zoom, 1)))
    image = (np.clip(both, 0, 1) * 255).astype(np.uint8)
    if speed is None:
        return image
    return speed_strip(image, speed)


def speed_strip(image: np.ndarray, speed: float, top: float = 100.0) -> np.ndarray:
    """``image`` with a strip below it: the speed as text and as a bar (0..``top`` units/s).
    Drawn outside the frame: the driver never sees it (the HUD stays masked)."""
    from PIL import ImageDraw

    height, width = 18, image.shape[1]
    strip = Image.new("RGB", (width, height), (20, 20, 20))
    draw = ImageDraw.Draw(strip)
    bar = round(min(max(speed / top, 0.0), 1.0) * (width - 110))
    draw.rectangle([105, 5, 105 + bar, height - 5], fill=(80, 200, 80))
    draw.text((4, 3), f"speed {speed:5.1f}", fill=(255, 255, 255))
    return np.concatenate([image, np.asarray(strip)], axis=0)


def watch(
    run: str | Path,
    seed: int,
    max_steps: int = 1000,
    video: str | Path | None = None,
    every: int = 2,
    camera: str | None = None,
    policy: BackendPolicy | None = None,
    shift: tuple[str, ...] = (),
) -> tuple[DriveResult, float | None]:
    """Drive track ``seed`` with the run's pipeline, seeing the camera it was trained on
    (or ``camera``); write it to ``video`` if given (MP4 or GIF by the suffix, every
    ``every``-th step at 50 / ``every`` fps: real time). Returns the drive's result and, for
    a driver given the speed, the mean speed it was given (the video shows it per frame).
    ``policy`` (from :func:`watch_policy`) says which inference backend acts; default torch
    fp32. ``shift``: the visual shifts (:mod:`gazedrive.sim.shifts`) the driver sees its
    frames under, and the video shows."""
    if video:
        video_format(video)  # a bad name fails before the drive, not after it
    policy = policy or watch_policy(run)
    infer = policy()  # in this process: the thread count is left as it is
    pipeline = Pipeline.from_run(run)  # the attention maps of the video
    recording = RecordingPolicy(pipeline, every if video else 10**9, infer)
    camera = camera or pipeline.camera
    size = pipeline.frame_shape[0] if camera == "hood" else 96  # top-down is always 96×96
    result = drive(recording, seed, max_steps, camera, size, shift=tuple(shift))
    if video:
        shown = zip(recording.frames, recording.maps, recording.speeds, strict=True)
        write_video(
            video,
            (compose(f, m, speed=v if pipeline.takes_speed else None) for f, m, v in shown),
            playback_fps(every),
        )
    speeds = recording.all_speeds
    return result, (float(np.mean(speeds)) if pipeline.takes_speed and speeds else None)
