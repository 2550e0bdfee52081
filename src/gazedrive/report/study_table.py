"""The fusion study's table (``gazedrive study fusion``): one definition for the study's own
``study.md`` and the report's section."""

from __future__ import annotations

# (key in study.json, digits, lower is better)
COLUMNS = (("mse", 4, True), ("reward", 1, False), ("laps_finished", 1, False))
HEADER = [
    "variant",
    "MSE",
    "MSE − Model1",
    "reward",
    "reward − Model1",
    "reward, mean ± std over drives",
    "laps",
    "laps − Model1",
]
ALPHA = 0.05  # the level a Holm-adjusted p is called at (study.fusion_summary.ALPHA)


def verdict(diff: dict, lower_is_better: bool) -> str:
    """What a paired difference says: only with ≥ 3 seeds, and then by its Holm-adjusted
    two-sided paired t p-value (``p_holm``: corrected for every comparison of the table); a
    study written before it had one, by whether its interval excludes 0."""
    if diff["n"] < 3:
        return "not distinguishable"
    if "p_holm" in diff:
        p = p_text(diff["p_holm"])
        if diff["p_holm"] < ALPHA:
            direction = "better" if (diff["mean"] < 0) == lower_is_better else "worse"
            return f"{direction} (Holm {p})"
        return f"not distinguishable after Holm ({p})"
    if diff["low"] <= 0 <= diff["high"]:
        return "not distinguishable"
    return "better" if (diff["high"] < 0) == lower_is_better else "worse"


def p_text(p: float) -> str:
    """``p=0.012``, ``p=0.21``; ``p<0.001`` below that (more digits say nothing at 5 seeds)."""
    return "p<0.001" if p < 0.001 else f"p={p:.2g}"


def drives_cell(stats: dict | None) -> str:
    """CarRacing's way: ``mean ± std (N drives)``; — for a study that kept no per-track
    rewards."""
    if stats is None:
        return "—"
    return f"{stats['mean']:.1f} ± {stats['std']:.1f} ({stats['n']} drives)"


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
            if key == "reward":
                row.append(drives_cell(entry.get("reward_tracks")))
        rows.append(row)
    return rows


def dagger_text(summary: dict) -> str:
    """How the drivers were improved after training: DAgger's settings, or none."""
    info = summary.get("dagger")
    if not info:
        return "no DAgger"
    d = info["settings"]
    return (
        f"then DAgger ({d['rounds']} round{'s' * (d['rounds'] != 1)} × {d['drives_per_round']} "
        f"drive{'s' * (d['drives_per_round'] != 1)} of ≤ {d['max_steps']} steps, "
        f"β0 = {d['beta0']:g}, {d['epochs_per_round']} fine-tuning epoch"
        f"{'s' * (d['epochs_per_round'] != 1)} per round, DAgger tracks picked by the training "
        f"seed: the reproduction's driving section, from {info['source']}), evaluated after it"
    )


def holm_text(summary: dict) -> str:
    """Which comparisons are called and how they are corrected."""
    holm = summary.get("holm")
    if holm is None:  # a study written before Holm: each difference on its own
        return (
            "a difference is called only with ≥ 3 seeds and an interval that excludes 0 "
            "(each on its own, no correction for multiple comparisons)."
        )
    m = holm["comparisons"]
    if m == 0:
        return (
            f"a difference is called only with ≥ {holm['min_seeds']} seeds, by its two-sided "
            "paired t p-value Holm–Bonferroni-adjusted over every comparison of these tables: "
            "none here."
        )
    return (
        f"a difference is called only with ≥ {holm['min_seeds']} seeds, by its two-sided "
        f"paired t p-value, Holm–Bonferroni-adjusted over the {m} comparison"
        f"{'s' * (m != 1)} of these tables (each variant − Model1 per metric, clean and under "
        f"each shift, and the perfect-gaze bounds), at α = {holm['alpha']:g}."
    )


def progress_text(summary: dict) -> str | None:
    """For a study still running (or stopped): how much of it the table holds."""
    state = summary.get("progress")
    if not state or state.get("complete"):
        return None
    if state["phase"] == "clean":
        what = (
            "trained, improved and driven clean"
            if summary.get("dagger")
            else "trained and driven clean"
        )
        return (
            f"Partial: {state['runs_done']} of {state['runs']} runs {what} so far; the table "
            "holds those (the shifted drives, if asked, follow every run's clean ones)."
        )
    return (
        f"Partial: every run driven clean; {state['runs_done']} of {state['runs']} runs "
        "driven under the shifts so far."
    )


def study_caption(summary: dict) -> str:
    cfg = summary["config"]
    return (
        f"Fusion study: {summary['seeds']} seed{'s' * (summary['seeds'] != 1)}, "
        f"{cfg['epochs']} epoch{'s' * (cfg['epochs'] != 1)}, speed input "
        f"{'on' if cfg['speed_input'] else 'off'}"
        + (f", drivers trained in {cfg['precision']}" if "precision" in cfg else "")
        + f", {dagger_text(summary)}; offline MSE (eq. 6) "
        f"on the test episodes; closed loop on {cfg['tracks']} held-out tracks × ≤ "
        f"{cfg['max_steps']} steps (reward; laps finished of the tracks). Intervals: 95 % "
        "Student t over training seeds; differences paired by seed. Beside them, the reward "
        "as published CarRacing results give it: mean ± std over the drives, every (seed, "
        "track) drive of the variant pooled (numpy's std, ddof 0). Verdicts: " + holm_text(summary)
    )


SHIFT_HEADER = [
    "variant",
    "reward",
    "reward − Model1",
    "reward, mean ± std over drives",
    "reward drop from clean, per drive",
    "laps",
    "laps − Model1",
    "laps drop from clean",
]


def shift_rows(summary: dict, name: str) -> list[list[str]]:
    """One row per variant under the shift ``name``: reward and laps under it, the paired
    difference to Model1 under it (with its verdict), and the drop from clean (clean −
    shifted: positive is worse under the shift) — reward per drive, paired by seed and
    track; laps per seed."""
    rows = []
    for variant, entry in summary["shifts"][name]["variants"].items():
        diff = entry.get("minus_model1")
        per_drive = (entry.get("drop_per_drive") or {}).get("reward")
        row = [variant, cell(entry["reward"], 1)]
        row.append("—" if diff is None else diff_cell(diff["reward"], 1, False))
        row.append(drives_cell(entry.get("reward_tracks")))
        row.append("—" if per_drive is None else cell(per_drive, 1))
        row.append(cell(entry["laps_finished"], 1))
        row.append("—" if diff is None else diff_cell(diff["laps_finished"], 1, False))
        row.append(cell(entry["drop"]["laps_finished"], 1))
        rows.append(row)
    return rows


def shift_caption(summary: dict, name: str) -> str:
    cfg = summary["config"]
    tracks = cfg.get("shift_tracks") or cfg["tracks"]
    which = (
        f"the same {tracks} held-out tracks"
        if tracks == cfg["tracks"]
        else f"the first {tracks} of the {cfg['tracks']} held-out tracks, laps of those"
    )
    return (
        f"Under the shift {name} (gazedrive.sim.shifts; {which}, no retraining): drop = "
        "clean − shifted on the same tracks, positive is worse under the shift; the reward's "
        "paired by seed and track (t over the drives), the laps' by seed."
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
    lines = [study_caption(summary), ""]
    partial = progress_text(summary)
    if partial:
        lines += [partial, ""]
    lines += markdown_table(HEADER, study_rows(summary))
    bounds = bound_rows(summary)
    if bounds:
        lines += ["", "The perfect-gaze bound against each attention net (paired by seed):", ""]
        lines += markdown_table(BOUND_HEADER, bounds)
    for name in summary.get("shifts", {}):
        lines += ["", shift_caption(summary, name), ""]
        lines += markdown_table(SHIFT_HEADER, shift_rows(summary, name))
    line = correlation_line(summary)
    if line:
        lines += ["", line]
    return "\n".join(lines) + "\n"
