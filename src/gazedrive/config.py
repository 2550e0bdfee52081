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
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar

from gazedrive.errors import GazedriveError
from gazedrive.io import write_json

C = TypeVar("C", bound="StageConfig")


@dataclasses.dataclass(frozen=True)
class StageConfig:
    """A stage's settings. Each field's bounds are its metadata's (``choices``, ``positive``,
    ``range``: see :mod:`gazedrive.cli.config_options`), checked on construction by
    :func:`check_fields`, so a config built in Python is held to the same bounds as the
    command line's; a subclass's own ``__post_init__`` adds the rules across fields."""

    def __post_init__(self) -> None:
        check_fields(self)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        # A subclass's own __post_init__ (its rules across fields) runs after the field
        # checks, which it may rely on; one without inherits the checks as they are.
        super().__init_subclass__(**kwargs)
        own = cls.__dict__.get("__post_init__")
        if own is None:
            return

        def __post_init__(self: StageConfig) -> None:
            check_fields(self)
            own(self)

        __post_init__.__doc__ = own.__doc__
        cls.__post_init__ = __post_init__  # type: ignore[method-assign]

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


def check_fields(config: Any) -> None:
    """Raise ValueError unless every field of the dataclass ``config`` lies within its
    metadata's bounds: ``choices`` (each item, for a sequence), ``positive`` and ``range``
    (each number, in the option's unit: × ``scale``; inclusive, but for the end ``open``
    names: "low", "high" or "both"). The message starts with the field's
    name, which the command line turns into the option typed. None, and the value a field's
    metadata names ``unset``, pass as they are: they stand for a value resolved at run time
    (``threads`` 0: torch's count)."""
    for f in dataclasses.fields(config):
        value, meta = getattr(config, f.name), f.metadata
        if value is None or ("unset" in meta and value == meta["unset"]):
            continue
        for item in value if isinstance(value, tuple | list) else (value,):
            choices = meta.get("choices")
            if choices is not None and _hashable(item) and item not in tuple(choices):
                raise ValueError(
                    f"{f.name} {item!r}: expected one of {', '.join(map(str, choices))}"
                )
            numeric = meta.get("positive") or meta.get("range") is not None
            if numeric and (isinstance(item, bool) or not isinstance(item, int | float)):
                raise ValueError(f"{f.name} {item!r}: expected a number")
            if numeric and f.type in (int, "int") and not isinstance(item, int):
                raise ValueError(f"{f.name} {item!r}: expected a whole number")
            if numeric and isinstance(item, float) and not math.isfinite(item):
                raise ValueError(f"{f.name} {item!r}: expected a finite number")
            if numeric:
                scale = meta.get("scale")
                check_bounds(
                    f.name,
                    item * scale if scale is not None else item,
                    whole=isinstance(item, int) and "float" not in str(f.type),
                    positive=bool(meta.get("positive")),
                    bounds=meta.get("range"),
                    open_end=meta.get("open", ""),
                )


OPEN_ENDS = ("", "low", "high", "both")


def check_bounds(
    label: str,
    value: float,
    *,
    whole: bool,
    positive: bool = False,
    bounds: tuple[float | None, float | None] | None = None,
    open_end: str = "",
) -> None:
    """Raise ValueError ``"<label> <value>: expected ..."`` for a number ≤ 0 where it must be
    positive, or outside ``bounds`` (inclusive but for ``open_end``: "low", "high" or
    "both"); the one bound check of configs and the command line (which labels it with the
    option typed)."""

    def shown() -> str:  # only where it fails: other options' values need not be numbers
        return str(value) if isinstance(value, int) else f"{value:g}"

    if positive and not value > 0:
        raise ValueError(f"{label} {shown()}: expected a number > 0")
    if bounds is not None:
        low, high = bounds
        low_open, high_open = open_end in ("low", "both"), open_end in ("high", "both")
        below = low is not None and not (value > low if low_open else value >= low)
        above = high is not None and not (value < high if high_open else value <= high)
        if below or above:
            raise ValueError(f"{label} {shown()}: expected {bounds_text(bounds, whole, open_end)}")


def bounds_text(
    bounds: tuple[float | None, float | None] | None, whole: bool, open_end: str = ""
) -> str:
    """``a whole number in [0, 39]``, ``a number in (0, 1)``, ``a number ≥ 0``: what a ranged
    value may be."""
    what = "a whole number" if whole else "a number"
    low, high = bounds or (None, None)
    low_open, high_open = open_end in ("low", "both"), open_end in ("high", "both")
    if low is not None and high is not None:
        return f"{what} in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f"{what} {'>' if low_open else '≥'} {low:g}"
    return f"{what} {'<' if high_open else '≤'} {high:g}" if high is not None else what


def _hashable(value: Any) -> bool:
    try:
        hash(value)
    except TypeError:
        return False
    return True


def option_flag(f: dataclasses.Field) -> str:
    """The command-line option of a config field: its metadata's ``flag``, else
    ``--kebab-name`` (``--no-kebab-name`` for a flag that is on by default). The one naming
    rule: :mod:`gazedrive.cli.config_options` builds the parser with it, messages name options by it."""
    flag = f.metadata.get("flag")
    if flag is not None:
        return str(flag)
    kebab = f.name.replace("_", "-")
    return f"--no-{kebab}" if f.type in (bool, "bool") and f.default is True else f"--{kebab}"


def option_names(config_cls: type, exclude: tuple[str, ...] = ()) -> dict[str, str]:
    """Field → the option a user typed it as, for the fields of ``config_cls`` that take a
    value. A switch (``--no-aug``) is left out: "include_aug True → False" says more than the
    switch's name beside two booleans."""
    return {
        f.name: option_flag(f)
        for f in dataclasses.fields(config_cls)
        if f.name not in exclude and f.type not in (bool, "bool")
    }


_UNSET = object()


@dataclasses.dataclass(frozen=True)
class ResumeRule:
    """What one stage requires of a folder's saved settings to continue it, as data; the
    comparison and the message are :func:`check_resume`'s, the same for every stage.

    ``ignored``: settings that may change, as they do not change the results (a worker
    count, how many episodes to add). ``must_match``: compare only these (None: every setting
    either side holds); naming what must match keeps a setting added later from locking old
    folders. ``missing``: what a setting only one side holds means: ``"none"``, it counts
    as None; ``"default"``, it is an option added (or dropped) since the folder was written,
    whose run used its default: not compared; ``"differs"``, it differs from any value (a file
    that must describe its folder exactly). ``option_names``: setting → the option a user
    types (others are shown by their own name). ``refusal`` and ``hint``: what the message
    says went wrong (default: "cannot resume with different <stage> settings") and how to go
    on instead.
    """

    stage: str
    ignored: frozenset[str] = frozenset()
    must_match: tuple[str, ...] | None = None
    missing: Literal["none", "default", "differs"] = "none"
    option_names: Mapping[str, str] = dataclasses.field(default_factory=dict)
    refusal: str = ""
    hint: str = "use the original ones or another --out"

    def changes(self, saved: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
        """The settings that differ and may not, sorted."""
        keys = set(self.must_match) if self.must_match is not None else {*saved, *now}
        if self.missing == "default":
            keys &= set(saved) & set(now)
        absent = _UNSET if self.missing == "differs" else None
        return sorted(k for k in keys - self.ignored if saved.get(k, absent) != now.get(k, absent))


def check_resume(
    path: str | Path, saved: Mapping[str, Any], now: Mapping[str, Any], rule: ResumeRule
) -> None:
    """Refuse to continue the folder whose saved settings ``path`` holds (``saved``) with
    settings (``now``) that differ where ``rule`` says they must not: one message names the
    file, each changed setting (saved → now) and what to do instead. ``now`` goes through
    JSON first, as ``saved`` did: a tuple saved reads back as a list."""
    now = json.loads(json.dumps(dict(now), default=str))
    changed = rule.changes(saved, now)
    if not changed:
        return
    shown = ", ".join(
        f"{rule.option_names.get(k, k)} {_shown(saved, k)} → {_shown(now, k)}" for k in changed
    )
    refusal = rule.refusal or f"cannot resume with different {rule.stage} settings"
    raise GazedriveError(f"{path}: {refusal}: {shown}; {rule.hint}")


def _shown(values: Mapping[str, Any], key: str) -> str:
    value = values.get(key, _UNSET)
    return "unset" if value is _UNSET else repr(value)
