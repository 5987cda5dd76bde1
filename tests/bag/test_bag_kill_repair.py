"""A recorder killed with SIGKILL at random (seeded) moments loses at most its last second.

The child (kill_record_child.py) records one message per millisecond with BagRecorder and keeps
the sequence number and bag time of the message it is writing in a shared memory map, which
survives the kill. After the kill, ``repair_bag`` must make the bag readable again, and the bag
must hold a gap-free prefix of the sequence that reaches within one second of the last message
given to the recorder.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from bag.kill_record_child import record_and_kill

from robochlam_nodes.bags import BagReader
from robochlam_nodes.bags.errors import BagNotClosedError
from robochlam_nodes.bags.integrity import check_bag
from robochlam_nodes.bags.repair import repair_bag

MAX_LOSS_S = 1.0


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigkill_at_random_moments_then_repair_loses_at_most_the_last_second(
    tmp_path: Path, storage: str
) -> None:
    rng = random.Random(11 if storage == "mcap" else 12)
    for trial in range(3):
        delay = rng.uniform(0.2, 2.5)
        split = rng.choice([None, 0.6])
        bag, first_ns, last_seq, last_ns = record_and_kill(
            tmp_path / f"t{trial}", storage, delay, split
        )
        # A kill just after a split finished a file leaves a complete bag: nothing to repair.
        needs_repair = _needs_repair(bag)
        report = repair_bag(bag)
        assert report.was_intact is not needs_repair
        assert (report.output is None) is report.was_intact
        repaired = report.output or bag
        with BagReader(repaired) as reader:
            rows = [(m.t_ns, int(m.msg.wrench.force.x)) for m in reader.messages()]
            assert reader.message_count == len(rows) == report.message_count
        seqs = [s for _, s in rows]
        assert seqs == list(range(len(seqs))), "the repaired bag must be a gap-free prefix"
        # Nothing recovered is fine only when the whole recording was shorter than the bound.
        lost_s = (last_ns - (rows[-1][0] if rows else first_ns)) * 1e-9
        assert 0.0 <= lost_s <= MAX_LOSS_S, (trial, delay, split, last_seq, len(seqs), lost_s)
        assert repair_bag(repaired).was_intact, "a repaired bag needs no second repair"


def _needs_repair(bag: Path) -> bool:
    """True when the bag is refused with the repair hint or its check reports a problem."""
    try:
        with BagReader(bag):
            pass
    except BagNotClosedError as error:
        return "robochlam repair" in str(error)
    return not check_bag(bag).ok
