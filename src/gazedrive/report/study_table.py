"""The fusion study's table (``gazedrive study fusion``): one definition for the study's own
``study.md`` and the report's section."""

from __future__ import annotations

# (key in study.json, digits, lower is better)
COLUMNS = (("mse", 4, True), ("reward", 1, False), ("laps_finished", 1, False))
HEADER = ["variant", "MSE", "MSE − Model1", "reward", "reward − Model1", "laps", "laps − Model1"]


def verdict(diff: dict, lower_is_better: bool) -> str:
    """What a paired difference says: only with ≥ 3 seeds and an interval that excludes 0."""
    if diff["n"] < 3 or diff["low"] <= 0 <= diff["high"]:
        return "not distinguishable"
    return "better" if (diff["high"] < 0) == lower_is_better else "worse"


def cell(ci: dict, digits: int) -> str:
    """``mean [low, high]``; with one seed only the mean: an interval needs ≥ 2 values, and
    the zero-width one t_interval returns for n = 1 would read as certainty."""
    if ci.get("n", 2) < 2:  # results written before n was stored had ≥ 2 seeds
        return f"{ci['mean']:.{digits}f} (n = 1, no interval)"
    return f"{ci['mean']:.{digits}f} [{ci['low']:.{digits}f}, {ci['high']:.{digits}f}]"


def diff_cell(diff: dict, digits: int, lower_is_better: bool) -> str:
    """A paired difference and its verdict; with one seed only the difference (its cell
    already says no interval, so no call can be made)."""
    if diff.get("n", 2) < 2:
        return cell(diff, digits)
    return f"{cell(diff, digits)} ({verdict(diff, lower_is_better)})"


def study_rows(summary: dict) -> list[list[str]]:
    """One row per variant: mean [95 % t interval], and the paired difference to Model1."""
    rows = []
    for name, entry in summary["table"].items():
        diff = entry.get("minus_model1")
        row = [name]
        for key, digits, lower in COLUMNS:
            row.append(cell(entry[key], digits))
            row.append("—" if diff is None else diff_cell(diff[key], digits, lower))
        rows.append(row)
    return rows


def study_caption(summary: dict) -> str:
    cfg = summary["config"]
    return (
        f"Fusion study: {summary['seeds']} seeds, {cfg['epochs']} epochs, speed input "
        f"{'on' if cfg['speed_input'] else 'off'}, no DAgger; offline MSE (eq. 6) on the test "
        f"episodes; closed loop on {cfg['tracks']} held-out tracks × ≤ {cfg['max_steps']} "
        "steps (reward; laps finished). Intervals: 95 % Student t over seeds; differences "
        "paired by seed; a difference is called only with ≥ 3 seeds and an interval that "
        "excludes 0."
    )


BOUND_HEADER = ["perfect gaze − attention net", "MSE", "reward", "laps"]


def bound_rows(summary: dict) -> list[list[str]]:
    """The perfect-gaze bound against each attention net, per fusion: paired difference and
    verdict (lower MSE, more reward and laps are better)."""
    rows = []
    for name, diff in summary.get("bounds", {}).items():
        row = [name]
        for key, digits, lower in COLUMNS:
            row.append(diff_cell(diff[key], digits, lower))
        rows.append(row)
    return rows


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def study_markdown(summary: dict) -> str:
    lines = [study_caption(summary), "", *markdown_table(HEADER, study_rows(summary))]
    bounds = bound_rows(summary)
    if bounds:
        lines += ["", "The perfect-gaze bound against each attention net (paired by seed):", ""]
        lines += markdown_table(BOUND_HEADER, bounds)
    return "\n".join(lines) + "\n"
