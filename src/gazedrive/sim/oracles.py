"""Oracles by name: ``make_oracle(track, "pursuit" | "racing", params)`` builds the expert.

``pursuit`` is :class:`gazedrive.sim.oracle.PurePursuitOracle` (centre line, cautious
speeds; every dataset recorded before 2026-12-20 comes from it, and it stays bit-for-bit the
same); ``racing`` is :class:`gazedrive.sim.racing_oracle.RacingOracle` (racing line, braking
planned from the car's measured limits), the default for new datasets. Both read only the car's true state and the track
and answer ``act(car) -> OracleDecision``, so every caller takes either. A dataset records
the one that drove it in its collect config (``oracle_name`` and ``oracle``, the params);
:func:`dataset_oracle` reads them back, so DAgger's labels and the evaluation's oracle row
come from the same expert as the data.
"""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any, Protocol

import numpy as np

from gazedrive.sim.base import CarState
from gazedrive.sim.oracle import OracleDecision, OracleParams, PurePursuitOracle
from gazedrive.sim.racing_oracle import RacingOracle, RacingParams

# New collections (collect, reproduce, a human drive's oracle labels) use the racing oracle
# since 2026-12-20 (issue 27); a dataset whose collect config names no oracle was recorded
# before oracles had names, by the pursuit one.
DEFAULT_ORACLE = "racing"
LEGACY_ORACLE = "pursuit"
_CLASSES: dict[str, tuple[type, type]] = {
    "pursuit": (PurePursuitOracle, OracleParams),
    "racing": (RacingOracle, RacingParams),
}
ORACLES = tuple(_CLASSES)


class Oracle(Protocol):
    def act(self, car: CarState) -> OracleDecision: ...


def _check_name(name: str) -> None:
    if name not in _CLASSES:
        raise ValueError(f"oracle {name!r}: expected one of {', '.join(ORACLES)}")


def default_params(name: str) -> dict[str, Any]:
    """The named oracle's default parameters, as a dict (what a collect config records)."""
    _check_name(name)
    return asdict(_CLASSES[name][1]())


def oracle_params(name: str, params: dict[str, Any] | None = None) -> Any:
    """The named oracle's parameter dataclass: its defaults with ``params`` over them; a
    field the oracle does not have is refused, naming the fields it has."""
    _check_name(name)
    cls = _CLASSES[name][1]
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(params or {}) - known)
    if unknown:
        raise ValueError(
            f"oracle {name!r} has no parameter(s) {', '.join(unknown)}; "
            f"expected some of {', '.join(sorted(known))}"
        )
    return cls(**(params or {}))


def make_oracle(
    track: np.ndarray, name: str = DEFAULT_ORACLE, params: dict[str, Any] | None = None
) -> Oracle:
    """The oracle ``name`` for ``track`` (rows alpha, beta, x, y in driving order)."""
    return _CLASSES[name][0](track, oracle_params(name, params))


def dataset_oracle(collect: dict[str, Any] | None) -> tuple[str, dict[str, Any] | None]:
    """(name, params) of the oracle a dataset's recorded collect config names. A collect
    config without a name predates named oracles: the pursuit one recorded it. A dataset with
    no collect config (a human drive, or none at all) gets today's default and its defaults."""
    if not collect:
        return DEFAULT_ORACLE, None
    name = str(collect.get("oracle_name", LEGACY_ORACLE))
    _check_name(name)
    params = collect.get("oracle")
    return name, (dict(params) if isinstance(params, dict) else None)
