"""Scale-out on Ray (gazedrive.parallel): the same episodes and drives as the local pool.

The tests marked ``ray`` need the optional extra (``pip install 'gazedrive[ray]'``) and skip
without it; CI installs only ``.[dev]``. They start one local Ray instance of 2 CPUs for the
module. The others check that Ray stays optional: nothing imports it unless asked, and
``--ray`` without it is a one-line error.
"""

from __future__ import annotations

import importlib.util
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from gazedrive.cli import main
from gazedrive.errors import GazedriveError
from gazedrive.parallel import Executor, require_folder
from gazedrive.sim.collect import CollectConfig, collect
from gazedrive.sim.lockstep import DriveSpec, run_groups

HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = [
    pytest.mark.ray,
    pytest.mark.skipif(not HAVE_RAY, reason="ray is not installed: pip install 'gazedrive[ray]'"),
]


def ray_test(fn):
    for mark in needs_ray:
        fn = mark(fn)
    return fn


@pytest.fixture(scope="module")
def local_ray():
    import ray

    # Workers inherit this environment (PYTHONPATH, SDL_VIDEODRIVER) from the driver.
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def episode_contents(root: Path) -> dict[str, bytes]:
    """Every file of a dataset, relative path → bytes; an .npz by its members' bytes (the
    zip container stamps each member with the time it was written)."""
    out = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = str(path.relative_to(root))
        if path.suffix == ".npz":
            with zipfile.ZipFile(path) as z:
                for name in sorted(z.namelist()):
                    out[f"{rel}:{name}"] = z.read(name)
        else:
            out[rel] = path.read_bytes()
    return out


@ray_test
def test_executor_maps_in_order_on_ray(local_ray):
    jobs = list(range(10))
    assert list(Executor(ray="auto").map(math.factorial, jobs)) == [math.factorial(j) for j in jobs]
    assert list(Executor(ray="auto").map(math.factorial, [])) == []


@ray_test
def test_a_job_gets_the_cpus_it_asks_for_on_ray(local_ray):
    """A whole study run (its training threads and drive processes) asks for --workers CPUs."""

    def assigned_cpus(job: int) -> float:
        import ray

        return ray.get_runtime_context().get_assigned_resources().get("CPU", 0.0)

    assert list(Executor(ray="auto", cpus_per_job=2).map(assigned_cpus, [0, 1])) == [2.0, 2.0]
    assert list(Executor(ray="auto").map(assigned_cpus, [0])) == [1.0]


@ray_test
def test_a_failing_job_raises_its_own_error_on_ray(local_ray, tmp_path):
    with pytest.raises(GazedriveError, match="no such folder"):
        list(Executor(ray="auto").map(require_folder, [str(tmp_path), str(tmp_path / "gone")]))


@ray_test
def test_collect_on_ray_writes_the_local_pools_episodes(local_ray, tmp_path):
    config = CollectConfig(episodes=2, max_steps=40, noise=0.3)
    pool = collect(config, tmp_path / "pool", workers=2, progress=False)
    on_ray = collect(config, tmp_path / "ray", ray="auto", progress=False)
    assert pool.equals(on_ray)
    a, b = episode_contents(tmp_path / "pool"), episode_contents(tmp_path / "ray")
    assert len([k for k in a if k.startswith("data/")]) == 2
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == b[key], key


@ray_test
def test_run_groups_on_ray_gives_the_local_pools_drives(local_ray, tmp_path):
    def specs(root: Path) -> list[DriveSpec]:
        root.mkdir()
        return [
            DriveSpec(seed=s, max_steps=40, record_to=str(root), episode_index=i)
            for i, s in enumerate((900_000, 900_001))
        ]

    # group_size 1: two groups, so the pool really runs two processes.
    kw = {"progress": False, "group_size": 1}
    pool = run_groups(specs(tmp_path / "pool"), None, workers=2, **kw)
    on_ray = run_groups(specs(tmp_path / "ray"), None, ray="auto", **kw)
    assert pool == on_ray
    assert [r["steps"] for r in pool] == [40, 40]
    assert episode_contents(tmp_path / "pool") == episode_contents(tmp_path / "ray")


@ray_test
def test_collect_command_takes_ray(local_ray, tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["collect", "--episodes", "2", "--max-steps", "20", "--out", str(out)]
    assert main([*args, "--ray", "auto", "--no-progress"]) == 0
    assert "2 episodes, 40 frames" in capsys.readouterr().out


def test_ray_is_imported_only_when_asked_for():
    code = (
        "import sys, gazedrive, gazedrive.parallel, gazedrive.sim.collect, "
        "gazedrive.sim.lockstep, gazedrive.cli\n"
        "from gazedrive.parallel import Executor\n"
        "assert list(Executor(2).map(abs, [-1, -2, 3])) == [1, 2, 3]\n"
        "assert 'ray' not in sys.modules, 'ray was imported'; print('ok')"
    )
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_ray_missing_is_a_clear_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray → ImportError
    with pytest.raises(GazedriveError, match=r"pip install 'gazedrive\[ray\]'"):
        Executor(ray="auto")
    out = tmp_path / "never"
    args = ["collect", "--episodes", "1", "--max-steps", "5", "--out", str(out), "--ray", "auto"]
    assert main(args) != 0
    assert "pip install 'gazedrive[ray]'" in capsys.readouterr().err
    assert not out.exists()  # refused before anything was created


@pytest.mark.parametrize("verb", ["collect", "evaluate", "dagger", "reproduce"])
def test_every_simulator_verb_has_the_ray_option(verb, capsys):
    with pytest.raises(SystemExit):
        main([verb, "--help"])
    assert "--ray auto|ADDRESS|local" in capsys.readouterr().out


def test_executor_checks_its_arguments():
    with pytest.raises(GazedriveError, match="workers"):
        Executor(0)
    with pytest.raises(GazedriveError, match="--ray"):
        Executor(ray="  ")
