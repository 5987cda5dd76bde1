"""Bounded approximate-time synchronizer: pairs a primary stream with the nearest secondary sample.

Each primary sample (e.g. measured thrust) is paired with the secondary sample (e.g. predicted
thrust) nearest to it in header stamp, if that one is within ``tolerance_s``. A secondary sample
may serve several primary samples (the streams have different rates); of secondary samples with
one stamp, the last is used. A pair is decided once the secondary stream has a sample after the
primary stamp, so no later arrival (not even one with the same stamp) could change it: the pairs
depend on the two streams' stamps, not on how the streams interleave on arrival. Both buffers
are bounded; samples dropped for overflow or for having no partner are counted.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Generic, NamedTuple, TypeVar

import numpy as np

P = TypeVar("P")
S = TypeVar("S")


class Pair(NamedTuple, Generic[P, S]):
    """A matched pair: stamps [s] and payloads (a tuple: one is made per primary sample)."""

    t_primary: float
    primary: P
    t_secondary: float
    secondary: S


@dataclass(frozen=True, slots=True)
class SyncStats:
    """Counters of a synchronizer.

    Attributes:
        matched: Pairs emitted.
        unmatched: Primary samples with no secondary sample within the tolerance.
        overflow: Samples dropped because a buffer was full (oldest first).
        out_of_order: Samples older than the newest of their stream (ignored).
    """

    matched: int
    unmatched: int
    overflow: int
    out_of_order: int


class ApproximateTimeSynchronizer(Generic[P, S]):
    """Nearest-stamp pairing of two time-ordered streams with bounded buffers.

    Args:
        tolerance_s: Largest stamp difference of a pair [s] (>= 0).
        max_buffer: Largest number of samples held per stream (>= 1).
    """

    def __init__(self, tolerance_s: float, max_buffer: int = 1024) -> None:
        if not tolerance_s >= 0.0:
            raise ValueError(f"tolerance_s must be >= 0 s, got {tolerance_s}")
        if max_buffer < 1:
            raise ValueError(f"max_buffer must be >= 1, got {max_buffer}")
        self.tolerance_s = float(tolerance_s)
        self.max_buffer = int(max_buffer)
        self._primary: deque[tuple[float, P]] = deque()
        self._secondary: deque[tuple[float, S]] = deque()
        self._last_primary = -float("inf")
        self._last_secondary = -float("inf")
        self._matched = 0
        self._unmatched = 0
        self._overflow = 0
        self._out_of_order = 0

    @property
    def stats(self) -> SyncStats:
        """Counters since construction (not cleared by :meth:`reset`)."""
        return SyncStats(self._matched, self._unmatched, self._overflow, self._out_of_order)

    @property
    def buffered(self) -> tuple[int, int]:
        """Samples held now (primary, secondary); never above ``max_buffer`` each."""
        return len(self._primary), len(self._secondary)

    def reset(self) -> None:
        """Forget every buffered sample (e.g. when time went backwards)."""
        self._primary.clear()
        self._secondary.clear()
        self._last_primary = -float("inf")
        self._last_secondary = -float("inf")

    def add_primary(self, t_s: float, value: P) -> list[Pair[P, S]]:
        """Add a primary sample; returns the pairs that became decided."""
        if t_s < self._last_primary:
            self._out_of_order += 1
            return []
        self._last_primary = t_s
        if len(self._primary) >= self.max_buffer:
            self._primary.popleft()
            self._overflow += 1
        self._primary.append((t_s, value))
        return self._match()

    def add_primaries(self, t_s: np.ndarray, values: np.ndarray) -> Pair[P, S] | None:
        """Primary samples at once (a batch, stamps [s] in order); the newest pair decided.

        The counters and buffers end as ``add_primary`` of each sample leaves them (tested);
        the pairs are decided with numpy instead of one Python iteration per sample, and only
        the newest is returned. Samples out of order, or more than the buffer holds, go one by
        one.
        """
        n = int(t_s.size)
        if n == 0:
            return None
        if (float(t_s[0]) < self._last_primary or len(self._primary) + n > self.max_buffer
                or (n > 1 and bool(np.any(np.diff(t_s) < 0.0)))):
            pairs: list[Pair[P, S]] = []
            for t, v in zip(t_s.tolist(), values.tolist(), strict=True):
                pairs.extend(self.add_primary(t, v))
            return pairs[-1] if pairs else None
        self._last_primary = float(t_s[-1])
        if self._primary or not self._secondary:
            # Primaries still waiting (every add and every secondary matched what it could: they
            # are not older than the newest secondary) are older than these: these wait too.
            self._primary.extend(zip(t_s.tolist(), values.tolist(), strict=True))
            return None
        sec_t = np.fromiter((s[0] for s in self._secondary), float, len(self._secondary))
        decided = int(np.searchsorted(t_s, sec_t[-1], side="left"))  # t_p < newest secondary
        newest: Pair[P, S] | None = None
        if decided:
            tp = t_s[:decided]
            # The last secondary at or before each primary (else the first one), and the next.
            idx = np.maximum(np.searchsorted(sec_t, tp, side="right") - 1, 0)
            has_after = idx + 1 < sec_t.size  # (one secondary, after every primary: none)
            d_best = np.abs(sec_t[idx] - tp)
            d_after = np.abs(sec_t[np.minimum(idx + 1, sec_t.size - 1)] - tp)
            within = d_best <= self.tolerance_s
            use_after = has_after & (d_after <= self.tolerance_s) & (~within | (d_after < d_best))
            matched = within | use_after
            chosen = np.where(use_after, idx + 1, idx)
            self._matched += int(np.count_nonzero(matched))
            self._unmatched += int(decided - np.count_nonzero(matched))
            hits = np.flatnonzero(matched)
            if hits.size:
                k = int(hits[-1])
                t_sec, v_sec = self._secondary[int(chosen[k])]
                newest = Pair(float(tp[k]), values[k].item(), t_sec, v_sec)
        # The secondaries too old for the first waiting primary (else the newest decided one)
        # go, as one by one.
        t_pop = float(t_s[min(decided, n - 1)])
        while len(self._secondary) > 1 and self._secondary[1][0] <= t_pop:
            self._secondary.popleft()
        self._primary.extend(zip(t_s[decided:].tolist(), values[decided:].tolist(), strict=True))
        return newest

    def add_secondary(self, t_s: float, value: S) -> list[Pair[P, S]]:
        """Add a secondary sample; returns the pairs that became decided."""
        if t_s < self._last_secondary:
            self._out_of_order += 1
            return []
        self._last_secondary = t_s
        if len(self._secondary) >= self.max_buffer:
            self._secondary.popleft()
            self._overflow += 1
        self._secondary.append((t_s, value))
        return self._match()

    def _match(self) -> list[Pair[P, S]]:
        pairs: list[Pair[P, S]] = []
        tol = self.tolerance_s
        while self._primary:
            t_p, value_p = self._primary[0]
            # Secondary samples too old for this primary are too old for every later one.
            while len(self._secondary) > 1 and self._secondary[1][0] <= t_p:
                self._secondary.popleft()
            if not self._secondary:
                return pairs
            if self._secondary[-1][0] <= t_p:
                # A later secondary sample might still be nearer (or the first within
                # tolerance, or one more with this stamp): wait for it; the bounded buffer
                # limits the wait.
                return pairs
            self._primary.popleft()
            # The candidates: the last secondary sample at or before t_p (or the first one) and
            # the one after it; the nearer within the tolerance, the earlier on a tie.
            best = self._secondary[0]
            d_best = abs(best[0] - t_p)
            within = d_best <= tol
            if len(self._secondary) > 1:
                after = self._secondary[1]
                d_after = abs(after[0] - t_p)
                if d_after <= tol and (not within or d_after < d_best):
                    best, within = after, True
            if within:
                pairs.append(Pair(t_p, value_p, best[0], best[1]))
                self._matched += 1
            else:
                self._unmatched += 1
        return pairs
