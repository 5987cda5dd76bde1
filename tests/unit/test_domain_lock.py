"""Each test process holds a DDS domain id of its own, however many run at once."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from pathlib import Path

import pytest
from domain_lock import LOCK_DIR, claim_domain_id

TESTS = Path(__file__).resolve().parents[1]
CLAIM = (
    "import sys; from pathlib import Path; sys.path.insert(0, sys.argv[1]);"
    "from domain_lock import claim_domain_id;"
    "print(claim_domain_id(Path(sys.argv[2]), range(1, int(sys.argv[3]) + 1)), flush=True);"
    "sys.stdin.read()"  # hold the id until the test closes stdin
)


def _claimers(lock_dir: Path, count: int, n_ids: int) -> list[subprocess.Popen]:
    """``count`` processes started together, each claiming an id and holding it."""
    return [subprocess.Popen([sys.executable, "-c", CLAIM, str(TESTS), str(lock_dir), str(n_ids)],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True) for _ in range(count)]


def _release(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        proc.communicate(timeout=30)


def test_concurrent_processes_claim_distinct_ids(tmp_path):
    procs = _claimers(tmp_path, 8, 100)
    try:
        ids = [int(proc.stdout.readline()) for proc in procs]
        assert len(set(ids)) == 8, ids
        assert claim_domain_id(tmp_path) not in ids
    finally:
        _release(procs)


def test_no_id_is_shared_when_all_are_held_and_an_exited_holders_id_is_free_again(tmp_path):
    procs = _claimers(tmp_path, 3, 3)
    try:
        ids = [int(proc.stdout.readline()) for proc in procs]
        assert sorted(ids) == [1, 2, 3]
        with pytest.raises(RuntimeError, match="no free ROS domain id"):
            claim_domain_id(tmp_path, range(1, 4))
        _release(procs[:1])
        assert claim_domain_id(tmp_path, range(1, 4)) == ids[0]
    finally:
        _release(procs[1:])


def test_this_session_holds_the_lock_of_its_own_domain_id():
    domain = int(os.environ["ROS_DOMAIN_ID"])
    with open(LOCK_DIR / f"{domain}.lock", "w") as other:  # another open file: another lock
        with pytest.raises(BlockingIOError):
            fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
