"""The racing oracle, the oracle registry and ``collect --oracle``, against real CarRacing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gazedrive.cli import main
from gazedrive.data.info import DatasetInfo
from gazedrive.eval.closed_loop import held_out_seeds
from gazedrive.sim.collect import CollectConfig
from gazedrive.sim.drive import CentreLine
from gazedrive.sim.env import ROAD_HALF_WIDTH, CarRacingSimulator
from gazedrive.sim.oracle import OracleParams, PurePursuitOracle
from gazedrive.sim.oracles import dataset_oracle, default_params, make_oracle
from gazedrive.sim.racing_oracle import (
    RacingOracle,
    RacingParams,
    curvature,
    racing_line,
    speed_profile,
)


def actions_of(make, seed: int, steps: int) -> tuple[np.ndarray, float]:
    """The actions the oracle ``make(track)`` executes over ``steps`` steps of track ``seed``
    and the car centre's largest distance from the centre line on the way."""
    sim = CarRacingSimulator(top_frames=False)
    try:
        sim.reset(seed)
        oracle, centre = make(sim.track()), CentreLine(sim.track()[:, 2:4])
        actions, farthest = [], 0.0
        for _ in range(steps):
            action = oracle.act(sim.car_state()).action
            actions.append(action)
            result = sim.step(action)
            farthest = max(farthest, centre.distance(sim.car_state().position))
            if result.terminated or result.truncated:
                break
        return np.array(actions), farthest
    finally:
        sim.close()


def test_the_registry_gives_the_pursuit_oracle_unchanged():
    by_name, _ = actions_of(lambda t: make_oracle(t, "pursuit"), seed=3, steps=80)
    direct, _ = actions_of(PurePursuitOracle, seed=3, steps=80)
    line = np.zeros((5, 4)) + np.arange(5)[:, None]
    assert isinstance(make_oracle(line, "pursuit"), PurePursuitOracle)
    assert isinstance(make_oracle(line), RacingOracle)  # the default for new datasets
    assert np.array_equal(by_name, direct)
    assert default_params("pursuit") == OracleParams().__dict__


def test_the_racing_oracle_stays_on_the_road_and_repeats_itself():
    first, farthest = actions_of(RacingOracle, seed=3, steps=250)
    again, _ = actions_of(lambda t: make_oracle(t, "racing"), seed=3, steps=250)
    assert len(first) == 250 and np.array_equal(first, again)
    assert farthest < ROAD_HALF_WIDTH  # the car's centre never left the road
    assert first[:, 1].max() == pytest.approx(1.0, abs=0.01)  # full throttle somewhere


def noisy_drive(seed: int, params: RacingParams, noise: float = 0.2) -> tuple[float, float]:
    """Reward and off-road fraction of one 1000-step drive under collect's steering noise
    (the same AR(1) perturbation as :func:`gazedrive.sim.collect.record_episode`)."""
    sim = CarRacingSimulator(top_frames=False)
    try:
        sim.reset(seed)
        oracle, centre = RacingOracle(sim.track(), params), CentreLine(sim.track()[:, 2:4])
        rng, perturbation, total, off, steps = np.random.default_rng([0, seed, 1]), 0.0, 0.0, 0, 0
        while steps < 1000:
            steps += 1
            action = oracle.act(sim.car_state()).action.copy()
            perturbation = 0.9 * perturbation + noise * math.sqrt(1 - 0.81) * rng.normal()
            action[0] = np.clip(action[0] + perturbation, -1.0, 1.0)
            result = sim.step(action)
            total += result.reward
            off += centre.distance(sim.car_state().position) > ROAD_HALF_WIDTH
            if result.terminated or result.truncated:
                break
        return total, off / steps
    finally:
        sim.close()


def test_the_racing_oracle_recovers_from_collects_steering_noise():
    # Without the recovery cap the plan's grip-limit speed holds off the line too: on track 0
    # under collect's noise the car slid off, spun and circled on the grass (reward ~100,
    # ~80 % of steps off the road). With it the car slows down off its line and comes back.
    reward, off_road = noisy_drive(0, RacingParams())
    never = RacingParams(line_tolerance=1e3, heading_tolerance=4.0)  # the cap never applies
    reward_without, off_without = noisy_drive(0, never)
    assert reward > 800 and off_road < 0.1
    assert reward_without < reward - 300 and off_without > 3 * off_road


def test_the_racing_line_is_a_pure_function_of_the_track_and_inside_the_road():
    sim = CarRacingSimulator(top_frames=False)
    sim.reset(5)
    track = sim.track()
    sim.close()
    a, b = racing_line(track, 2.5, 300), racing_line(track, 2.5, 300)
    assert np.array_equal(a, b)
    assert np.abs(a).max() <= ROAD_HALF_WIDTH - 2.5 + 1e-12
    assert np.abs(a).max() > 1.0  # it does use the road's width


def test_curvature_of_points_on_a_circle_is_one_over_the_radius():
    angles = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    circle = 20.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    assert curvature(circle) == pytest.approx(np.full(90, 1 / 20), rel=1e-9)


def test_speed_profile_worked_by_hand():
    # A closed path of 300 one-unit segments: straight but for a bend of radius 25 at
    # points 50..59. In the bend v = √(lateral·R) = √(100·25) = 50; 10 units before it the
    # car must still brake to 50 at 100 units/s²: v = √(50² + 2·100·10) = √4500; 5 units
    # after it, accelerating at 40 units/s²: v = √(50² + 2·40·5) = √2900; the top speed, 90,
    # from (90² − 50²)/(2·40) = 70 units after the bend to (90² − 50²)/(2·100) = 28 before
    # it (around the lap): at point 200, and not at 129 − 1 nor 22 + 1.
    kappa = np.zeros(300)
    kappa[50:60] = 1 / 25
    v = speed_profile(np.ones(300), kappa, 100.0, 100.0, 40.0, 90.0)
    assert v[50:60] == pytest.approx(np.full(10, 50.0))
    assert v[40] == pytest.approx(math.sqrt(4500))
    assert v[64] == pytest.approx(math.sqrt(2900))
    assert v[200] == pytest.approx(90.0) and v[129] == pytest.approx(90.0)
    assert v[128] < 90.0 and v[23] < 90.0 and v[22] == pytest.approx(90.0)
    # On a circle of radius 16 the grip alone sets the speed: √(100·16) = 40 everywhere.
    assert speed_profile(np.ones(50), np.full(50, 1 / 16), 100.0, 100.0, 40.0, 90.0) == (
        pytest.approx(np.full(50, 40.0))
    )


def test_parameters_of_another_oracle_are_refused():
    with pytest.raises(ValueError, match=r"oracle 'racing' has no parameter\(s\) lookahead_gain"):
        CollectConfig(oracle_name="racing", oracle={"lookahead_gain": 1.0})
    with pytest.raises(ValueError, match="oracle_name 'fast': expected one of pursuit, racing"):
        CollectConfig(oracle_name="fast")
    with pytest.raises(ValueError, match="margin must be below the road half width"):
        RacingParams(margin=7.0)
    # The field's untouched default (the default oracle's parameters) stands for the
    # named oracle's own defaults; new datasets are the racing oracle's.
    assert CollectConfig(oracle_name="pursuit").oracle == default_params("pursuit")
    assert CollectConfig().oracle == default_params("racing")
    assert CollectConfig().oracle_name == "racing"


def test_a_bad_oracle_name_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "ds"
    with pytest.raises(SystemExit) as exit_:
        main(["collect", "--oracle", "fast", "--episodes", "1", "--out", str(out)])
    assert exit_.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--oracle: invalid choice: 'fast'" in last and "'racing'" in last
    assert not out.exists()


def test_collect_with_the_racing_oracle_records_its_name(tmp_path):
    out = tmp_path / "racing"
    args = ["collect", "--oracle", "racing", "--episodes", "1", "--max-steps", "40"]
    assert main([*args, "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    collect = DatasetInfo.read(out).collect
    assert collect["oracle_name"] == "racing"
    assert dataset_oracle(collect) == ("racing", default_params("racing"))
    # A collect config from before oracles had names: the pursuit oracle recorded it; no
    # collect config at all (a person drove): today's default labels it.
    assert dataset_oracle({"noise": 0.2, "oracle": default_params("pursuit")})[0] == "pursuit"
    assert dataset_oracle({}) == ("racing", None)


@pytest.mark.slow
def test_the_racing_oracle_finishes_held_out_laps_fast():
    for seed in held_out_seeds(3):
        sim = CarRacingSimulator(top_frames=False)
        sim.reset(seed)
        oracle, total = RacingOracle(sim.track()), 0.0
        while True:
            result = sim.step(oracle.act(sim.car_state()).action)
            total += result.reward
            if result.terminated or result.truncated:
                break
        sim.close()
        assert result.lap_finished, f"track {seed}: lap not finished (reward {total:.0f})"
        assert total > 900, f"track {seed}: reward {total:.0f}"
