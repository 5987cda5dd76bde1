"""One ROS domain id per test process, held by a lock file for as long as the process lives.

Every pytest process (a plain session, or each pytest-xdist worker: workers are sessions of
their own) claims one id before anything imports rclpy, so concurrent test processes on this
machine (workers of one run, runs of several checkouts) never share a DDS domain. ``flock`` is
atomic and the kernel drops the lock when the holder exits, however it exits: no stale claims.
The lock file's descriptor is not inherited (PEP 446), so graph processes a test starts share the
id but never hold the lock.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from typing import IO

#: Domain ids handed out (ROS 2 allows 0..232 with the default ports; 0 is everyone's default).
DOMAIN_IDS = range(1, 101)
LOCK_DIR = Path(tempfile.gettempdir()) / "robochlam-domain-locks"

_held: list[IO[str]] = []


def claim_domain_id(lock_dir: Path = LOCK_DIR, ids: range = DOMAIN_IDS) -> int:
    """Lock and return a free domain id of ``ids`` (held until this process exits).

    Raises:
        RuntimeError: If every id is held by another process.
    """
    lock_dir.mkdir(exist_ok=True)
    start = os.getpid() % len(ids)
    for i in range(len(ids)):
        domain = ids[(start + i) % len(ids)]
        handle = open(lock_dir / f"{domain}.lock", "w")  # held while the process lives
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _held.append(handle)
        return domain
    raise RuntimeError(f"no free ROS domain id in {ids} (all locked in {lock_dir})")
