"""Options built from config dataclasses (gazedrive.cli.config_options), and the verbs built with it."""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field

import pytest

from gazedrive.cli import main
from gazedrive.cli.config_options import (
    add_config_options,
    config_from_args,
    exposed_fields,
    field_help,
    given_options,
)
from gazedrive.errors import GazedriveError


@dataclass(frozen=True)
class Toy:
    count: int = field(default=3, metadata={"help": "how many", "positive": True})
    rate: float = field(default=0.5, metadata={"help": "a rate"})
    mode: str = field(default="a", metadata={"help": "which mode", "choices": ("a", "b")})
    fast: bool = field(default=True, metadata={"help": "go fast"})
    verbose: bool = field(default=False, metadata={"help": "say more"})
    sizes: tuple[int, ...] = field(default=(1, 2), metadata={"help": "sizes"})
    box: tuple[float, float] = field(default=(0.0, 1.0), metadata={"help": "low and high"})
    tags: list[str] = field(default_factory=list, metadata={"help": "tags"})
    limit: int | None = field(default=None, metadata={"help": "an optional limit"})
    age_s: float = field(default=0.1, metadata={"help": "oldest, 100 % sure"})

    def __post_init__(self) -> None:
        if self.rate > 1:
            raise ValueError(f"rate must be ≤ 1, got {self.rate}")


def toy_parser(cls=Toy, **kwargs) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="toy")
    add_config_options(parser, cls, **kwargs)
    return parser


def flat(text: str) -> str:
    """Help text without white space: argparse wraps lines (also after hyphens)."""
    return "".join(text.split())


def test_one_option_per_field_with_types_choices_and_defaults_in_the_help():
    parser = toy_parser()
    help_text = parser.format_help()
    for flag in ("--count N", "--rate X", "--mode {a,b}", "--no-fast", "--verbose"):
        assert flag in help_text
    assert "--sizes N [N ...]" in help_text and "--box X X" in help_text
    assert "--tags TAGS [TAGS ...]" in help_text and "--limit N" in help_text
    assert "how many (default: 3)" in help_text and "(default: a)" in help_text
    assert flat("--no-fast do not go fast (by default it does)") in flat(help_text)
    assert "say more\n" in help_text and "tags\n" in help_text  # no default shown for these
    assert "100 % sure" in help_text  # % in a help text is not a format directive
    args = parser.parse_args(
        [
            *("--count", "4", "--rate", "0.25", "--mode", "b", "--no-fast", "--verbose"),
            *("--sizes", "5", "6", "7", "--box", "-1", "2", "--tags", "x", "y", "--limit", "9"),
        ]
    )
    assert given_options(Toy, args) == {
        "count": 4,
        "rate": 0.25,
        "mode": "b",
        "fast": False,
        "verbose": True,
        "sizes": (5, 6, 7),
        "box": (-1.0, 2.0),
        "tags": ["x", "y"],
        "limit": 9,
    }
    with pytest.raises(SystemExit):
        parser.parse_args(["--mode", "c"])
    with pytest.raises(SystemExit):
        parser.parse_args(["--count", "2.5"])


def test_options_not_given_stay_out_so_defaults_fill_in():
    args = toy_parser().parse_args(["--rate", "0.75"])
    assert given_options(Toy, args) == {"rate": 0.75}
    config = config_from_args(Toy, args, count=8)
    assert config == Toy(rate=0.75, count=8)
    assert config_from_args(Toy, toy_parser().parse_args([])) == Toy()


def test_a_new_field_is_a_new_option():
    Bigger = dataclasses.make_dataclass(
        "Bigger",
        [("new_knob", float, field(default=2.0, metadata={"help": "a new knob"}))],
        bases=(Toy,),
        frozen=True,
    )
    parser = toy_parser(Bigger)
    assert "--new-knob X" in parser.format_help() and "a new knob (default: 2.0)" in (
        parser.format_help()
    )
    assert config_from_args(Bigger, parser.parse_args(["--new-knob", "3"])).new_knob == 3.0
    assert "--new-knob" not in toy_parser().format_help()


def test_exclude_rename_scale_defaults_and_tasks():
    parser = toy_parser(
        exclude=("tags", "box"),
        options={
            "age_s": {"flag": "--age-ms", "scale": 1e3, "metavar": "MS"},
            "verbose": {"flag": "--chatty"},
        },
        defaults={"count": 7},
    )
    text = parser.format_help()
    assert "--tags" not in text and "--box" not in text and "--chatty" in text
    assert "--age-ms MS" in text and "sure (default: 100.0)" in text
    assert "how many (default: 7)" in text
    args = parser.parse_args(["--age-ms", "250", "--chatty"])
    assert given_options(Toy, args) == {"age_s": 0.25, "verbose": True}

    @dataclass(frozen=True)
    class Tasked:
        common: int = field(default=1, metadata={"help": "for all"})
        only_b: int = field(default=2, metadata={"help": "for b", "tasks": ("b",)})

    assert [f.name for f in exposed_fields(Tasked, task="a")] == ["common"]
    assert [f.name for f in exposed_fields(Tasked, task="b")] == ["common", "only_b"]
    assert [f.name for f in exposed_fields(Tasked)] == ["common", "only_b"]
    with pytest.raises(TypeError, match="no field"):
        toy_parser(exclude=("nope",))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--rate", "nan"], "--rate nan: rate must be a finite number"),
        (["--rate", "inf"], "--rate inf: rate must be a finite number"),
        (["--rate", "1e400"], "--rate inf: rate must be a finite number"),  # overflows to inf
        (["--box", "0", "nan"], "--box nan: box must be a finite number"),
        (["--count", "1" + "0" * 25], "--count 1" + "0" * 25 + ": count must fit in 64 bits"),
        (["--count", "9" * 40], "--count 999999999999…(40 digits): count must fit in 64 bits"),
        (["--count", "0"], "--count 0: expected a number > 0"),
        # the dataclass's own ValueError, its field named as the option typed
        (["--rate", "2"], "--rate must be ≤ 1, got 2.0"),
    ],
)
def test_bad_values_are_refused_in_one_line_naming_the_option(argv, message):
    args = toy_parser().parse_args(argv)
    with pytest.raises(GazedriveError) as caught:
        config_from_args(Toy, args)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_a_required_field_must_be_given_and_odd_types_are_refused():
    @dataclass(frozen=True)
    class Needs:
        path: str = field(metadata={"help": "where"})

    parser = toy_parser(Needs)
    with pytest.raises(GazedriveError, match="--path is required"):
        config_from_args(Needs, parser.parse_args([]))
    assert config_from_args(Needs, parser.parse_args(["--path", "x"])).path == "x"

    @dataclass(frozen=True)
    class Odd:
        table: dict = field(default_factory=dict)

    with pytest.raises(TypeError, match=r"Odd\.table"):
        toy_parser(Odd)
    assert "--table" not in toy_parser(Odd, exclude=("table",)).format_help()


# ---- the real verbs ------------------------------------------------------------------------


def verb_help(capsys, *verb: str) -> str:
    with pytest.raises(SystemExit) as done:
        main([*verb, "--help"])
    assert done.value.code == 0
    return capsys.readouterr().out


def verb_configs():
    from gazedrive.cli import evaluate, salmaps, sync, train
    from gazedrive.eval.evaluate import EvaluateConfig
    from gazedrive.gaze.maps.saliency import SaliencyConfig
    from gazedrive.gaze.sync.dataset import SyncConfig
    from gazedrive.sim.collect import CollectConfig
    from gazedrive.train.config import TrainConfig
    from gazedrive.train.defaults import TASKS

    yield ("collect",), CollectConfig, {"exclude": ("oracle",)}, None
    yield ("sync",), SyncConfig, {}, sync.FLAGS
    yield ("evaluate",), EvaluateConfig, {"exclude": ("samples",)}, evaluate.FLAGS
    yield ("salmaps",), SaliencyConfig, {"exclude": salmaps.EXCLUDE}, salmaps.FLAGS
    for task in TASKS:
        yield ("train", task), TrainConfig, {"exclude": train.EXCLUDE, "task": task}, train.FLAGS


@pytest.mark.parametrize("verb, cls, select, options", list(verb_configs()))
def test_every_exposed_field_is_in_the_verbs_help_with_its_text(capsys, verb, cls, select, options):
    text = flat(verb_help(capsys, *verb))
    fields = exposed_fields(cls, **select)
    assert fields
    for f in fields:
        help_text = field_help(f, options)
        assert help_text, f"{cls.__name__}.{f.name} has no help metadata"
        # A flag named by the verb's options, else by the field's own metadata, else its name.
        flag = (options or {}).get(f.name, {}).get("flag") or f.metadata.get("flag")
        if flag is None:
            kebab = f.name.replace("_", "-")
            flag = f"--no-{kebab}" if f.default is True else f"--{kebab}"
        assert flag in text, f"{' '.join(verb)}: no {flag} for {cls.__name__}.{f.name}"
        assert flat(help_text) in text, f"{' '.join(verb)} {flag}: help text missing"


def test_the_verbs_keep_their_flags_and_examples(capsys):
    old = {
        ("collect",): "--out --episodes --workers --seed --max-steps --noise --camera "
        "--frame-size --resume --overwrite --no-progress",
        ("sync",): "--window --weight-decay --outlier-radius --max-age-ms --keep-off-frame "
        "--no-progress",
        ("evaluate",): "--tracks --max-steps --workers --saliency-stride",
        ("salmaps",): "--sync --sigma --no-debias --figure --no-progress",
        ("train", "roadsal"): "--salmaps --no-aug",
        ("train", "driver"): "--input --roadsal --net1 --roadsal-floor --speed-input "
        "--speed-head --speed-loss-weight --init --history --history-stride --fusion "
        "--fusion-floor --coverage-weight --gaze-keep-min --salmaps",
        ("train", "salfcn"): "--salmaps --no-aug",
        ("train", "autotasksal"): "--net2 --lambda1 --lambda2 --loss1",
    }
    common = (
        "--data --out --epochs --batch-size --lr --optimizer --momentum --decay --seed "
        "--val-fraction --split-seed --precision --threads --eval-batch-size "
        "--no-channels-last --resume --overwrite --no-progress"
    )
    for verb, flags in old.items():
        text = verb_help(capsys, *verb)
        wanted = flags.split() + (common.split() if verb[0] == "train" else [])
        missing = [f for f in wanted if f not in text.split() and f + "," not in text]
        assert not missing, f"{' '.join(verb)} lost {missing}"
        assert "examples:" in text
    roadsal, driver = (
        verb_help(capsys, "train", task).split("examples:")[0] for task in ("roadsal", "driver")
    )
    # Scoped by task: a driver reads salmaps only for --input gaze, never the corner crops.
    assert "--input" not in roadsal and "--net2" not in driver and "--no-aug" not in driver
    assert "(default: 300)" in roadsal and "(default: 64)" in driver  # the task's batch size


def test_train_options_fill_from_the_task_defaults():
    from gazedrive.cli import build_parser

    args = build_parser().parse_args(["train", "roadsal", "--out", "r", "--data", "d"])
    from gazedrive.train.config import TrainConfig, resolve_config

    given = given_options(TrainConfig, args)
    assert given == {"data": "d"}
    config = resolve_config("roadsal", given.pop("data"), **given)
    assert (config.batch_size, config.optimizer, config.include_aug) == (300, "keras_sgd", True)
    args = build_parser().parse_args(
        ["train", "roadsal", "--out", "r", "--no-aug", "--no-channels-last", "--epochs", "2"]
    )
    assert given_options(TrainConfig, args) == {
        "include_aug": False,
        "channels_last": False,
        "epochs": 2,
    }


@pytest.mark.parametrize(
    "argv, message",
    [
        (["collect", "--out", "{tmp}/c", "--noise", "nan"], "--noise nan: noise must be a finite"),
        (["collect", "--out", "{tmp}/c", "--episodes", "0"], "expected a number > 0"),
        (["train", "driver", "--out", "{tmp}/t", "--data", "{tmp}", "--lr", "inf"], "--lr inf"),
        (["train", "driver", "--out", "{tmp}/t", "--lr=-1e999"], "--lr -inf"),
        (["evaluate", "{tmp}", "--tracks", "9" * 25], "--tracks 9999999999999999999999999"),
        (["sync", "{tmp}", "--weight-decay", "nan"], "--weight-decay nan"),
        (["salmaps", "{tmp}", "--sigma", "inf"], "--sigma inf: sigma_frac must be a finite"),
        # a config's own check names the option (a renamed one too), not the field
        (
            ["sync", "{tmp}", "--weight-decay", "2"],
            "error: --weight-decay 2: expected a number in (0, 1]",
        ),
        (["salmaps", "{tmp}", "--sigma", "5"], "error: --sigma 5: expected a number in (0, 1]"),
        (
            ["sync", "{tmp}", "--outlier-radius", "-1"],
            "error: --outlier-radius -1: expected a number in (0, 2]",
        ),
    ],
)
def test_the_verbs_refuse_non_finite_and_huge_numbers_in_one_line(tmp_path, capsys, argv, message):
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not any(tmp_path.iterdir())  # refused before anything was written
