"""Freed heap memory kept for reuse instead of being returned to the kernel at every message.

glibc's allocator unmaps a freed block above its mmap threshold and releases free memory above
its trim threshold at the top of the heap; both thresholds adapt only up to the size of the last
large block freed. A node that allocates and frees several frame-sized buffers per message (a
720x480 camera frame is 345 kB: the message rclpy builds and its copies, the tracker's arrays)
then gives the pages back at every frame and takes a minor page fault for each 4 kB page at the
next one: about 390 a frame in the tracker node (220 of them for the image message rclpy builds,
which then costs 0.77 instead of 0.09 ms of CPU).
Fixed thresholds above the working set keep those pages mapped; what is kept is bounded by the
largest working set the process ever had (a few MB for a camera node).

Process-wide (every node of the process, with ``--single-process`` the whole graph); a no-op
where the C library has no ``mallopt`` (not glibc).
"""

from __future__ import annotations

import ctypes

#: glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

#: Blocks up to this size come from the heap, not from mmap [bytes] (glibc's ceiling is 32 MB).
MMAP_THRESHOLD_BYTES = 16 << 20
#: Free memory at the top of the heap kept before the allocator returns it [bytes].
TRIM_THRESHOLD_BYTES = 64 << 20


def retain_freed_memory(
    mmap_threshold_bytes: int = MMAP_THRESHOLD_BYTES,
    trim_threshold_bytes: int = TRIM_THRESHOLD_BYTES,
) -> bool:
    """Fix the allocator's mmap and trim thresholds [bytes] for this process.

    Returns:
        True when both were set (glibc), False when the C library has no ``mallopt``.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    trimmed = mallopt(_M_TRIM_THRESHOLD, int(trim_threshold_bytes))
    mapped = mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold_bytes))
    return bool(trimmed and mapped)
