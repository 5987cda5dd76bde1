"""Rules shared by every test.

- Strict floating point (NaN/inf production raises), headless plots, seeded randomness.
- One ROS_DOMAIN_ID per test session, held with a lock file so that parallel runs on this
  machine never share a domain; set before anything imports rclpy, inherited by subprocesses.
- DDS confined to loopback + shared memory for this process and every child it starts.
- Tiers by folder: ``unit/`` needs no DDS; every test of ``node/``, ``graph/``, ``bag/`` and
  ``firmware/`` is marked ``ros`` (rclpy in this process or ROS processes), so
  ``-m "not ros and not slow"`` is the fast tier (``make test-fast``).
"""

from __future__ import annotations

import fcntl
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
for extra in (ROOT / "robochlam_nodes", Path(__file__).resolve().parent):
    if str(extra) not in sys.path:
        sys.path.insert(0, str(extra))

os.environ.setdefault("MPLBACKEND", "Agg")

_DOMAIN_LOCK = None


def _claim_domain_id() -> int:
    """Lock and return a free ROS domain id in 1..100 (the lock lasts as long as this process)."""
    global _DOMAIN_LOCK
    lock_dir = Path(tempfile.gettempdir()) / "robochlam-domain-locks"
    lock_dir.mkdir(exist_ok=True)
    start = os.getpid() % 100
    for i in range(100):
        domain = 1 + (start + i) % 100
        handle = open(lock_dir / f"{domain}.lock", "w")  # held for the session
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _DOMAIN_LOCK = handle
        return domain
    raise RuntimeError("no free ROS domain id in 1..100 for this test session")


os.environ["ROS_DOMAIN_ID"] = str(_claim_domain_id())

from robochlam_nodes.ros.dds import dds_environment  # noqa: E402 - needs sys.path above

_confined = dds_environment("loopback")
os.environ.clear()
os.environ.update(_confined)


@pytest.fixture(autouse=True)
def _strict_floating_point():
    """Turn silent NaN/inf production into errors (underflow to zero stays allowed)."""
    old = np.seterr(divide="raise", over="raise", invalid="raise", under="ignore")
    yield
    np.seterr(**old)


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: tests never depend on unseeded randomness."""
    return np.random.default_rng(20061211)


@pytest.fixture
def ros():
    """A private ROS context and executor for in-process node tests (see ros_harness)."""
    from ros_harness import ros_harness

    with ros_harness() as harness:
        yield harness


@pytest.fixture
def procs(tmp_path):
    """Start graph processes; all of them are killed at teardown if the test did not stop them."""
    from ros_harness import ProcessPool

    pool = ProcessPool(tmp_path)
    try:
        yield pool
    finally:
        pool.close()


_ROS_TIERS = frozenset({"node", "graph", "bag", "firmware"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test of the ROS tiers ``ros`` (see the module docstring)."""
    for item in items:
        parts = Path(str(item.fspath)).relative_to(ROOT / "tests").parts
        if parts and parts[0] in _ROS_TIERS:
            item.add_marker(pytest.mark.ros)

