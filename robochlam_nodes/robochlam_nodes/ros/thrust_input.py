"""The measured thrust as the graph's own nodes take it: in batches, one message per ~20 ms.

The strain gauge publishes every sample on thrust/measured (for other software) and the same
samples in batches on thrust/measured_batch (robochlam_msgs/ThrustBatch). A consumer of this
module (comparator, estimator, monitor) takes the batches from its queue
(:class:`~robochlam_nodes.ros.queued.QueuedInputs`): one message, checked with numpy, instead
of a thousand taken and read one by one.

Where no batch comes but thrust/measured has a publisher (a bag replayed by ``robochlam
replay``, another gauge driver), it takes the per-sample stream instead, and goes back to the
batches once they appear; at each switch the samples already handed over are not handed over
again (the two topics carry the same samples). Every sample is checked as one WrenchStamped is
(``guard.checked_thrust_batch``): the non-physical ones are left out and counted per topic and
reason (``rejected/thrust/measured_batch/<reason>``), and each topic is watched like every
guarded input (a second publisher, a stamp far behind the clock).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.subscription import Subscription

from robochlam_msgs.msg import ThrustBatch
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.convert import SWIMMER_BODY
from robochlam_nodes.ros.guard import (
    RejectedMessage,
    ThrustSamples,
    checked_serialized_thrust,
    checked_thrust_batch,
    clock_seconds,
    count_rejected,
    guarded,
    input_watch,
)
from robochlam_nodes.ros.qos import SENSOR_DEEP
from robochlam_nodes.ros.queued import QueuedInputs

#: Frames a measured thrust may be in ("" from software that leaves it empty).
THRUST_FRAMES = (SWIMMER_BODY, "")
#: How often the publishers of both topics are looked at [s]; a switch needs two looks.
SOURCE_CHECK_S = 1.0

#: Called with each accepted run of samples: stamps [s], forces [N], the newest sample's
#: provisional flag (None from the per-sample stream, which has none) and trial.
SamplesHandler = Callable[[np.ndarray, np.ndarray, "bool | None"], None]


class MeasuredThrust:
    """thrust/measured for a node of the graph: its batches, else its samples.

    Args:
        owner: The node (its timer looks at the publishers).
        inputs: The owner's queued inputs (the subscriptions are made there).
        diagnostics: The owner's diagnostics (``rejected/<topic>/<reason>`` counts rejected
            samples and messages).
        handler: Gets each message's accepted samples: ``handler(t_s, force_n, provisional)``.
        bound_n: The physical bound of a thrust [N] (read at every message: a parameter).
    """

    def __init__(
        self,
        owner: Node,
        inputs: QueuedInputs,
        diagnostics: diag.Diagnostics,
        handler: SamplesHandler,
        bound_n: Callable[[], float],
    ) -> None:
        self._owner = owner
        self._inputs = inputs
        self._diagnostics = diagnostics
        self._handler = handler
        self._bound = bound_n
        self._watch = input_watch(diagnostics)
        inputs.subscribe(ThrustBatch, topics.THRUST_BATCH.name,
                         guarded(diagnostics, topics.THRUST_BATCH.name, self._on_batch),
                         topics.THRUST_BATCH.qos())
        self._per_sample: Subscription | None = None
        #: Newest stamp handed over [s]; after a switch, samples up to it are dropped once.
        self._newest: float | None = None
        self._skip_until: float | None = None
        self._votes = 0
        #: Messages taken, per topic (the batches and the per-sample stream).
        self.messages = {"batch": 0, "per_sample": 0}
        self._timer = owner.create_timer(SOURCE_CHECK_S, self.check_source)

    @property
    def per_sample(self) -> bool:
        """True while the per-sample stream is taken (no batch publisher)."""
        return self._per_sample is not None

    def check_source(self) -> None:
        """Take the per-sample stream while only it has publishers, else the batches."""
        node = self._inputs.node
        # The names as this node's subscriptions resolve them (remaps included).
        batches = node.count_publishers(node.resolve_topic_name(topics.THRUST_BATCH.name))
        samples = node.count_publishers(node.resolve_topic_name(topics.THRUST_MEASURED.name))
        switch = (batches == 0 and samples > 0) if self._per_sample is None else batches > 0
        self._votes = self._votes + 1 if switch else 0
        if self._votes < 2:
            return
        self._votes = 0
        self._skip_until = self._newest
        if self._per_sample is None:
            self._per_sample = self._inputs.subscribe(
                WrenchStamped, topics.THRUST_MEASURED.name,
                guarded(self._diagnostics, topics.THRUST_MEASURED.name, self._on_sample),
                SENSOR_DEEP)
        else:
            self._inputs.unsubscribe(self._per_sample)
            self._per_sample = None

    def _deliver(self, t: np.ndarray, force: np.ndarray, provisional: bool | None) -> None:
        if self._skip_until is not None:
            keep = t > self._skip_until
            if not keep.any():
                return
            self._skip_until = None
            t, force = t[keep], force[keep]
        if t.size:
            self._newest = float(t[-1])
            self._handler(t, force, provisional)

    def _on_batch(self, raw: bytes) -> None:
        self.messages["batch"] += 1
        topic = topics.THRUST_BATCH.name
        try:
            samples: ThrustSamples = checked_thrust_batch(
                raw, clock_seconds(self._owner), self._bound(), THRUST_FRAMES)
            if samples.t_s.size:
                self._watch.admit(topic, float(samples.t_s[-1]), None)  # the stamp's age
        except RejectedMessage as error:
            count_rejected(self._diagnostics, topic, error)
            return
        for key, words, n in samples.reasons:
            count_rejected(self._diagnostics, topic, RejectedMessage(words, key), n=n)
        self._deliver(samples.t_s, samples.force_n, samples.provisional)

    def _on_sample(self, raw: bytes) -> None:
        self.messages["per_sample"] += 1
        topic = topics.THRUST_MEASURED.name
        try:
            t, force = checked_serialized_thrust(raw, clock_seconds(self._owner), self._bound(),
                                                 THRUST_FRAMES)
            self._watch.admit(topic, t, None)  # the stamp's age
        except RejectedMessage as error:
            count_rejected(self._diagnostics, topic, error)
            return
        self._deliver(np.array([t]), np.array([force]), None)
