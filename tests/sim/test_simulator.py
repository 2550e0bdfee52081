"""The simulator wrapper, the camera projection and the oracle, against real CarRacing."""

from __future__ import annotations

import numpy as np
import pytest

from fixtures.colors import is_grass, is_road
from gazedrive.data.hud import mask_hud
from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.oracle import OracleParams, PurePursuitOracle
from gazedrive.sim.top_camera import FULL_ZOOM, TopDownCamera, zoom_at


def drive(seed: int, steps: int | None = None):
    """Drive a track with the oracle; return (return, lap_finished, steps)."""
    sim = CarRacingSimulator()
    sim.reset(seed)
    oracle = PurePursuitOracle(sim.track())
    total, n = 0.0, 0
    try:
        while steps is None or n < steps:
            result = sim.step(oracle.act(sim.car_state()).action)
            total, n = total + result.reward, n + 1
            if result.terminated or result.truncated:
                return total, result.lap_finished, n
    finally:
        sim.close()
    return total, False, n


def test_oracle_finishes_a_lap():
    total, lap, steps = drive(seed=3)
    assert lap, f"the oracle did not finish the lap of seed 3 (return {total:.1f})"
    assert total > 880
    assert steps < 1000


@pytest.mark.slow
def test_oracle_mean_reward_over_seeds_0_to_7():
    returns = [drive(seed)[0] for seed in range(8)]
    assert np.mean(returns) >= 900, returns


def test_zoom_is_fixed_from_the_first_frame():
    sim = CarRacingSimulator()
    sim.reset(0)
    assert sim.zoom == pytest.approx(FULL_ZOOM)
    sim.step(np.zeros(3))
    assert sim.zoom == pytest.approx(FULL_ZOOM)
    sim.close()
    assert zoom_at(0.0) == pytest.approx(0.6)
    assert zoom_at(0.5) == pytest.approx(0.3 + FULL_ZOOM / 2)


def test_car_projects_to_its_documented_pixel():
    cam = TopDownCamera()
    for heading in (0.0, 1.0, -2.5):
        col, row = cam.project(np.array([3.0, -4.0]), (3.0, -4.0), heading)
        assert (col, row) == pytest.approx((48.0, 72.0))
        # One unit ahead of the car is 1.944 px straight up the frame, whatever the heading.
        ahead = np.array([3.0 - np.sin(heading), -4.0 + np.cos(heading)])
        col, row = cam.project(ahead, (3.0, -4.0), heading)
        assert col == pytest.approx(48.0)
        assert row == pytest.approx(72.0 - FULL_ZOOM * 96 / 800)


def test_unproject_inverts_project():
    cam = TopDownCamera()
    rng = np.random.default_rng(0)
    pts = rng.uniform(-50, 50, size=(100, 2))
    px = cam.project(pts, (5.0, 7.0), 0.7)
    assert np.allclose(cam.unproject(px, (5.0, 7.0), 0.7), pts)


def test_centre_line_lands_on_road_and_far_points_on_grass(tiny_dataset):
    cam = TopDownCamera()
    road_hits = road_total = grass_hits = grass_total = 0
    for ep in tiny_dataset.episode_indices():
        episode = tiny_dataset.load_episode(ep)
        centre = episode.track[:, 2:4]
        # Points 25 units to the side of the centre line: past the road (6.7) and kerb (1.3),
        # kept only where no other part of the track is near.
        normal = np.stack([np.cos(episode.track[:, 1]), np.sin(episode.track[:, 1])], 1)
        side = np.concatenate([centre + 25 * normal, centre - 25 * normal])
        dist = np.min(np.linalg.norm(side[:, None] - centre[None], axis=2), axis=1)
        side = side[dist > 20]
        t = episode.table
        for i in range(0, len(t), 3):
            pose = (t.x[i], t.y[i]), float(t.heading[i]), float(t.zoom[i])
            frame = episode.frames[i]
            for pts, counter in ((centre, "road"), (side, "grass")):
                px = cam.project(pts, *pose)
                keep = cam.in_view(px)
                # The car body covers the road around its documented pixel.
                keep &= ~((np.abs(px[:, 0] - 48) < 4) & (np.abs(px[:, 1] - 72) < 7))
                ij = np.floor(px[keep]).astype(int)
                colours = frame[ij[:, 1], ij[:, 0]]
                if counter == "road":
                    road_hits += int(is_road(colours).sum())
                    road_total += len(ij)
                else:
                    grass_hits += int(is_grass(colours).sum())
                    grass_total += len(ij)
    assert road_total > 2000 and grass_total > 500
    assert road_hits / road_total >= 0.99
    assert grass_hits / grass_total >= 0.99


def test_hud_mask_blanks_only_the_bottom_rows(tiny_dataset):
    frames = tiny_dataset.load_frames(0)[:5]
    masked = mask_hud(frames)
    assert np.all(masked[:, -12:] == 0)
    assert np.array_equal(masked[:, :-12], frames[:, :-12])
    assert frames[:, -12:].any(), "the raw frames keep the HUD"


def test_oracle_rejects_bad_params_and_tracks():
    with pytest.raises(ValueError, match="lookahead"):
        OracleParams(lookahead=-1)
    with pytest.raises(ValueError, match="track"):
        PurePursuitOracle(np.zeros((2, 4)))


def test_simulator_rejects_bad_actions():
    sim = CarRacingSimulator()
    sim.reset(0)
    with pytest.raises(ValueError, match="steer, gas, brake"):
        sim.step(np.array([0.0, np.nan, 0.0]))
    sim.close()


def test_a_simulator_without_top_frames_drives_the_same_hood_drive():
    """Skipping the env's own top-down frame changes nothing a hood drive sees or earns."""
    from gazedrive.sim.cameras import CameraView

    view = CameraView("hood", 64)
    drives = []
    for sim in (CarRacingSimulator(max_steps=200), view.simulator(200)):
        first = sim.reset(11)
        oracle = PurePursuitOracle(sim.track())
        frames, rewards, states = [view.frame(sim, first)], [], []
        for _ in range(150):
            result = sim.step(oracle.act(sim.car_state()).action)
            frames.append(view.frame(sim, result.frame))
            rewards.append(result.reward)
            states.append(sim.car_state())
        drives.append((first, result.frame, np.stack(frames), rewards, states))
        sim.close()
    (top0, top_last, *with_top), (none0, none_last, *without) = drives
    assert top0.shape == (96, 96, 3) and top_last.shape == (96, 96, 3)
    assert none0 is None and none_last is None  # no top-down frame drawn
    np.testing.assert_array_equal(with_top[0], without[0])
    assert with_top[1] == without[1] and with_top[2] == without[2]
