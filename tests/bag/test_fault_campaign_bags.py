"""The bag families of the fault campaign, a seeded sample of each on every test run.

The same trials as ``bench/faults_bags.py`` (the full campaign: ``python bench/faults.py
--full``), fewer of them: SIGKILLed recordings (mcap and sqlite3) repaired to a gap-free prefix
within 1 s of the kill; 2-bit flips in an mcap written by the recorder, an sqlite3 bag written
by the recorder and the committed example bag (mcap without chunk CRCs, sealed), each detected
or harmless, never silent; cut files repaired; bad inputs to the bag tools answered with one
``ERROR:`` line. The assertion of every family: 0 silent data changes.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from fault_injection import load

faults_bags = load("faults_bags")

FLIPS_PER_FAMILY = 25


@pytest.mark.slow
@pytest.mark.parametrize("family", list(faults_bags.FLIP_FAMILIES))
def test_bit_flips_in_every_kind_of_bag_are_never_silent(tmp_path: Path, family: str) -> None:
    rng = random.Random(f"flips-{family}")
    clean = faults_bags.flip_bag(family, tmp_path)
    result = faults_bags.flip_trials(clean, tmp_path, FLIPS_PER_FAMILY, rng)
    assert result["silent"] == 0, result
    assert result["detected"] + result["harmless"] == FLIPS_PER_FAMILY
    assert result["detected"] > 0, result  # the flips reach data that the check covers


@pytest.mark.slow
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_sigkilled_recording_is_repaired_to_within_a_second(tmp_path: Path, storage: str) -> None:
    rng = random.Random(f"kill-{storage}")
    row = faults_bags.kill_trial(tmp_path / "kill", storage, rng.uniform(0.3, 1.5),
                                 rng.choice([None, 0.5]))
    assert row["gap_free"], row
    assert row["lost_s"] <= faults_bags.MAX_LOSS_S, row


@pytest.mark.slow
def test_cut_files_are_repaired_to_a_gap_free_prefix(tmp_path: Path) -> None:
    clean = faults_bags.record_synthetic(tmp_path / "bag")
    result = faults_bags.cut_trials(clean, tmp_path, 3, random.Random("cuts"))
    assert result["repaired"] == result["tried"] == 3, result


@pytest.mark.slow
def test_bad_inputs_to_the_bag_tools_get_one_error_line(tmp_path: Path) -> None:
    rows = faults_bags.bad_input_trials(tmp_path)
    unhandled = [r for r in rows if not r["handled"]]
    assert not unhandled, unhandled
