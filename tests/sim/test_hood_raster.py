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


def _drive(seed: int, noise: float, steps: int, top_frames: bool, renderers: list[HoodRenderer]):
    """Frames of each renderer along a real drive: the oracle's actions plus seeded noise
    (off the road, spinning, tiles repainted under the car)."""
    sim = CarRacingSimulator(max_steps=steps + 1, top_frames=top_frames)
    sim.reset(seed)
    oracle = PurePursuitOracle(sim.track())
    rng = np.random.default_rng(seed)
    env = sim.env.unwrapped
    try:
        for _ in range(steps):
            action = oracle.act(sim.car_state()).action + rng.normal(0.0, noise, 3)
            if sim.step(np.clip(action, LOW, HIGH).astype(np.float32)).terminated:
                return
            yield [r.render(env) for r in renderers]
    finally:
        sim.close()


def _assert_same(old_frames, new_frames, minimum: int) -> None:
    count = 0
    for step, (old, new) in enumerate(zip(old_frames, new_frames, strict=True)):
        if not np.array_equal(old, new):
            diff = np.abs(old.astype(int) - new).max()
            pytest.fail(f"step {step}: frames differ by up to {diff} levels")
        count += 1
    assert count >= minimum  # the drive was long enough to mean something


def test_new_path_gives_the_old_frames_on_a_real_drive():
    # Before: CarRacing itself (its own top-down frame drawn, colours re-read one by one)
    # and PIL's rasteriser; now: the world-only env (tile colours in one array) and the
    # compiled rasteriser. 200 steps of a clean oracle lap and 120 of a wobbly one.
    for seed, noise, steps in [(3, 0.0, 200), (5, 0.6, 120)]:
        old = HoodRenderer(HoodCamera(), raster="pil")
        new = HoodRenderer(HoodCamera())
        before = (f for (f,) in _drive(seed, noise, steps, True, [old]))
        after = (f for (f,) in _drive(seed, noise, steps, False, [new]))
        _assert_same(before, after, minimum=100)


@pytest.mark.parametrize(
    ("seed", "camera", "supersample"),
    [
        (7, HoodCamera(64, 64, pitch_deg=25.0, hfov_deg=110.0), 3),  # numpy reduce, wide lens
        (9, HoodCamera(120, 120), 2),
        (11, HoodCamera(48, 48, eye_height=6.0, pitch_deg=40.0), 1),  # no supersampling
    ],
)
def test_compiled_frames_equal_pil_frames_for_other_cameras(seed, camera, supersample):
    pair = [HoodRenderer(camera, supersample, raster="pil"), HoodRenderer(camera, supersample)]
    frames = list(_drive(seed, 0.3, 150, False, pair))
    _assert_same((old for old, _ in frames), (new for _, new in frames), minimum=100)
    np.testing.assert_array_equal(pair[0].supersampled(), pair[1].supersampled())


def test_raster_must_be_known():
    with pytest.raises(ValueError, match="raster must be one of numba, pil"):
        HoodRenderer(HoodCamera(), raster="opengl")
