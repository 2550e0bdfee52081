"""Command-line options built from a stage's config dataclass: a new option is one field.

A verb calls :func:`add_config_options` with its config class; every field becomes one
``--kebab-name`` option, its type from the annotation and its help text, choices and other
details from the field's metadata::

    epochs: int = field(default=20, metadata={"help": "passes over the fit episodes",
                                              "positive": True})

Metadata keys (all optional; a verb can set or override any of them per field with
``options={"field": {...}}``):

``help``          what the field does; the default is appended to it in ``--help``
``choices``       the allowed values
``metavar``       the value's name in ``--help`` (N for whole numbers, X for numbers)
``positive``      the value must be > 0
``range``         ``(low, high)``: the value must lie in [low, high] (either may be None: no
                  bound on that side), in the field's unit (a verb's ``scale`` converts it)
``open``          the ends of ``range`` the value may not equal: "low", "high" or "both"
``unset``         the default that stands for "not given" (resolved at run time), unchecked
``flag``          the option's name when it is not ``--kebab-name``
``scale``         the option is given in the field's unit × scale (``--max-age-ms`` for
                  ``max_age_s``: scale 1000)
``default_text``  what ``--help`` shows as the default (a default resolved at run time)
``tasks``         where one config serves several subcommands: those the field belongs to

Types: ``int``, ``float``, ``str``, ``bool`` (a flag that flips the default: ``--x`` for a
field that is off by default, ``--no-x`` for one that is on), ``tuple[...]`` and ``list[...]``
of those, and ``X | None``. Every option's parser default is None, so
:func:`given_options` knows what the user typed and the config's own defaults (or a task's,
``gazedrive train``) fill in the rest. :func:`config_from_args` builds the config and turns
its ``ValueError`` into a one-line :class:`~gazedrive.errors.GazedriveError`; numbers must be
finite and whole numbers fit in 64 bits, checked before the config sees them.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

from gazedrive.config import OPEN_ENDS, check_bounds, option_flag
from gazedrive.config import bounds_text as config_bounds_text
from gazedrive.errors import GazedriveError

C = TypeVar("C")

_SPECS = "_config_options"  # where the parser keeps the specs, for given_options
_INT_MAX = 2**63 - 1
_SCALARS = (int, float, str)
_METAVARS = {int: "N", float: "X"}


@dataclasses.dataclass(frozen=True)
class OptionSpec:
    """How one config field appears on the command line."""

    name: str  # the field (and the argparse dest)
    flag: str
    kind: type  # int, float, str or bool; of the elements for a sequence
    sequence: type | None = None  # tuple or list
    length: int | None = None  # a fixed-length tuple
    scale: float | None = None
    positive: bool = False
    range: tuple[float | None, float | None] | None = None  # bounds, inclusive but for
    open_end: str = ""  # "low", "high" or "both" (gazedrive.config.check_bounds)


def add_config_options(
    parser: argparse.ArgumentParser,
    config_cls: type,
    *,
    exclude: Iterable[str] = (),
    options: Mapping[str, Mapping[str, Any]] | None = None,
    defaults: Mapping[str, Any] | None = None,
    task: str | None = None,
) -> list[OptionSpec]:
    """Add one option per field of ``config_cls`` (in field order) and return their specs.

    ``exclude``: fields the verb does not expose. ``options``: per-field metadata the verb
    sets or overrides (``{"outlier_radius_frac": {"flag": "--outlier-radius"}}``).
    ``defaults``: the defaults to show where they differ from the fields' (a task's).
    ``task``: leave out fields whose ``tasks`` metadata does not name it.
    """
    specs = []
    hints = typing.get_type_hints(config_cls)
    for f in exposed_fields(config_cls, exclude=exclude, task=task, options=options):
        meta = _meta(f, options)
        spec = _spec(f"{config_cls.__name__}.{f.name}", f, hints[f.name], meta)
        shown = (defaults or {}).get(f.name, _default(f))
        kwargs: dict[str, Any] = {"dest": f.name, "default": None}
        if spec.kind is bool:
            kwargs.update(action="store_const", const=not bool(shown))
        else:
            kwargs.update(type=_PARSERS[spec.kind], metavar=meta.get("metavar"))
            if kwargs["metavar"] is None and spec.kind in _METAVARS:
                kwargs["metavar"] = _METAVARS[spec.kind]
            if spec.sequence is not None:
                kwargs["nargs"] = spec.length or "+"
            if "choices" in meta:
                kwargs["choices"] = tuple(meta["choices"])
        kwargs["help"] = _help(spec, meta, shown)
        parser.add_argument(spec.flag, **kwargs)
        specs.append(spec)
    known = dict(parser.get_default(_SPECS) or {})
    known[config_cls.__qualname__] = {
        **known.get(config_cls.__qualname__, {}),
        **{s.name: s for s in specs},
    }
    parser.set_defaults(**{_SPECS: known})
    return specs


def exposed_fields(
    config_cls: type,
    *,
    exclude: Iterable[str] = (),
    task: str | None = None,
    options: Mapping[str, Mapping[str, Any]] | None = None,
) -> list[dataclasses.Field]:
    """The fields that become options: not excluded, and (with ``task``) of that task."""
    exclude = set(exclude)
    names = {f.name for f in dataclasses.fields(config_cls)}
    unknown = sorted((exclude | set(options or {})) - names)
    if unknown:
        raise TypeError(f"{config_cls.__name__} has no field(s) {', '.join(unknown)}")
    chosen = []
    for f in dataclasses.fields(config_cls):
        tasks = _meta(f, options).get("tasks")
        if f.name in exclude or (task is not None and tasks is not None and task not in tasks):
            continue
        chosen.append(f)
    return chosen


def field_help(f: dataclasses.Field, options: Mapping[str, Mapping[str, Any]] | None = None) -> str:
    """The help text a field carries (empty when it has none)."""
    return str(_meta(f, options).get("help", ""))


def given_options(config_cls: type, args: argparse.Namespace) -> dict[str, Any]:
    """The fields the user gave on the command line, in the fields' units, checked.

    Raises GazedriveError (one line, naming the option) for a number that is not finite,
    a whole number beyond 64 bits, a value ≤ 0 for a ``positive`` field, or one outside a
    field's ``range``.
    """
    specs = (getattr(args, _SPECS, None) or {}).get(config_cls.__qualname__)
    if specs is None:
        raise TypeError(f"no options of {config_cls.__name__} were added to this parser")
    given: dict[str, Any] = {}
    for spec in specs.values():
        value = getattr(args, spec.name, None)
        if value is None:
            continue
        items = list(value) if spec.sequence is not None else [value]
        for item in items:
            _check(spec, item)
        if spec.scale is not None:
            items = [item / spec.scale for item in items]
        given[spec.name] = spec.sequence(items) if spec.sequence is not None else items[0]
    return given


def config_from_args(config_cls: type[C], args: argparse.Namespace, **overrides: Any) -> C:
    """``config_cls(**given options, **overrides)``; its ValueError becomes a GazedriveError."""
    values = {**given_options(config_cls, args), **overrides}
    specs = getattr(args, _SPECS)[config_cls.__qualname__]
    for f in dataclasses.fields(config_cls):
        if f.init and f.name not in values and _default(f) is dataclasses.MISSING:
            flag = specs[f.name].flag if f.name in specs else f.name
            raise GazedriveError(f"{flag} is required")
    try:
        return config_cls(**values)
    except ValueError as exc:
        raise GazedriveError(_as_flag(str(exc), specs)) from exc


def _as_flag(message: str, specs: Mapping[str, OptionSpec]) -> str:
    """A config's check names its field (``weight_decay must be in (0, 1]``), which the
    Python API's user sees; on the command line the same check names the option typed. A
    scaled option (``--max-age-ms`` for ``max_age_s``) keeps the field's name, so that the
    numbers in the message stay in the units it names."""
    name, sep, rest = message.partition(" ")
    spec = specs.get(name)
    if spec is None or not sep or spec.scale is not None:
        return message
    return f"{spec.flag} {rest}"


def _meta(f: dataclasses.Field, options: Mapping[str, Mapping[str, Any]] | None) -> dict:
    override = (options or {}).get(f.name, {})
    meta = {**f.metadata, **override}
    scale, bounds = override.get("scale"), f.metadata.get("range")
    if scale is not None and bounds is not None and "range" not in override:
        # The field's bounds are in its own unit; the option is typed in unit × scale.
        meta["range"] = tuple(None if b is None else b * scale for b in bounds)
    return meta


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _spec(where: str, f: dataclasses.Field, hint: Any, meta: Mapping[str, Any]) -> OptionSpec:
    kind, sequence, length = _unwrap(hint, where)
    # the verb's metadata (``options=``) may name another flag than the field's own
    flag = meta.get("flag") or option_flag(f)
    if meta.get("scale") is not None and kind is not float:
        raise TypeError(f"{where}: scale applies to float fields only")
    bounds = meta.get("range")
    if bounds is not None and (len(bounds) != 2 or kind not in (int, float)):
        raise TypeError(f"{where}: range is (low, high) for a number field")
    return OptionSpec(
        f.name,
        flag,
        kind,
        sequence,
        length,
        meta.get("scale"),
        bool(meta.get("positive")),
        None if bounds is None else (bounds[0], bounds[1]),
        _open_end(where, meta.get("open", "")),
    )


def _open_end(where: str, open_end: str) -> str:
    if open_end not in OPEN_ENDS:
        raise TypeError(f"{where}: open is one of {', '.join(map(repr, OPEN_ENDS))}")
    return open_end


def _unwrap(hint: Any, where: str) -> tuple[type, type | None, int | None]:
    origin, params = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        rest = [p for p in params if p is not type(None)]
        if len(rest) != 1:
            raise TypeError(f"{where}: only `X | None` unions become options, got {hint}")
        return _unwrap(rest[0], where)
    if hint is bool or hint in _SCALARS:
        return hint, None, None
    if origin in (tuple, list) and params:
        open_ended = origin is list or (len(params) == 2 and params[1] is Ellipsis)
        items = set(params[:1] if open_ended else params)
        if len(items) != 1 or not items <= set(_SCALARS) or (origin is list and len(params) > 1):
            raise TypeError(f"{where}: a sequence option holds one of int, float, str, got {hint}")
        return params[0], origin, None if open_ended else len(params)
    raise TypeError(f"{where}: no command-line option for type {hint}; exclude the field")


def _help(spec: OptionSpec, meta: Mapping[str, Any], shown: Any) -> str:
    text = str(meta.get("help", "")).replace("%", "%%")
    if spec.kind is bool:
        if shown:  # the flag is --no-x: say what it stops, then that it is on otherwise
            return f"do not {text} (by default it does)".strip() if text else ""
        return text.strip()
    if "default_text" in meta:
        return f"{text} (default: {_show(meta['default_text'])})".strip()
    if shown is None or shown is dataclasses.MISSING or shown in ("", (), []):
        return text
    if spec.scale is not None:
        shown = shown * spec.scale
    return f"{text} (default: {_show(shown)})".strip()


def _show(value: Any) -> str:
    if isinstance(value, (tuple, list)):
        return " ".join(_show(v) for v in value)
    if isinstance(value, float):
        text = repr(value)
        return text if len(text) <= 8 else f"{value:.4g}"
    return str(value).replace("%", "%%")


def _check(spec: OptionSpec, value: Any) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise GazedriveError(f"{spec.flag} {value:g}: {spec.name} must be a finite number")
    if isinstance(value, int) and abs(value) > _INT_MAX:
        text = (
            str(value) if len(str(value)) <= 30 else f"{str(value)[:12]}…({len(str(value))} digits)"
        )
        raise GazedriveError(f"{spec.flag} {text}: {spec.name} must fit in 64 bits")
    try:
        check_bounds(
            spec.flag,
            value,
            whole=spec.kind is int,
            positive=spec.positive,
            bounds=spec.range,
            open_end=spec.open_end,
        )
    except ValueError as exc:
        raise GazedriveError(str(exc)) from None


def bounds_text(spec: OptionSpec) -> str:
    """``a whole number in [0, 39]``, ``a number ≥ 0``: what a ranged option accepts."""
    return config_bounds_text(spec.range, spec.kind is int, spec.open_end)


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


_PARSERS = {int: _whole, float: _number, str: str}
