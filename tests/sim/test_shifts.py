"""The visual shift suite on the real simulator: the same frames per seed, the physics
untouched, each shift visible, the fake lane and patches off the road."""

from __future__ import annotations

import numpy as np
import pytest

from gazedrive.errors import GazedriveError
from gazedrive.eval.closed_loop import OraclePolicy, drive
from gazedrive.sim.cameras import CameraView
from gazedrive.sim.drive import Drive, DriveSpec
from gazedrive.sim.hood_camera import HoodCamera, HoodRenderer
from gazedrive.sim.oracle import OracleParams, PurePursuitOracle
from gazedrive.sim.shifts import SHIFTS, Shift, shift_names, shift_variants

SEED = 1  # a track whose opening shows the fake lane and some patches from the hood


def oracle_frames(camera: str, shift: tuple[str, ...], seed: int = SEED, steps: int = 30):
    """The frames of an oracle drive (the oracle reads the state, so the drive is the same
    whatever the frames look like), and the rewards."""
    view = CameraView(camera, 96, shift=shift)
    sim = view.simulator(steps + 5)
    try:
        frames = [view.frame(sim, sim.reset(seed))]
        oracle, rewards = PurePursuitOracle(sim.track()), []
        for _ in range(steps):
            result = sim.step(oracle.act(sim.car_state()).action)
            frames.append(view.frame(sim, result.frame))
            rewards.append(result.reward)
    finally:
        sim.close()
    return np.stack(frames), rewards


def changed(a: np.ndarray, b: np.ndarray, level: int = 8) -> np.ndarray:
    """Pixels where some channel differs by more than ``level``."""
    return (np.abs(a.astype(np.int16) - b).max(-1)) > level


def test_names_and_variants():
    assert shift_names(["noise", "colors", "noise"]) == ("colors", "noise")  # applied order
    assert shift_names(["all"]) == SHIFTS
    assert shift_variants(["all"]) == [(s,) for s in SHIFTS]
    assert shift_variants(["colors", "blur+colors", "colors"]) == [("colors",), ("colors", "blur")]
    with pytest.raises(GazedriveError, match=r"--shift: unknown shift 'colour'; expected one of"):
        shift_variants(["colour"])
    with pytest.raises(GazedriveError, match=r"DriveSpec\.shift: unknown shift"):
        DriveSpec(seed=0, shift=("fog",))


def test_same_seed_same_frames_other_seed_other_colours():
    first, _ = oracle_frames("hood", ("all",), steps=10)
    again, _ = oracle_frames("hood", ("all",), steps=10)
    np.testing.assert_array_equal(first, again)
    other, _ = oracle_frames("hood", ("all",), seed=SEED + 1, steps=0)
    assert changed(first[0], other[0]).mean() > 0.5  # another sky, road and grass
    colours = []
    for seed in (3, 4):
        view = CameraView("top", 96, shift=("colors",))
        sim = view.simulator(5)
        sim.reset(seed)
        u = sim.env.unwrapped
        colours.append(np.concatenate([u.road_color, u.bg_color, u.grass_color]))
        sim.close()
    assert np.abs(colours[0] - colours[1]).max() > 10


@pytest.mark.parametrize("shift", [*SHIFTS, "all"])
def test_the_physics_is_untouched(shift):
    """The oracle reads the state: under any shift it drives the same drive, reward for
    reward, while the frames it is not shown are drawn under the shift every step."""
    clean = drive(OraclePolicy(), SEED, max_steps=120, camera="hood")
    shifted = drive(OraclePolicy(), SEED, max_steps=120, camera="hood", shift=(shift,))
    assert shifted == clean


def test_the_physics_is_untouched_top_camera():
    _, clean = oracle_frames("top", (), steps=60)
    _, shifted = oracle_frames("top", ("all",), steps=60)
    assert shifted == clean


# The least mean fraction of pixels that change by more than 8 levels over the opening
# 30 steps of track SEED, per camera (about half of what each shift gives there).
VISIBLE = {
    "hood": {
        "colors": 0.5,
        "fake-lane": 0.01,
        "patches": 0.003,
        "moving-patches": 0.003,
        "blur": 0.04,
        "noise": 0.5,
    },
    "top": {"fake-lane": 0.1, "blur": 0.03},
}


@pytest.mark.parametrize(
    ("camera", "shift"), [(c, s) for c, shifts in VISIBLE.items() for s in shifts]
)
def test_each_shift_visibly_changes_the_frames(camera, shift):
    clean, _ = oracle_frames(camera, (), steps=30 if camera == "hood" else 10)
    shifted, _ = oracle_frames(camera, (shift,), steps=30 if camera == "hood" else 10)
    assert changed(shifted, clean).mean() >= VISIBLE[camera][shift]


@pytest.mark.parametrize("shift", ["fake-lane", "patches", "moving-patches"])
def test_added_ground_lies_off_the_road(shift):
    """Top view: every pixel the shift changes was grass in the clean frame (green well
    above red and blue), never road, kerb or car; the HUD is untouched."""
    clean, _ = oracle_frames("top", (), steps=40)
    shifted, _ = oracle_frames("top", (shift,), steps=40)
    moved = changed(shifted, clean, level=0)
    assert moved.any()
    r, g, b = (clean[..., k].astype(np.int16) for k in range(3))
    grass = (g > r + 50) & (g > b + 50)
    assert not (moved & ~grass).any()
    assert not moved[:, -12:].any()  # the HUD rows


def test_pixel_shifts_leave_the_hud_and_noise_changes_every_frame():
    clean, _ = oracle_frames("top", (), steps=3)
    noisy, _ = oracle_frames("top", ("noise",), steps=3)
    np.testing.assert_array_equal(noisy[:, -12:], clean[:, -12:])
    grain = noisy.astype(np.int16) - clean
    assert (grain[1:, :-12] != grain[:-1, :-12]).mean() > 0.5  # new noise each step


def test_moving_patches_move_and_the_hood_renderer_keeps_up():
    """The hood renderer updates the quads moved in place of reloading the world; a new
    renderer per frame (a full load every time) draws the same frames."""
    view = CameraView("hood", 96, shift=("moving-patches",))
    sim = view.simulator(40)
    camera = HoodCamera(96, 96)
    try:
        sim.reset(SEED)
        oracle = PurePursuitOracle(sim.track())
        first = [list(q) for q, _ in sim.env.unwrapped.road_poly[-3:]]
        kept = HoodRenderer(camera)
        for _ in range(25):
            sim.step(oracle.act(sim.car_state()).action)
            np.testing.assert_array_equal(
                kept.render(sim.env.unwrapped), HoodRenderer(camera).render(sim.env.unwrapped)
            )
        moved = [list(q) for q, _ in sim.env.unwrapped.road_poly[-3:]]
        assert not np.allclose(np.array(first), np.array(moved))
    finally:
        sim.close()


def test_a_drive_spec_draws_its_drive_under_the_shift():
    """DriveSpec.shift reaches the drive's camera env (lockstep and DAgger build drives
    from specs); the policy is shown the shifted frames, the car drives the same."""
    drives = [
        Drive(
            DriveSpec(seed=SEED, max_steps=20, shift=s),
            "hood",
            96,
            vars(OracleParams()),
            oracle_name="pursuit",
        )
        for s in ((), ("colors",))
    ]
    try:
        assert changed(drives[0].observation, drives[1].observation).mean() > 0.5
        assert drives[1].base.shift == ("colors",) and drives[0].base.shift == ()
        for _ in range(20):
            for d in drives:
                d.step(None)
        assert drives[0].score.total == drives[1].score.total
    finally:
        for d in drives:
            d.env.close()


def test_shift_object_is_inert_without_names():
    assert not Shift(())
    frame = np.zeros((4, 4, 3), np.uint8)
    assert Shift(()).frame(frame, 0, 0) is frame
