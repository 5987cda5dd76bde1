"""Rules shared by every test.

- Strict floating point (NaN/inf production raises), headless plots, seeded randomness.
- One ROS_DOMAIN_ID per test process (a session, or each pytest-xdist worker), held with a lock
  file so that parallel workers and runs on this machine never share a domain (domain_lock.py);
  set before anything imports rclpy, inherited by subprocesses.
- DDS confined to loopback + shared memory for this process and every child it starts.
- Tiers by folder: ``unit/`` needs no DDS; every test of ``node/``, ``graph/``, ``bag/`` and
  ``firmware/`` is marked ``ros`` (rclpy in this process or ROS processes), so
  ``-m "not ros and not slow"`` is the fast tier (``make test-fast``); the tests of ``node/``
  (nodes in this process, a domain per process) are also marked ``node``: ``make test`` runs
  them over the pytest-xdist workers with the unit tier, then the process tiers over workers of
  their own, then the tests marked ``alone`` one at a time: every test of ``firmware/`` (simavr
  keeps the firmware's real time only with a core to spare) and those that load the machine on
  purpose (CPU hogs).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
for extra in (ROOT / "robochlam_nodes", Path(__file__).resolve().parent):
    if str(extra) not in sys.path:
        sys.path.insert(0, str(extra))

os.environ.setdefault("MPLBACKEND", "Agg")

from domain_lock import claim_domain_id  # noqa: E402 - needs sys.path above

os.environ["ROS_DOMAIN_ID"] = str(claim_domain_id())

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
        if parts and parts[0] == "node":
            item.add_marker(pytest.mark.node)
        if parts and parts[0] == "firmware":
            item.add_marker(pytest.mark.alone)  # simavr keeps real time on a spare core only

