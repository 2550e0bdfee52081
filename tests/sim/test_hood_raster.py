"""The compiled hood rasteriser against PIL's: the same frames, bit for bit, on real drives."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np
import pytest
from PIL import Image, ImageDraw

from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.hood_camera import HoodCamera, HoodRenderer
from gazedrive.sim.hood_raster import fill_polygon
from gazedrive.sim.oracle import PurePursuitOracle

LOW, HIGH = np.array([-1.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])
MAX = 16  # scratch room: vertices per polygon


def _rgbx(rgb: tuple[int, int, int]) -> np.uint32:
    return np.frombuffer(bytes([*rgb, 255]), np.uint32)[0]


def _fill(canvas: np.ndarray, xy: np.ndarray, rgb: tuple[int, int, int]) -> None:
    fill_polygon(
        canvas,
        np.asarray(xy, np.int64),
        len(xy),
        _rgbx(rgb),
        np.empty((6, MAX), np.int64),
        np.empty(MAX, np.float32),
        np.empty(MAX, np.int64),
        np.empty(2 * MAX, np.float32),
    )


def test_fill_polygon_paints_the_pixels_imagedraw_paints():
    # Random convex and non-convex polygons of 3–8 vertices, over and beyond the image
    # edges, some with repeated vertices and horizontal runs (PIL's corner and merge rules).
    rng = np.random.default_rng(1)
    width, height = 120, 90
    pil = Image.new("RGB", (width, height))
    core = ImageDraw.Draw(pil).draw
    canvas = np.zeros((height, width), np.uint32)
    canvas[:] = _rgbx((0, 0, 0))
    for k in range(3000):
        n = int(rng.integers(3, 9))
        xy = rng.uniform(-30, 150, (n, 2)) if k % 2 else rng.integers(-5, 30, (n, 2)) * 4.0
        if k % 5 == 0:
            xy[1, 1] = xy[2, 1] = xy[3 % n, 1] = xy[0, 1]  # horizontal runs
        if k % 7 == 0:
            xy[-1] = xy[0]  # closed explicitly
        rgb = tuple(int(c) for c in rng.integers(0, 256, 3))
        core.draw_polygon(xy.reshape(-1).tolist(), core.draw_ink(rgb), 1)
        _fill(canvas, np.trunc(xy), rgb)  # PIL truncates its float vertices to ints
    ours = canvas.view(np.uint8).reshape(height, width, 4)[..., :3]
    np.testing.assert_array_equal(ours, np.asarray(pil))


@pytest.mark.parametrize(
    ("seed", "noise", "camera", "supersample"),
    [
        (3, 0.0, HoodCamera(), 4),  # the default camera on a clean oracle lap
        (5, 0.6, HoodCamera(), 4),  # a wobbly drive: off the road, spinning, tiles underfoot
        (7, 0.3, HoodCamera(64, 64, pitch_deg=25.0, hfov_deg=110.0), 3),  # non-exact reduce
        (9, 0.3, HoodCamera(120, 120), 2),
    ],
)
def test_compiled_frames_equal_pil_frames_on_real_drives(seed, noise, camera, supersample):
    compiled = HoodRenderer(camera, supersample)
    reference = HoodRenderer(camera, supersample, raster="pil")
    sim = CarRacingSimulator(max_steps=400, top_frames=False)
    sim.reset(seed)
    oracle = PurePursuitOracle(sim.track())
    rng = np.random.default_rng(seed)
    env = sim.env.unwrapped
    steps = 300 if noise == 0.0 else 150
    try:
        for step in range(steps):
            action = oracle.act(sim.car_state()).action + rng.normal(0.0, noise, 3)
            result = sim.step(np.clip(action, LOW, HIGH).astype(np.float32))
            ours, theirs = compiled.render(env), reference.render(env)
            if not np.array_equal(ours, theirs):
                diff = np.abs(ours.astype(int) - theirs).max()
                pytest.fail(f"step {step}: frames differ by up to {diff} levels")
            if result.terminated:
                break
        np.testing.assert_array_equal(compiled.supersampled(), reference.supersampled())
    finally:
        sim.close()
    assert step >= 100  # the drive was long enough to mean something


def test_raster_must_be_known():
    with pytest.raises(ValueError, match="raster must be one of numba, pil"):
        HoodRenderer(HoodCamera(), raster="opengl")
