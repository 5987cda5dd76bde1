"""ROS-free replay schedule: when to publish which serialized message, and /clock messages.

The player node iterates :func:`replay_schedule`, waits until ``wall_time_s`` on its own clock
(measured from the start of the replay), publishes ``raw`` on ``topic`` and, for /clock items,
publishes the ``rosgraph_msgs/msg/Clock`` bytes. Nothing here sleeps or reads a clock.

Timing: a message recorded at bag time ``t`` is due at wall time
``(t - t_first - start_offset) / rate`` after the start, plus one bag duration (divided by
the rate) per completed loop. Sim time (``sim_t_ns``, the /clock value) restarts with the bag
on each loop, so /clock jumps back at a loop boundary, as rosbag2's player does; nodes that
follow it must reset on time going backwards.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

from rosbags.typesys.store import Typestore

from robochlam_nodes.bags.reader import RawBagMessage
from robochlam_nodes.bags.typestore import get_typestore
from robochlam_nodes.checks import require_above_zero, require_positive

CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"


@dataclass(frozen=True, slots=True)
class ReplayConfig:
    """How to replay a bag.

    Attributes:
        rate: Playback rate factor (> 0; 2 = twice as fast).
        loop: Start over after the last message, forever.
        start_offset_s: Skip this much bag time [s] from the first message (>= 0).
        topics: Replay only these topics (None: all).
        clock: Also yield /clock items.
        clock_frequency_hz: /clock items per second of bag time between messages (> 0); a
            /clock item also precedes every message that advances time.
    """

    rate: float = 1.0
    loop: bool = False
    start_offset_s: float = 0.0
    topics: tuple[str, ...] | None = None
    clock: bool = False
    clock_frequency_hz: float = 100.0

    def __post_init__(self) -> None:
        require_positive("rate", self.rate)
        if not (math.isfinite(self.start_offset_s) and self.start_offset_s >= 0.0):
            raise ValueError(f"start_offset_s must be >= 0 s, got {self.start_offset_s}")
        require_above_zero("clock_frequency_hz", self.clock_frequency_hz, "Hz")
        if self.topics is not None:
            object.__setattr__(self, "topics", tuple(self.topics))


@dataclass(frozen=True, slots=True)
class ReplayItem:
    """One thing to publish.

    Attributes:
        wall_time_s: When to publish, seconds after the replay started (non-decreasing).
        wall_delay_s: ``wall_time_s`` minus that of the previous item (>= 0).
        topic: Topic to publish on (``/clock`` for clock items).
        raw: Serialized message (CDR bytes).
        t_ns: Original bag timestamp of the message [ns] (for /clock: the clock value).
        sim_t_ns: Bag time this item represents (the /clock value) [ns].
        loop: Loop index (0 for the first pass).
    """

    wall_time_s: float
    wall_delay_s: float
    topic: str
    raw: bytes
    t_ns: int
    sim_t_ns: int
    loop: int


def clock_message(t_ns: int, typestore: Typestore | None = None) -> bytes:
    """Serialized ``rosgraph_msgs/msg/Clock`` holding time ``t_ns`` [ns]."""
    store = typestore or get_typestore()
    time_cls = store.types["builtin_interfaces/msg/Time"]
    clock_cls = store.types[CLOCK_TYPE]
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return bytes(store.serialize_cdr(clock_cls(clock=time_cls(sec=sec, nanosec=nsec)), CLOCK_TYPE))


MessageSource = Sequence[RawBagMessage] | Callable[[], Iterable[RawBagMessage]]


def replay_schedule(
    source: MessageSource,
    config: ReplayConfig,
    typestore: Typestore | None = None,
) -> Iterator[ReplayItem]:
    """Yield the replay items of a bag in publishing order.

    Args:
        source: The bag's messages in time order: a sequence, or a callable returning a fresh
            iterable per pass (e.g. ``lambda: reader.iter_raw()``), so long bags need not fit
            in memory when looping.
        config: Rate, loop, start offset, topic selection and /clock options.
        typestore: For the /clock messages; None uses the project's typestore.

    Yields:
        :class:`ReplayItem` in non-decreasing ``wall_time_s``; with ``loop`` the iterator is
        infinite (the caller stops it).

    Raises:
        ValueError: If the selection leaves no message (a loop over nothing never ends), or
            the source is not in time order.
    """

    def one_pass() -> Iterable[RawBagMessage]:
        return source() if callable(source) else source

    wanted = None if config.topics is None else set(config.topics)
    offset_ns = round(config.start_offset_s * 1e9)
    clock_step_ns = max(1, round(1e9 / config.clock_frequency_hz))
    last_wall = 0.0
    loop = 0
    base_wall = 0.0
    while True:
        first_ns: int | None = None
        last_ns: int | None = None
        clock_ns: int | None = None
        emitted = 0
        for message in one_pass():
            if first_ns is None:
                first_ns = message.t_ns
            if last_ns is not None and message.t_ns < last_ns:
                raise ValueError(
                    f"bag messages are not in time order: {message.t_ns} ns after {last_ns} ns"
                )
            last_ns = message.t_ns
            if message.t_ns - first_ns < offset_ns:
                continue
            if wanted is not None and message.topic not in wanted:
                continue
            if config.clock:
                if clock_ns is None:
                    clock_ns = message.t_ns
                else:
                    while clock_ns + clock_step_ns < message.t_ns:
                        clock_ns += clock_step_ns
                        wall = base_wall + (clock_ns - first_ns - offset_ns) / 1e9 / config.rate
                        yield ReplayItem(
                            wall, max(0.0, wall - last_wall), CLOCK_TOPIC,
                            clock_message(clock_ns, typestore), clock_ns, clock_ns, loop,
                        )
                        last_wall = wall
                if message.t_ns > clock_ns or emitted == 0:
                    clock_ns = message.t_ns
                    wall = base_wall + (clock_ns - first_ns - offset_ns) / 1e9 / config.rate
                    yield ReplayItem(
                        wall, max(0.0, wall - last_wall), CLOCK_TOPIC,
                        clock_message(clock_ns, typestore), clock_ns, clock_ns, loop,
                    )
                    last_wall = wall
            wall = base_wall + (message.t_ns - first_ns - offset_ns) / 1e9 / config.rate
            yield ReplayItem(
                wall, max(0.0, wall - last_wall), message.topic, message.raw, message.t_ns,
                message.t_ns, loop,
            )
            last_wall = wall
            emitted += 1
        if emitted == 0:
            if loop == 0:
                raise ValueError(
                    "nothing to replay: the bag is empty or the topic selection and start "
                    "offset leave no message"
                )
            return
        if not config.loop:
            return
        assert first_ns is not None and last_ns is not None
        # The next pass starts one message interval after this pass's last message, so that
        # a looping bag does not publish two messages at the same instant.
        span_s = max(0.0, (last_ns - first_ns - offset_ns) / 1e9) / config.rate
        gap_s = (clock_step_ns / 1e9) / config.rate
        base_wall = base_wall + span_s + gap_s
        loop += 1
