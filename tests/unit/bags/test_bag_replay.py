"""Replay schedule: original relative timing, rate, start offset, topic selection, loop, /clock."""

from __future__ import annotations

import itertools

import pytest

from robochlam_nodes.bags.messages import deserialize
from robochlam_nodes.bags.reader import BagReader, RawBagMessage
from robochlam_nodes.bags.replay import ReplayConfig, clock_message, replay_schedule
from robochlam_nodes.bags.writer import BagRecorder

S = 1_000_000_000


def messages():
    # /a at 0, 1, 2, 3 s; /b at 0.5, 2.5 s (bag time starts at 50 s)
    out = [RawBagMessage("/a", 50 * S + k * S, bytes([k]), "x/msg/A") for k in range(4)]
    out += [RawBagMessage("/b", 50 * S + S // 2 + k * 2 * S, bytes([10 + k]), "x/msg/B")
            for k in range(2)]
    return sorted(out, key=lambda m: m.t_ns)


def test_schedule_keeps_relative_timing_at_rate_one():
    items = list(replay_schedule(messages(), ReplayConfig()))
    assert [i.topic for i in items] == ["/a", "/b", "/a", "/a", "/b", "/a"]
    assert [i.wall_time_s for i in items] == pytest.approx([0.0, 0.5, 1.0, 2.0, 2.5, 3.0])
    assert [i.wall_delay_s for i in items] == pytest.approx([0.0, 0.5, 0.5, 1.0, 0.5, 0.5])
    assert [i.raw for i in items][:2] == [bytes([0]), bytes([10])]
    assert items[-1].t_ns == 53 * S


def test_rate_scales_wall_time():
    items = list(replay_schedule(messages(), ReplayConfig(rate=2.0)))
    assert items[-1].wall_time_s == pytest.approx(1.5)


def test_start_offset_skips_bag_time_and_topics_select():
    items = list(replay_schedule(messages(), ReplayConfig(start_offset_s=1.5, topics=("/a",))))
    assert [i.t_ns for i in items] == [52 * S, 53 * S]
    assert [i.wall_time_s for i in items] == pytest.approx([0.5, 1.5])


def test_loop_repeats_with_increasing_wall_time_and_original_stamps():
    items = list(itertools.islice(replay_schedule(messages, ReplayConfig(loop=True)), 14))
    walls = [i.wall_time_s for i in items]
    assert walls == sorted(walls)
    assert [i.loop for i in items] == [0] * 6 + [1] * 6 + [2] * 2
    assert items[6].t_ns == items[0].t_ns  # bag time restarts: consumers see time go backwards
    assert items[6].wall_time_s > items[5].wall_time_s


def test_clock_items_precede_messages_and_fill_gaps():
    items = list(replay_schedule(messages(), ReplayConfig(clock=True, clock_frequency_hz=4.0)))
    clock = [i for i in items if i.topic == "/clock"]
    others = [i for i in items if i.topic != "/clock"]
    assert len(others) == 6
    ticks = [c.sim_t_ns for c in clock]
    assert ticks == sorted(ticks)
    # every 0.25 s of bag time over 3 s, plus the message instants: 13 distinct ticks
    assert len(set(ticks)) == 13
    for k, item in enumerate(items):
        if item.topic != "/clock":
            previous_clock = max(c.sim_t_ns for c in items[:k] if c.topic == "/clock")
            assert previous_clock == item.t_ns
    msg = deserialize(clock[1].raw, "rosgraph_msgs/msg/Clock")
    assert msg.clock.sec * S + msg.clock.nanosec == clock[1].sim_t_ns


def test_clock_message_round_trips():
    msg = deserialize(clock_message(12 * S + 345), "rosgraph_msgs/msg/Clock")
    assert (msg.clock.sec, msg.clock.nanosec) == (12, 345)


def test_empty_selection_is_an_error_not_an_endless_loop():
    with pytest.raises(ValueError, match="nothing to replay"):
        list(replay_schedule(messages(), ReplayConfig(loop=True, topics=("/none",))))


def test_out_of_order_source_is_refused():
    with pytest.raises(ValueError, match="not in time order"):
        list(replay_schedule(list(reversed(messages())), ReplayConfig()))


@pytest.mark.parametrize(
    "kwargs, match",
    [({"rate": 0.0}, "rate"), ({"start_offset_s": -1.0}, "start_offset_s"),
     ({"clock_frequency_hz": 0.0}, "clock_frequency_hz")],
)
def test_config_is_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ReplayConfig(**kwargs)


def test_schedule_from_a_bag_reader(tmp_path):
    with BagRecorder(tmp_path / "bag") as bag:
        bag.add_topic("/r", "robochlam_msgs/msg/Residuals")
        for k in range(5):
            bag.write("/r", k * S // 10, clock_message(0))  # any bytes; replay does not decode
    with BagReader(tmp_path / "bag") as reader:
        items = list(replay_schedule(lambda: reader.iter_raw(), ReplayConfig(rate=0.5)))
    assert [i.wall_time_s for i in items] == pytest.approx([0.0, 0.2, 0.4, 0.6, 0.8])
