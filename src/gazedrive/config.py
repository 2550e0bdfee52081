"""Config dataclasses: validated on construction, saved as JSON beside every run's outputs.

Each stage keeps its own config dataclass beside its code (``CollectConfig`` in
``sim/collect.py`` and so on) and derives from :class:`StageConfig`, which gives every one
the same JSON round-trip, the same error for unknown keys, and a stable hash for naming
derived outputs after the config that made them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any, TypeVar

from gazedrive.errors import GazedriveError
from gazedrive.io import write_json

C = TypeVar("C", bound="StageConfig")


@dataclasses.dataclass(frozen=True)
class StageConfig:
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def config_hash(self, length: int = 10) -> str:
        text = json.dumps(self.to_dict(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:length]

    def save(self, path: str | Path) -> None:
        write_json(path, {"config": type(self).__name__, **self.to_dict()})

    @classmethod
    def from_dict(cls: type[C], data: dict[str, Any], source: str = "config") -> C:
        data = {k: v for k, v in data.items() if k != "config"}
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise GazedriveError(
                f"{source}: unknown field(s) {', '.join(unknown)} for {cls.__name__}; "
                f"expected some of {', '.join(sorted(names))}"
            )
        try:
            return cls(**data)
        except (TypeError, ValueError) as exc:
            raise GazedriveError(f"{source}: {exc}") from exc

    @classmethod
    def load(cls: type[C], path: str | Path) -> C:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise GazedriveError(f"{path}: cannot read config JSON ({exc})") from exc
        return cls.from_dict(data, source=str(path))


def check_resume_settings(
    path: Path, saved: dict, now: dict, what: str, free: tuple[str, ...] = ("workers",)
) -> None:
    """Refuse to resume the folder whose settings ``path`` holds (``saved``) with other ones
    (``now``), but for the ``free`` ones that do not change its results; DAgger's and the
    fusion study's. ``now`` goes through JSON first: a tuple saved reads back as a list."""
    now = json.loads(json.dumps(now))
    changed = sorted(k for k in {*saved, *now} if k not in free and saved.get(k) != now.get(k))
    if changed:
        was = ", ".join(f"{k} {saved.get(k)!r} (now {now.get(k)!r})" for k in changed)
        raise GazedriveError(
            f"{path}: cannot resume with different {what} settings: {was}; use the original "
            "ones or another --out"
        )
