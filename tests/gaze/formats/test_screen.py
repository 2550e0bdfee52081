"""What every gaze import shares before a file is written: recordings → episodes (one recording
per episode, whether mapped or in order) and the subject chosen, named as the importer's option."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.screen import by_key, choose_subject, plan_episodes

FILE, ROOT = Path("export.tsv"), Path("ds")
FAST = settings(
    max_examples=300, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow]
)
SLOW = settings(FAST, max_examples=10_000)


def test_a_mapped_episode_taken_twice_is_refused_naming_both_recordings():
    with pytest.raises(GazedriveError) as info:
        plan_episodes(["R1", "R2", "R3"], [0, 1], {"R1": 1, "R3": 0, "R2": 1}, FILE, ROOT)
    assert str(info.value) == (
        "export.tsv: --map: recordings 'R1' and 'R2' both map to episode 1; "
        "expected one recording per episode"
    )
    plan = plan_episodes(["R1", "R2"], [0, 1, 2], {"R2": 0, "R1": 2}, FILE, ROOT)
    assert plan == {"R2": 0, "R1": 2}


def test_in_order_onto_an_episode_list_naming_one_twice_is_refused():
    # A damaged episode index (meta/episodes.parquet listing 0 twice) must not put two
    # recordings into one stream either.
    with pytest.raises(GazedriveError, match=r"^ds: episode 0 is listed twice in meta/episodes"):
        plan_episodes(["R1", "R2"], [0, 0, 1], None, FILE, ROOT)
    assert plan_episodes(["R1", "R2"], [3, 0, 1], None, FILE, ROOT) == {"R1": 3, "R2": 0}


def test_two_recordings_under_one_key_are_refused():
    recordings = [("1", "first"), ("2", "second"), ("1", "third")]
    with pytest.raises(GazedriveError, match=r"^export\.tsv: two blocks are both '1'; "):
        by_key(recordings, lambda r: r[0], FILE, "block")
    assert by_key(recordings[:2], lambda r: r[0], FILE, "block") == {
        "1": ("1", "first"),
        "2": ("2", "second"),
    }


def test_subjects_are_named_as_the_importer_names_them():
    with pytest.raises(
        GazedriveError, match=r"^f\.tsv: no participant 'P9' \(participants: P01\)$"
    ):
        choose_subject("P9", ["P01"], "f.tsv", what="participant", flag="--participant")
    with pytest.raises(
        GazedriveError, match=r"^f\.db: 2 subjects \(P01, ''\); choose one with --subject$"
    ):
        choose_subject("", ["P01", ""], "f.db")
    with pytest.raises(GazedriveError, match=r"^f\.db: no subjects in it, so nothing to import$"):
        choose_subject("", [], "f.db")
    assert choose_subject("p01", ["P01", "P02"], "f.db") == "P01"


KEYS = st.lists(st.sampled_from(["R1", "R2", "R3", "R4", "R5"]), unique=True, min_size=1)
EPISODES = st.lists(st.integers(0, 6), max_size=6)


@st.composite
def plans(draw) -> tuple[list[str], list[int], dict[str, int] | None]:
    """Recording keys, a dataset's episode list (perhaps damaged, with repeats) and a --map
    (None: in order) naming keys that exist or not, episodes that exist or not, repeated."""
    keys, episodes = draw(KEYS), draw(EPISODES)
    if draw(st.booleans()):
        return keys, episodes, None
    names = st.sampled_from([*keys, "R9"])
    return keys, episodes, draw(st.dictionaries(names, st.integers(0, 7), min_size=1))


def _plan_property(case: tuple[list[str], list[int], dict[str, int] | None]) -> None:
    """A plan puts each recording into its own existing episode, or is refused in one line."""
    keys, episodes, episode_map = case
    try:
        plan = plan_episodes(keys, episodes, episode_map, FILE, ROOT)
    except GazedriveError as exc:
        assert "\n" not in str(exc)
        return
    assert set(plan) <= set(keys) and set(plan.values()) <= set(episodes)
    assert len(set(plan.values())) == len(plan)  # no episode holds two recordings
    if episode_map:
        assert plan == episode_map
    else:
        assert plan == dict(zip(keys, episodes, strict=False)) and list(plan) == keys


@FAST
@given(plans())
def test_any_plan_is_one_recording_per_existing_episode_or_refused(case):
    _plan_property(case)


@pytest.mark.slow
@SLOW
@given(plans())
def test_any_plan_is_one_recording_per_existing_episode_or_refused_10k(case):
    _plan_property(case)
