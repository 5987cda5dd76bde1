import platform
import subprocess
import sys

import pytest

# Four 1 MB buffers allocated, written and freed per round, like a node's per-frame arrays:
# prints the minor page faults of the last 20 rounds (after a warm-up round).
_ROUNDS = """
import resource, sys
import numpy as np
if sys.argv[1] == "retain":
    from robochlam_nodes.ros.memory import retain_freed_memory
    assert retain_freed_memory()
def round_():
    bufs = [np.ones(1 << 17) for _ in range(4)]
    del bufs
round_()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    round_()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> int:
    done = subprocess.run([sys.executable, "-c", _ROUNDS, mode], capture_output=True, text=True,
                          timeout=60, check=True)
    return int(done.stdout.strip())


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt thresholds are glibc's")
def test_retained_memory_is_not_faulted_back_in_at_every_round():
    pages = 20 * 4 * (1 << 20) // 4096  # the pages the 20 rounds write
    default = _faults("default")
    retained = _faults("retain")
    # glibc's own thresholds give the pages back and fault them in again at every round
    assert default > 0.3 * pages
    assert retained < 0.05 * pages
