"""Property tests of the CLI's numeric options (issue 12): whatever text a user gives a
number option of any verb, the real parser and config builder either refuse it (argparse's
exit 2 or a one-line GazedriveError) or accept a finite value inside the option's declared
bounds — never another exception, never garbage accepted."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gazedrive.cli import build_parser
from gazedrive.cli.config_options import config_from_args, given_options
from gazedrive.errors import GazedriveError
from gazedrive.eval.evaluate import EvaluateConfig
from gazedrive.gaze.maps.saliency import SaliencyConfig
from gazedrive.gaze.sync.dataset import SyncConfig
from gazedrive.gaze.synth.episodes import SynthGazeConfig
from gazedrive.sim.collect import CollectConfig
from gazedrive.study.fusion import FusionStudyConfig
from gazedrive.train.config import TrainConfig, resolve_config
from gazedrive.train.dagger import DaggerConfig

# verb argv (its required arguments) → the config class its options build
VERBS = {
    "collect": (["collect", "--out", "X"], CollectConfig),
    "sync": (["sync", "D"], SyncConfig),
    "salmaps": (["salmaps", "D"], SaliencyConfig),
    "gaze synth": (["gaze", "synth", "D"], SynthGazeConfig),
    "dagger": (["dagger", "R", "--out", "X"], DaggerConfig),
    "evaluate": (["evaluate", "D"], EvaluateConfig),
    "study fusion": (["study", "fusion", "D"], FusionStudyConfig),
    "train driver": (["train", "driver", "--out", "X", "--data", "D"], TrainConfig),
    "train roadsal": (["train", "roadsal", "--out", "X", "--data", "D"], TrainConfig),
}
PARSER = build_parser()


def subparser(argv: list[str]):
    """The argparse parser of a verb (following the subcommand names in ``argv``)."""
    parser = PARSER
    for word in argv:
        actions = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
        if not actions or word not in actions[0].choices:
            break
        parser = actions[0].choices[word]
    return parser


def numeric_options(verb: str) -> list[tuple[str, dataclasses.Field]]:
    """(flag, field) of every single-number option the verb exposes."""
    argv, cls = VERBS[verb]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out = []
    for action in subparser(argv)._actions:
        f = fields.get(action.dest)
        if f is None or action.nargs is not None or not action.option_strings:
            continue
        kind = f.type  # the annotation, also for fields a base class declares
        if str(kind).replace(" | None", "") in ("int", "float"):
            out.append((action.option_strings[0], f))
    return out


OPTIONS = [(verb, flag, f) for verb in VERBS for flag, f in numeric_options(verb)]

TEXT = st.one_of(
    st.integers(-(2**80), 2**80).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e6, 1e6).map(lambda v: f"{v:g}"),
    st.sampled_from(
        [
            "0",
            "-0",
            "1",
            "-1",
            "nan",
            "inf",
            "-inf",
            "1e309",
            "1e-309",
            "0x10",
            "1_000",
            " 5",
            "5 ",
            "",
            "1e3",
            "2.5",
            "-2.5",
            "+7",
            "٣",
            "1e400",
            "9" * 40,
        ]
    ),
    st.text(max_size=12),
)


def outcome(verb: str, flag: str, text: str):
    """("refused", message) or ("accepted", config)."""
    argv, cls = VERBS[verb]
    with contextlib.redirect_stderr(io.StringIO()):
        try:
            args = PARSER.parse_args([*argv, flag, text])
        except SystemExit as exc:
            assert exc.code == 2, f"{verb} {flag} {text!r}: exit {exc.code}"
            return "refused", "argparse"
    try:
        if cls is TrainConfig:
            given = given_options(TrainConfig, args)
            data = given.pop("data")
            try:
                return "accepted", resolve_config(args.task, data, **given)
            except ValueError as exc:
                raise GazedriveError(str(exc)) from exc
        return "accepted", config_from_args(cls, args)
    except GazedriveError as exc:
        assert "\n" not in str(exc), f"{verb} {flag} {text!r}: a multi-line error"
        return "refused", str(exc)


def check(verb: str, flag: str, f: dataclasses.Field, text: str) -> None:
    kind, result = outcome(verb, flag, text)
    if kind == "refused":
        return
    value = getattr(result, f.name)
    if value is None:
        return
    assert isinstance(value, (int, float)), f"{verb} {flag} {text!r} → {value!r}"
    assert math.isfinite(value), f"{verb} {flag} {text!r}: accepted {value!r}"
    assert abs(value) < 2**63, f"{verb} {flag} {text!r}: accepted {value!r}"
    if f.metadata.get("positive"):
        assert value > 0, f"{verb} {flag} {text!r}: accepted {value!r}, must be > 0"
    low, high = f.metadata.get("range") or (None, None)
    open_end = f.metadata.get("open", "")
    if low is not None and open_end in ("low", "both"):
        assert value > low, f"{verb} {flag} {text!r}: accepted {value!r} ≤ {low}"
    elif low is not None:
        assert value >= low, f"{verb} {flag} {text!r}: accepted {value!r} < {low}"
    if high is not None and open_end in ("high", "both"):
        assert value < high, f"{verb} {flag} {text!r}: accepted {value!r} ≥ {high}"
    elif high is not None:
        assert value <= high, f"{verb} {flag} {text!r}: accepted {value!r} > {high}"


def test_every_verb_has_numeric_options_under_test():
    verbs = {verb for verb, _, _ in OPTIONS}
    assert verbs == set(VERBS), sorted(set(VERBS) - verbs)
    assert len(OPTIONS) >= 40


def test_hand_cases():
    assert outcome("collect", "--episodes", "3")[0] == "accepted"
    assert outcome("collect", "--episodes", "-3")[0] == "refused"
    assert outcome("collect", "--noise", "nan")[0] == "refused"
    assert outcome("train driver", "--lr", "1e308")[0] == "refused"
    assert outcome("sync", "--window", "abc") == ("refused", "argparse")


SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])


@settings(max_examples=300, **SETTINGS)
@given(option=st.sampled_from(OPTIONS), text=TEXT)
def test_numeric_options_refuse_or_accept_only_sane_values(option, text):
    verb, flag, f = option
    check(verb, flag, f, text)


@pytest.mark.slow
@settings(max_examples=10_000, **SETTINGS)
@given(option=st.sampled_from(OPTIONS), text=TEXT)
def test_numeric_options_refuse_or_accept_only_sane_values_10k(option, text):
    verb, flag, f = option
    check(verb, flag, f, text)
