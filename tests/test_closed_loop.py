"""Closed-loop driving on held-out tracks with the real simulator."""

from __future__ import annotations

import numpy as np
import pytest

from gazedrive import constants as K
from gazedrive.eval.closed_loop import (
    OraclePolicy,
    distance_to_centre_line,
    drive,
    evaluate_closed_loop,
    held_out_seeds,
    summarise,
)


class StraightPolicy:
    """Full throttle, wheel straight: leaves the road at the first bend."""

    def reset(self, sim) -> None:
        pass

    def act(self, frame: np.ndarray) -> np.ndarray:
        return np.array([0.0, 0.5, 0.0])


def test_distance_to_centre_line_by_hand():
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    assert distance_to_centre_line(np.array([5.0, 2.0]), square) == pytest.approx(2.0)
    assert distance_to_centre_line(np.array([5.0, -3.0]), square) == pytest.approx(3.0)
    assert distance_to_centre_line(np.array([12.0, 12.0]), square) == pytest.approx(np.hypot(2, 2))


def test_oracle_drives_on_the_road_and_a_blind_policy_does_not():
    seed = held_out_seeds(1)[0]
    good = drive(OraclePolicy(), seed, max_steps=300)
    bad = drive(StraightPolicy(), seed, max_steps=300)
    assert good.off_road_fraction < 0.02
    assert bad.off_road_fraction > 0.3
    assert good.lap_fraction > bad.lap_fraction and good.reward > bad.reward


def test_parallel_evaluation_matches_serial():
    seeds = held_out_seeds(2)
    serial = evaluate_closed_loop(OraclePolicy, seeds, max_steps=100, workers=1, progress=False)
    parallel = evaluate_closed_loop(OraclePolicy, seeds, max_steps=100, workers=2, progress=False)
    assert serial == parallel
    s = summarise(serial)
    assert s["tracks"] == 2 and 0 < s["lap_fraction"] < 1


class ReplayPolicy:
    """Replays recorded actions and keeps every frame it is shown."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions, self.seen = actions, []

    def reset(self, sim) -> None:
        self.seen.clear()

    def act(self, frame: np.ndarray) -> np.ndarray:
        self.seen.append(frame)
        return self.actions[len(self.seen) - 1]


@pytest.mark.parametrize("camera,size", [("hood", 64), ("top", 96)])
def test_closed_loop_shows_the_driver_the_camera_it_was_recorded_with(tmp_path, camera, size):
    """Replaying a recorded episode's actions in closed loop shows the policy exactly the
    recorded frames: a hood-trained driver is evaluated on hood frames, not top-down ones."""
    from gazedrive.data.store import DatasetReader
    from gazedrive.sim.collect import CollectConfig, collect

    config = CollectConfig(episodes=1, max_steps=25, camera=camera, frame_size=size)
    collect(config, tmp_path / "data", progress=False)
    episode = DatasetReader(tmp_path / "data").load_episode(0)
    executed = episode.table[list(K.EXECUTED_COLUMNS)].to_numpy(np.float32)
    policy = ReplayPolicy(executed)
    drive(policy, config.track_seed(0), max_steps=25, camera=camera, frame_size=size)
    assert np.array_equal(np.stack(policy.seen), episode.frames)
