"""The gauge node's drift-corrected trials (robochlam_msgs/CorrectedTrial) recorded in a bag.

A trial carries every sample between its start and end tares, drift-corrected (the zero
interpolated linearly between the two no-load readings, the paper's correction), with the gain
and the no-load noise. A condition whose settled cycles a trial covers is measured on the
trial's samples by :func:`robochlam_nodes.rig.strain_gauge.trial_period_mean`, the
implementation ``robochlam sweep`` uses for its own points, so that the sweep's summary and
``robochlam analyze`` (and ``robochlam fit``) of its bag give one answer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from robochlam_nodes.compare.cycles import Cycle
from robochlam_nodes.compare.means import PeriodMean, period_mean
from robochlam_nodes.rig.strain_gauge import trial_period_mean

if TYPE_CHECKING:
    from robochlam_nodes.bags.reader import BagReader


@dataclass(frozen=True, slots=True)
class RecordedTrial:
    """One corrected trial as recorded.

    Attributes:
        trial: Trial counter.
        t_s: Sample stamps [s], increasing.
        force_n: Drift-corrected thrust along swimmer_body +x [N].
        uncertainty_n: Per-sample standard deviation [N].
        gain_n_per_v: Calibration gain [N/V] (0 in bags whose recorder left it out: the zero's
            uncertainty is then unknown).
        noise_v: Mean no-load noise [V].
    """

    trial: int
    t_s: np.ndarray
    force_n: np.ndarray
    uncertainty_n: np.ndarray
    gain_n_per_v: float
    noise_v: float

    def covers(self, t0_s: float, t1_s: float) -> bool:
        """True if the trial's samples span [t0_s, t1_s]."""
        return bool(self.t_s.size) and self.t_s[0] <= t0_s and self.t_s[-1] >= t1_s

    def window(self, t0_s: float, t1_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The samples (times [s], thrust [N]) over [t0_s, t1_s] and one beyond each end."""
        lo = max(int(np.searchsorted(self.t_s, t0_s)) - 1, 0)
        hi = min(int(np.searchsorted(self.t_s, t1_s)) + 1, self.t_s.size)
        return self.t_s[lo:hi], self.force_n[lo:hi]

    def period_mean(self, cycles: Sequence[Cycle]) -> PeriodMean:
        """Mean thrust over whole cycles (:func:`.strain_gauge.trial_period_mean`)."""
        return trial_period_mean(self.t_s, self.force_n, self.uncertainty_n, self.gain_n_per_v,
                                 self.noise_v, cycles)


def read_trials(reader: BagReader, topic: str, notes: list[str]) -> list[RecordedTrial]:
    """Every well-formed corrected trial on ``topic``, in bag order (samples sorted by stamp).

    A trial whose arrays differ in length or hold non-finite values is left out, with a note.
    """
    out = []
    for item in reader.messages([topic]):
        msg = item.msg
        t = np.asarray(msg.t, dtype=float)
        arrays = (t, np.asarray(msg.force, dtype=float), np.asarray(msg.uncertainty, dtype=float))
        if len({a.size for a in arrays}) != 1 or not all(np.all(np.isfinite(a)) for a in arrays):
            notes.append(f"corrected trial {msg.trial} on {topic} is malformed (arrays of "
                         f"{', '.join(str(a.size) for a in arrays)} samples or non-finite "
                         "values): not used")
            continue
        order = np.argsort(t, kind="stable")
        out.append(RecordedTrial(
            trial=int(msg.trial), t_s=t[order],
            force_n=np.asarray(msg.force, dtype=float)[order],
            uncertainty_n=np.asarray(msg.uncertainty, dtype=float)[order],
            gain_n_per_v=float(msg.gain_n_per_v), noise_v=float(msg.noise_voltage),
        ))
    return out


def covering_trial(trials: Sequence[RecordedTrial], t0_s: float, t1_s: float
                   ) -> RecordedTrial | None:
    """The last recorded trial whose samples span [t0_s, t1_s], or None."""
    for trial in reversed(trials):
        if trial.covers(t0_s, t1_s):
            return trial
    return None


def condition_thrust(
    trials: Sequence[RecordedTrial],
    tm: np.ndarray,
    fm: np.ndarray,
    cycles: Sequence[Cycle],
    provisional_systematic_n: float = 0.0,
) -> tuple[PeriodMean, np.ndarray, np.ndarray, str]:
    """The measured period-mean thrust of a condition's whole cycles (analyze and fit).

    On the samples of a corrected trial that covers the cycles (:meth:`RecordedTrial.period_mean`,
    the sweep's implementation), else on thrust/measured (``tm``, ``fm``) with the samples'
    measured noise and ``provisional_systematic_n`` as the systematic part.

    Returns:
        (the mean, the samples' times [s] and thrust [N] around the cycles, the source:
        "corrected trial N" or "provisional").

    Raises:
        CompareError: If the samples do not cover the cycles.
    """
    t0, t1 = cycles[0].t_start_s, cycles[-1].t_end_s
    trial = covering_trial(trials, t0, t1)
    if trial is not None:
        t, f = trial.window(t0, t1)
        return trial.period_mean(cycles), t, f, f"corrected trial {trial.trial}"
    lo = max(int(np.searchsorted(tm, t0)) - 1, 0)
    hi = min(int(np.searchsorted(tm, t1)) + 1, tm.size)
    t, f = tm[lo:hi], fm[lo:hi]
    mean = period_mean(t, f, cycles, systematic_sigma=provisional_systematic_n, sample_noise=True)
    return mean, t, f, "provisional"
