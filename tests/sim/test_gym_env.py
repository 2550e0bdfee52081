"""The Gymnasium environments: registration, the API checker, frames, info and gaze."""

from __future__ import annotations

import functools
import itertools
import os
import subprocess
import sys
import warnings
from dataclasses import asdict

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gazedrive
from gazedrive.data.hud import mask_hud
from gazedrive.gaze.synth.episodes import SynthGazeConfig, synthesize
from gazedrive.gaze.synth.online import make_env
from gazedrive.gaze.synth.road import KINDS
from gazedrive.policy_factory import PolicyFactory
from gazedrive.sim.base import CarState
from gazedrive.sim.collect import CollectConfig, record_episode
from gazedrive.sim.gym_env import CarRacingCameraEnv
from gazedrive.sim.lockstep import DriveGroup, DriveSpec, run_groups
from gazedrive.sim.oracle import OracleParams, PurePursuitOracle
from gazedrive.sim.top_camera import TopDownCamera

IDS = ("gazedrive/CarRacingHood-v0", "gazedrive/CarRacingTop-v0")


def test_import_is_light_and_the_issue_one_liner_steps_an_episode():
    # A fresh interpreter: gazedrive is imported before gymnasium, as in the issue.
    code = (
        "import sys, gazedrive; assert 'gymnasium' not in sys.modules; "
        "assert 'torch' not in sys.modules; "
        "import gymnasium as g; e = g.make('gazedrive/CarRacingHood-v0', max_episode_steps=25); "
        "obs, info = e.reset(seed=1); done = False; n = 0\n"
        "while not done:\n"
        "    obs, r, term, trunc, info = e.step(e.action_space.sample()); n += 1; done = term or trunc\n"
        "assert n == 25 and trunc and obs['frame'].shape == (96, 96, 3); print('ok', n)"
    )
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "ok 25" in out.stdout


def test_registered_ids_and_module_colon_form():
    for env_id in IDS:
        assert env_id in gym.registry
        assert gym.registry[env_id].max_episode_steps == 1000
    gazedrive.register_envs()  # idempotent
    env = gym.make("gazedrive:gazedrive/CarRacingTop-v0")
    assert env.unwrapped.view.camera == "top"
    env.close()


def _quiet_check(env: gym.Env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    return [str(w.message) for w in caught if "__module__ attribute" not in str(w.message)]


@pytest.mark.parametrize("env_id", IDS)
def test_passes_the_gymnasium_env_checker(env_id):
    env = gym.make(env_id, synthetic_gaze=True)
    assert _quiet_check(env.unwrapped) == []
    # Through the registered wrappers the checker only notes that they are there.
    messages = _quiet_check(env)
    assert all("different from the unwrapped" in m for m in messages), messages
    env.close()


def test_observations_spaces_info_and_render():
    env = gym.make("gazedrive/CarRacingTop-v0", render_mode="rgb_array")
    assert env.action_space == gym.spaces.Box(
        np.array([-1, 0, 0], np.float32), np.array([1, 1, 1], np.float32)
    )
    obs, info = env.reset(seed=5)
    for _ in range(30):
        obs, *_, info = env.step(np.array([0.0, 1.0, 0.0], np.float32))
    assert obs in env.observation_space
    assert obs["speed"].dtype == np.float32 and obs["speed"].shape == (1,)
    assert obs["speed"][0] > 1.0 and obs["speed"][0] == pytest.approx(info["speed"], rel=1e-6)
    shown = env.render()
    assert shown.shape == (96, 96, 3) and shown[-12:].any()  # the HUD, as rendered
    assert not obs["frame"][-12:].any()  # ...and zeroed in the observation
    np.testing.assert_array_equal(obs["frame"], mask_hud(shown))
    for key in ("x", "y", "heading", "speed", "lap_finished", "tiles_visited", "track_tiles"):
        assert key in info
    assert info["track_seed"] == 5 and info["lap_finished"] is False
    assert 0 < info["tiles_visited"] <= info["track_tiles"]
    env.close()
    env.close()


def test_hood_frames_any_size_and_input_checks():
    env = gym.make("gazedrive/CarRacingHood-v0", frame_size=64)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(3, np.float32))
    obs, _ = env.reset(seed=2)
    assert obs["frame"].shape == (64, 64, 3) and obs["frame"][-8:].any()  # no HUD to mask
    with pytest.raises(ValueError, match="3 finite numbers"):
        env.step(np.array([0.0, np.nan, 0.0]))
    env.close()
    with pytest.raises(ValueError, match="camera must be one of"):
        CarRacingCameraEnv(camera="side")
    with pytest.raises(ValueError, match="96×96 only"):
        CarRacingCameraEnv(camera="top", frame_size=64)
    with pytest.raises(ValueError, match="render_mode"):
        CarRacingCameraEnv(render_mode="human")
    # the sizes collect and drive refuse, refused by the env too (one check, in CameraView)
    for size in (8, 5000):
        with pytest.raises(ValueError, match=f"between 16 and 1024, got {size}"):
            gym.make("gazedrive/CarRacingHood-v0", frame_size=size)


def test_frames_match_what_collect_records():
    # reset(seed=s) drives track seed s: replaying a collected episode's executed actions
    # gives its recorded frames exactly.
    episode = record_episode(CollectConfig(episodes=1, max_steps=12, camera="hood"), 0)
    env = gym.make("gazedrive/CarRacingHood-v0")
    obs, info = env.reset(seed=episode.meta["seed"])
    executed = episode.table[["exec_steer", "exec_gas", "exec_brake"]].to_numpy(np.float32)
    for t in range(len(executed) - 1):
        np.testing.assert_array_equal(obs["frame"], episode.frames[t])
        assert info["x"] == pytest.approx(float(episode.table["x"][t]), abs=1e-4)
        obs, *_, info = env.step(executed[t])
    env.close()


def _drive_with_gaze(seed: int, steps: int, camera: str = "top") -> list[dict]:
    env = gym.make(f"gazedrive/CarRacing{camera.title()}-v0", synthetic_gaze=True)
    _, info = env.reset(seed=seed)
    oracle = PurePursuitOracle(env.unwrapped.track, OracleParams())
    infos = [info]
    for _ in range(steps):
        car = CarState(info["x"], info["y"], info["heading"], info["speed"])
        *_, info = env.step(oracle.act(car).action)
        infos.append(info)
    env.close()
    return infos


def test_synthetic_gaze_follows_the_road_ahead_and_is_reproducible():
    infos = _drive_with_gaze(seed=3, steps=150)
    gaze = np.array([i["gaze"] for i in infos])
    valid = np.array([i["gaze_valid"] for i in infos])
    assert gaze.dtype == np.float32 and valid.mean() > 0.95  # the oracle stays on the road
    g = gaze[valid]
    assert np.all((g >= 0) & (g[:, :1] < 96) & (g[:, 1:] < 84))  # never on the HUD
    assert np.median(g[:, 1]) < 72  # ahead of the car (row 72 in the top view)
    kinds = [i["gaze_kind"] for i in infos]
    assert set(kinds) <= set(KINDS)
    # Fixations of ~280 ms at 50 fps: a new one every ~14 frames, each holding its point.
    changes = sum(a != b for a, b in itertools.pairwise(kinds))
    steps = np.linalg.norm(np.diff(g, axis=0), axis=1)
    assert 2 <= changes <= 40 and np.median(steps) < 1.5
    again = np.array([i["gaze"] for i in _drive_with_gaze(seed=3, steps=150)])
    np.testing.assert_array_equal(gaze, again)


def test_online_gaze_matches_the_offline_model_on_the_same_drive():
    # The same oracle drive, gazed at by the offline model (tracker error off) and by the
    # env's frame-by-frame run of it: different random fixations, the same distribution.
    episode = record_episode(CollectConfig(episodes=1, max_steps=400), 0)
    config = SynthGazeConfig(accuracy_deg=0.0, precision_deg=0.0)
    stream, _ = synthesize(episode.table, episode.track, episode.meta, TopDownCamera(), config)
    offline = np.stack([stream.x, stream.y], 1)[stream.valid]
    env = gym.make("gazedrive/CarRacingTop-v0", synthetic_gaze=True)
    _, info = env.reset(seed=episode.meta["seed"])
    online = [info["gaze"]]
    for action in episode.table[["exec_steer", "exec_gas", "exec_brake"]].to_numpy()[:-1]:
        *_, info = env.step(action)
        online.append(info["gaze"])
    env.close()
    online = np.array(online)
    np.testing.assert_allclose(np.nanmean(online, 0), offline.mean(0), atol=4.0)
    np.testing.assert_allclose(np.nanstd(online, 0), offline.std(0), rtol=0.25)


class GazeRecordingPolicy(PolicyFactory):
    """A picklable factory whose policy takes the gaze point: steers by a fixed rule and
    keeps every gaze point it was given (one worker, in-process)."""

    takes_gaze = True

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []
        self.make_env = functools.partial(make_env, synthetic_gaze=True)

    def build(self):
        def act(frames, speeds, gaze):
            self.seen.append(np.array(gaze))
            return np.tile(np.array([[0.0, 0.3, 0.0]], np.float32), (len(frames), 1))

        return act


def test_closed_loop_drives_the_gymnasium_env_and_hands_its_gaze_to_the_policy():
    # The closed loop's drives are the registered env: stepping gymnasium.make's env with the
    # same actions gives the same rewards, and the policy is shown the env's info["gaze"].
    factory = GazeRecordingPolicy()
    seeds, steps = [900_000, 900_001], 40
    results = run_groups(
        [DriveSpec(seed=s, max_steps=steps) for s in seeds],
        factory,
        camera="hood",
        frame_size=64,
        progress=False,
        group_size=2,  # one group: the policy sees both tracks' gaze per call
    )
    seen = np.stack(factory.seen)  # (steps, 2 tracks, 2)
    assert seen.shape == (steps, 2, 2)
    for k, seed in enumerate(seeds):
        env = gym.make(
            "gazedrive/CarRacingHood-v0",
            frame_size=64,
            synthetic_gaze=True,
            max_episode_steps=steps,
        )
        _, info = env.reset(seed=seed)
        gaze, total = [info["gaze"]], 0.0
        for _ in range(steps - 1):
            _, reward, _, _, info = env.step(np.array([0.0, 0.3, 0.0], np.float32))
            gaze.append(info["gaze"])
            total += reward
        _, reward, _, truncated, _ = env.step(np.array([0.0, 0.3, 0.0], np.float32))
        env.close()
        assert truncated and results[k]["steps"] == steps
        assert results[k]["reward"] == pytest.approx(total + reward, abs=1e-9)
        np.testing.assert_array_equal(seen[:, k], np.stack(gaze))
        assert np.isfinite(seen[:, k]).all(1).mean() > 0.8  # the eye is on the road ahead


def test_a_policy_without_gaze_gets_none_and_nan_gaze_is_what_a_bare_env_gives():
    specs = [asdict(DriveSpec(seed=3, max_steps=5))]
    group = DriveGroup(specs, "hood", 32, asdict(OracleParams()), oracle_name="pursuit")
    assert isinstance(group.drives[0].env.unwrapped, CarRacingCameraEnv)
    assert np.isnan(group.gaze()).all() and group.gaze().shape == (1, 2)
    group.close()
