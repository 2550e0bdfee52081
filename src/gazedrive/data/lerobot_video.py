"""MP4 files as LeRobot encodes them: many episodes' frames in one file, piped to ffmpeg as they come.

LeRobot (layout v3.0, ``lerobot/configs/video.py``) encodes camera frames with SVT-AV1
(``libsvtav1``) in yuv420p, a keyframe every 2 frames (``g=2``: a reader seeks to any frame
cheaply), CRF 30 and preset 12, and concatenates the episodes of a camera into files of up to
200 MB; an episode's frames are found by their time in the file (``from_timestamp`` and
``to_timestamp`` in the episode metadata). :class:`Mp4Stream` writes exactly such a file with
the ffmpeg binary that the ``imageio-ffmpeg`` wheel ships (the one
:mod:`gazedrive.data.video` uses), which has libsvtav1. ``h264`` (libx264, same GOP and CRF)
is LeRobot's other software codec, for players or decoders without AV1.

Frame ``i`` of a file is shown at ``i / fps`` exactly (ffmpeg's MP4 time base for a whole fps
is a multiple of it), which is what LeRobot's reader seeks to. yuv420p halves the colour
resolution, so a decoded frame differs from the stored one by a few levels on average and
more at sharp coloured edges; the export's tests bound it.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gazedrive.data.video import ffmpeg_exe
from gazedrive.errors import GazedriveError


@dataclass(frozen=True)
class VideoCodec:
    """One of LeRobot's video codecs: its name there (``vcodec``), ffmpeg's encoder, the
    stream's codec name as a reader reports it, and the encoder settings LeRobot records in
    ``info.json`` as ``video.<name>``."""

    vcodec: str
    encoder: str
    stream_codec: str
    settings: dict[str, Any] = field(default_factory=dict)

    def ffmpeg_options(self) -> list[str]:
        options = ["-g", str(self.settings["g"]), "-crf", str(self.settings["crf"])]
        if self.encoder == "libsvtav1":
            options += ["-preset", str(self.settings["preset"])]
            options += ["-svtav1-params", f"fast-decode={self.settings['fast_decode']}"]
        return options


PIX_FMT = "yuv420p"
CODECS = {
    "libsvtav1": VideoCodec(
        "libsvtav1", "libsvtav1", "av1", {"g": 2, "crf": 30, "preset": 12, "fast_decode": 0}
    ),
    "h264": VideoCodec("h264", "libx264", "h264", {"g": 2, "crf": 30, "fast_decode": 0}),
}


def require_encoder(codec: VideoCodec) -> str:
    """The ffmpeg binary, checked to have ``codec``'s encoder; else a GazedriveError saying
    what to do instead."""
    exe, why = ffmpeg_exe()
    if exe is None:
        raise GazedriveError(f"cannot write MP4 video: {why}; export with --images instead")
    listing = subprocess.run(
        [exe, "-hide_banner", "-encoders"], capture_output=True, text=True, check=False
    ).stdout
    if not any(line.split()[1:2] == [codec.encoder] for line in listing.splitlines()):
        raise GazedriveError(
            f"{exe}: this ffmpeg has no {codec.encoder} encoder (LeRobot's {codec.vcodec}); "
            f"choose another --vcodec ({', '.join(sorted(CODECS))}) or export with --images"
        )
    return exe


class Mp4Stream:
    """One MP4 file being written: frames go to an ffmpeg process (``exe``, checked by
    :func:`require_encoder`) as they are given, so a file of many episodes is never held in
    memory. :meth:`close` waits for the file."""

    def __init__(
        self, path: Path, width: int, height: int, fps: int, codec: VideoCodec, exe: str
    ) -> None:
        if width % 2 or height % 2:
            raise GazedriveError(
                f"{path}: frames are {width}×{height}; MP4 in {PIX_FMT} needs an even width and "
                "height (export with --images to keep odd sizes)"
            )
        self.path, self.width, self.height = path, width, height
        self.frames = 0
        # ffmpeg's messages go to a file (a pipe could fill and stall it), kept open for the
        # stream's life and closed by close() or abort().
        self._log = tempfile.TemporaryFile()  # noqa: SIM115
        command = [
            exe,  # require_encoder's answer, asked once per export
            "-hide_banner",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{width}x{height}",
            "-r",
            str(fps),
            "-i",
            "-",
            "-an",
            "-c:v",
            codec.encoder,
            "-pix_fmt",
            PIX_FMT,
            *codec.ffmpeg_options(),
            "-y",
            str(path),
        ]
        env = {**os.environ, "SVT_LOG": "1"}  # SVT-AV1 prints its settings unless told not to
        self._process = subprocess.Popen(
            command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log, env=env
        )

    def write(self, frames: np.ndarray) -> None:
        """Append uint8 RGB ``frames`` (N, H, W, 3) of this file's size."""
        if frames.shape[1:] != (self.height, self.width, 3) or frames.dtype != np.uint8:
            raise ValueError(
                f"{self.path}: frames of {frames.dtype} {frames.shape[1:]}, expected uint8 "
                f"({self.height}, {self.width}, 3)"
            )
        try:
            self._process.stdin.write(np.ascontiguousarray(frames).tobytes())
        except BrokenPipeError:
            self._fail()
        self.frames += len(frames)

    def size_bytes(self) -> int:
        """What ffmpeg has written so far (it buffers: a little less than it has been given)."""
        return self.path.stat().st_size if self.path.exists() else 0

    def close(self) -> None:
        with contextlib.suppress(BrokenPipeError):  # ffmpeg died: its exit status says so
            self._process.stdin.close()
        if self._process.wait() != 0 or not self.path.is_file():
            self._fail()
        self._log.close()

    def abort(self) -> None:
        """Stop ffmpeg without finishing the file (the caller removes the folder)."""
        if self._process.poll() is None:
            self._process.kill()
        self._process.wait()
        self._log.close()

    def _fail(self) -> None:
        self._process.wait()
        self._log.seek(0)
        lines = self._log.read().decode(errors="replace").strip().splitlines()
        self._log.close()
        last = lines[-1] if lines else f"exit status {self._process.returncode}"
        raise GazedriveError(f"{self.path}: ffmpeg failed to encode the frames ({last})")
