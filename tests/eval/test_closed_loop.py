"""Closed-loop driving on held-out tracks with the real simulator."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest

from fixtures.benchmarks import benchmark_module
from gazedrive import constants
from gazedrive.eval.closed_loop import (
    OraclePolicy,
    distance_to_centre_line,
    drive,
    evaluate_closed_loop,
    held_out_seeds,
    summarise,
)
from gazedrive.sim.lockstep import (
    GROUP_SIZE,
    MIN_GROUPS,
    DriveGroup,
    DriveSpec,
    PolicyFactory,
    group_starts,
    run_groups,
    run_jobs,
)

run_drives = benchmark_module("lockstep_central").run_drives  # the central lockstep


class StraightPolicy:
    """Full throttle, wheel straight: leaves the road at the first bend."""

    def reset(self, sim) -> None:
        pass

    def act(self, frame: np.ndarray, speed: float) -> np.ndarray:
        return np.array([0.0, 0.5, 0.0])


def road_follower(frame: np.ndarray, speed: float) -> np.ndarray:
    """A fixed pixel policy: steer towards the grey road pixels ahead, hold ~30 units/s.
    Its actions depend on the frame and the speed only, so a drive is reproducible."""
    rows = frame[40:70].astype(np.int16)
    grey = (np.abs(rows[..., 0] - rows[..., 1]) < 12) & (rows[..., 0] > 80) & (rows[..., 0] < 130)
    cols = np.nonzero(grey)[1]
    steer = 0.0 if len(cols) == 0 else float(np.clip((cols.mean() - 48) / 20, -1, 1))
    return np.array([steer, 0.3 if speed < 30 else 0.0, 0.0], np.float32)


class FollowerPolicy:
    """``road_follower`` with the one-track policy interface."""

    def reset(self, sim) -> None:
        pass

    def act(self, frame: np.ndarray, speed: float) -> np.ndarray:
        return road_follower(frame, speed)


def batch_follower(frames: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    return np.stack([road_follower(f, s) for f, s in zip(frames, speeds, strict=True)])


class Follower(PolicyFactory):
    """The policy factory a worker calls (picklable: a module-level class)."""

    def build(self):
        return batch_follower


make_follower = Follower()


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


def test_lockstep_gives_the_one_track_results_for_a_fixed_policy():
    """Three tracks of different lengths stepped together (two worker processes, and in
    this process; centrally, and in groups batched inside each worker) give exactly what
    driving each track alone gives."""
    seeds, steps = held_out_seeds(3), [120, 90, 60]
    alone = [
        asdict(drive(FollowerPolicy(), s, max_steps=n)) for s, n in zip(seeds, steps, strict=True)
    ]
    specs = [DriveSpec(seed=s, max_steps=n) for s, n in zip(seeds, steps, strict=True)]
    local = run_drives(specs, batch_follower, workers=1, progress=False)
    parallel = run_drives(specs, batch_follower, workers=2, progress=False)
    grouped = run_groups(specs, make_follower, workers=2, progress=False, group_size=2)
    for a, b, c, d in zip(alone, local, parallel, grouped, strict=True):
        assert b == c == d
        assert {k: b[k] for k in a} == a
    assert [r["steps"] for r in local] == steps
    assert len({r["reward"] for r in local}) == 3  # three different drives


class Straight(PolicyFactory):
    """A second fixed batch policy (picklable): wheel straight, a little throttle."""

    def build(self):
        def act(frames: np.ndarray, speeds: np.ndarray) -> np.ndarray:
            return np.tile(np.array([[0.0, 0.4, 0.0]], np.float32), (len(frames), 1))

        return act


make_straight = Straight()


@pytest.mark.parametrize("n", [0, 1, 2, 3, 5, 6, 7, 10, 11, 20, 23])
def test_default_groups_are_balanced_and_share_two_workers(n):
    starts = group_starts(n)
    sizes = np.diff([*starts, n])
    assert sizes.sum() == n and (sizes >= 1).all() and (sizes <= GROUP_SIZE).all()
    assert len(sizes) >= min(n, MIN_GROUPS)  # 6 drives: 3 + 3, not 5 + 1
    assert len(sizes) == 0 or sizes.max() - sizes.min() <= 1
    assert len(sizes) == max(-(-n // GROUP_SIZE), min(n, MIN_GROUPS))  # no more than needed
    assert group_starts(n, group_size=2) == list(range(0, n, 2))


def test_pooled_jobs_give_each_policy_its_own_results():
    # Several drivers' drives queued on one pool (evaluation's way) give each driver what
    # driving it alone gives; the oracle is a job too.
    seeds = held_out_seeds(3)
    follow = [DriveSpec(seed=s, max_steps=n) for s, n in zip(seeds, [70, 50, 60], strict=True)]
    straight = [DriveSpec(seed=s, max_steps=40) for s in seeds[:2]]
    oracle = [DriveSpec(seed=seeds[2], max_steps=30)]
    jobs = [(follow, make_follower), (straight, make_straight), (oracle, None)]
    pooled = run_jobs(jobs, workers=2, progress=False)
    alone = [run_groups(specs, policy, progress=False) for specs, policy in jobs]
    assert pooled == alone
    assert [r["steps"] for r in pooled[0]] == [70, 50, 60]
    assert pooled[0][0]["reward"] != pooled[1][0]["reward"]  # different policies, same track
    assert pooled[2][0]["oracle_steps"] == 30


def test_lockstep_oracle_matches_the_one_track_oracle():
    seeds = held_out_seeds(2)
    alone = [asdict(drive(OraclePolicy(), s, max_steps=100)) for s in seeds]
    batched = evaluate_closed_loop(None, seeds, max_steps=100, workers=2, progress=False)
    same = [k for k in alone[0] if k != "oracle_steps"]  # counted by the lockstep only
    assert [{k: r[k] for k in same} for r in batched] == [{k: a[k] for k in same} for a in alone]
    assert all(r["oracle_steps"] == r["steps"] == 100 for r in batched)
    s = summarise(batched)
    assert s["tracks"] == 2 and 0 < s["lap_fraction"] < 1


class ReplayPolicy:
    """Replays recorded actions and keeps every frame it is shown."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions, self.seen = actions, []

    def reset(self, sim) -> None:
        self.seen.clear()

    def act(self, frame: np.ndarray, speed: float) -> np.ndarray:
        self.seen.append(frame)
        return self.actions[len(self.seen) - 1]


@pytest.mark.parametrize("camera,size", [("hood", 64), ("top", 96)])
def test_closed_loop_shows_the_driver_the_camera_it_was_recorded_with(tmp_path, camera, size):
    """Replaying a recorded episode's actions in closed loop shows the policy exactly the
    recorded frames: a hood-trained driver is evaluated on hood frames, not top-down ones."""
    from gazedrive.data.reader import DatasetReader
    from gazedrive.sim.collect import CollectConfig, collect

    config = CollectConfig(episodes=1, max_steps=25, camera=camera, frame_size=size)
    collect(config, tmp_path / "data", progress=False)
    episode = DatasetReader(tmp_path / "data").load_episode(0)
    executed = episode.table[list(constants.EXECUTED_COLUMNS)].to_numpy(np.float32)
    policy = ReplayPolicy(executed)
    drive(policy, config.track_seed(0), max_steps=25, camera=camera, frame_size=size)
    assert np.array_equal(np.stack(policy.seen), episode.frames)


def test_the_oracle_drives_without_drawing_frames_and_scores_the_same():
    # Nobody looks at the oracle's frames: its drives skip the hood render (most of a
    # step's cost) and must score exactly as drives that draw every frame.
    from gazedrive.sim.oracle import OracleParams

    specs = [asdict(DriveSpec(seed=s, max_steps=300)) for s in held_out_seeds(2)]
    oracle = asdict(OracleParams())
    results = {}
    for looks in (True, False):
        group = DriveGroup(specs, "hood", 96, oracle, looks=looks, oracle_name="pursuit")
        first = [d.base.frame.copy() for d in group.drives]
        live, _, _ = group.observe()
        while live:
            live, _, _ = group.step(None)
        drew = [
            not np.array_equal(d.base.frame, f) for d, f in zip(group.drives, first, strict=True)
        ]
        assert drew == [looks] * len(specs)  # blind: the reset frame is still the last one
        results[looks] = group.close()
    assert results[False] == results[True]
    assert all(r["steps"] == 300 and r["lap_fraction"] > 0.2 for r in results[False])


def test_a_policy_driving_alone_never_builds_the_oracle():
    # The racing oracle's line costs ~0.4 s a track: built only for drives that ask it (the
    # oracle's own, a β-mixture, a recorded DAgger drive), never for evaluation's drives.
    from gazedrive.sim.drive import Drive

    alone = Drive(DriveSpec(seed=3, max_steps=5), "hood", 32, None, oracle_name="racing")
    mixed = Drive(DriveSpec(seed=3, max_steps=5, beta=0.5), "hood", 32, None, oracle_name="racing")
    try:
        for _ in range(5):
            alone.step(np.array([0.0, 0.5, 0.0], np.float32))
            mixed.step(np.array([0.0, 0.5, 0.0], np.float32))
        assert alone._oracle is None and mixed._oracle is not None
    finally:
        alone.env.close()
        mixed.env.close()
    with pytest.raises(ValueError, match="oracle 'racing' has no parameter"):
        Drive(DriveSpec(seed=3, max_steps=5), "hood", 32, {"horizon": 1.0}, oracle_name="racing")
