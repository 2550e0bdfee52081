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


def rho_text(correlation: dict) -> str:
    """``Spearman ρ = −0.42 [−0.70, −0.05], 35 runs``, or why there is no ρ."""
    n = correlation["n"]
    if correlation["rho"] is None:
        return f"no Spearman ρ ({n} runs: it needs ≥ 3, with differing MSE and reward)"
    interval = ""
    if correlation["low"] is not None:
        interval = f" [{correlation['low']:.2f}, {correlation['high']:.2f}]"
    return f"Spearman ρ = {correlation['rho']:.2f}{interval}, {n} runs"


def rho_verdict(correlation: dict) -> str:
    """What the interval says: a relation only when it excludes 0 (ρ < 0: lower MSE, more
    reward — offline MSE predicts driving)."""
    low, high = correlation["low"], correlation["high"]
    if correlation["rho"] is None or low is None or low <= 0 <= high:
        return "no relation the runs can show (the interval includes 0)"
    if high < 0:
        return "lower offline MSE goes with more reward"
    return "lower offline MSE goes with *less* reward"


def correlation_line(summary: dict) -> str | None:
    """The one line on whether offline MSE predicts driving; None for a study written before
    it was computed."""
    c = summary.get("mse_vs_reward")
    if c is None:
        return None
    seeds = summary["seeds"]
    runs = f"{c['n']} runs ({c['variants']} variants × {seeds} seed{'s' * (seeds != 1)})"
    head = "Does offline MSE predict driving? Spearman's ρ of offline MSE with closed-loop mean"
    if c["rho"] is None:
        return f"{head} reward: none over {runs}; it needs ≥ 3 runs with differing values."
    interval = ""
    if c["low"] is not None:
        interval = (
            f" [{c['low']:.2f}, {c['high']:.2f}] (95 % percentile bootstrap over runs, "
            f"{c['resamples']} resamples)"
        )
    return f"{head} reward over {runs}: {c['rho']:.2f}{interval}: {rho_verdict(c)}."


def study_markdown(summary: dict) -> str:
    lines = [study_caption(summary), "", *markdown_table(HEADER, study_rows(summary))]
    bounds = bound_rows(summary)
    if bounds:
        lines += ["", "The perfect-gaze bound against each attention net (paired by seed):", ""]
        lines += markdown_table(BOUND_HEADER, bounds)
    line = correlation_line(summary)
    if line:
        lines += ["", line]
    return "\n".join(lines) + "\n"
