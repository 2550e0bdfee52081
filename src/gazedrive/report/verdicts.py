"""The report's verdicts: what holds and what does not, each by a rule on the intervals."""

from __future__ import annotations


def ci_text(d: dict, digits: int = 5) -> str:
    if d["n"] <= 1:
        return f"{d['mean']:.{digits}f}"
    return f"{d['mean']:.{digits}f} [{d['low']:.{digits}f}, {d['high']:.{digits}f}]"


def summary_lines(results: dict) -> list[str]:
    """What holds and what does not, each by an explicit rule on the intervals."""
    lines = []
    table = results["offline"]["table"]
    for name, d in results["offline"]["paired"].items():
        other = name.split(" - ")[0]
        verdict = (
            f"not tested: {d['n']} seed(s), the rule needs at least 3"
            if d["n"] < 3
            else "lower than Model1 (the interval excludes 0)"
            if d["high"] < 0
            else "higher than Model1 (the interval excludes 0)"
            if d["low"] > 0
            else "not distinguishable from Model1 (the interval contains 0)"
        )
        paper = (
            "lower"
            if results["paper_table1"][other] < results["paper_table1"]["Model1"]
            else "higher"
        )
        lines.append(
            f"Offline MSE of **{other}** is {verdict}: mean paired difference {d['mean']:+.5f} "
            f"[{d['low']:+.5f}, {d['high']:+.5f}] over {d['n']} seed(s). The paper found it {paper}."
        )
    if table:
        best = min(table, key=lambda m: table[m]["ci"]["mean"]["mean"])
        lines.append(f"Lowest mean offline MSE here: **{best}** (paper: Model2).")
    sal = results["saliency"]
    for name, d in sal["models"].items():
        beats = [b for b, v in sal["baselines"].items() if d["ci"]["NSS"]["mean"] > v["NSS"]]
        listed = ", ".join(f"{b} {v['NSS']:.2f}" for b, v in sal["baselines"].items())
        lines.append(
            f"**{name}** NSS {d['ci']['NSS']['mean']:.2f}: above "
            f"{', '.join(beats) if beats else 'none'} of the baselines ({listed})."
        )
    loop = results["closed_loop"]["drivers"]
    if "Oracle" in loop:
        ref = loop["Oracle"]["per_seed"][0]["lap_fraction"]
        for name in (n for n in loop if n != "Oracle"):
            frac = loop[name]["ci"]["lap_fraction"]["mean"]
            laps = loop[name]["ci"]["laps_finished"]["mean"]
            reward = loop[name]["ci"]["reward"]["mean"]
            lines.append(
                f"In closed loop **{name}** covers {frac:.0%} of a lap on average "
                f"(oracle {ref:.0%}), finishes {laps:.0%} of the laps, mean reward {reward:.0f}."
            )
    return lines


def beats_mean_map(name: str, ci: dict, base: dict) -> str:
    """Whether a model's interval over seeds clears the mean training map on NSS, CC, KLD."""
    better = [
        m
        for m in ("NSS", "CC", "KLD")
        if ci[m]["n"] >= 2 and (ci[m]["high"] < base[m] if m == "KLD" else ci[m]["low"] > base[m])
    ]
    if len(better) == 3:
        return f"{name} beats the mean training map on NSS, CC and KLD (intervals clear of it)."
    shown = ", ".join(better) if better else "none of NSS, CC, KLD"
    return (
        f"{name} does not beat the mean training map on all of NSS, CC and KLD "
        f"(clear of it on: {shown}; n = {ci['NSS']['n']} seeds)."
    )
