"""The front door: the lock the README's install uses pins everything pyproject asks for.

A new user runs `pip install -c constraints.txt -e ".[dev]"` (README, .ci/run). If a
dependency added to pyproject.toml is missing from the lock, or the lock pins a version
outside pyproject's range, pip would pick the newest on the day (how pytest 9.2 once broke
a fresh venv) or refuse to install: both are caught here, before a user meets them.
"""

from __future__ import annotations

from pathlib import Path

import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]


def lock() -> dict[str, Version]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        assert sep, f"constraints.txt: {line!r} is not NAME==VERSION"
        pins[canonicalize_name(name)] = Version(version)
    return pins


def requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = [*project["dependencies"], *project["optional-dependencies"]["dev"]]
    return [Requirement(r) for r in wanted]


def test_every_dependency_of_the_install_is_pinned_within_its_range():
    pins = lock()
    for req in requirements():
        if req.marker is not None and not req.marker.evaluate():
            continue
        name = canonicalize_name(req.name)
        assert name in pins, f"constraints.txt does not pin {req.name} (pyproject: {req})"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"constraints.txt pins {req.name}=={pins[name]}, outside pyproject's {req.specifier}"
        )
        for extra in req.extras:  # gymnasium[box2d] → its extra's packages are pinned too
            assert extra != "box2d" or canonicalize_name("box2d") in pins


def test_the_readme_and_ci_install_through_the_lock():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    command = 'pip install -c constraints.txt -e ".[dev]"'
    assert command in readme
    assert command.replace("pip install", "pip install -q") in ci
    assert "python -m venv" in ci  # CI builds a fresh venv, as a new user does
