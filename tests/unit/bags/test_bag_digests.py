"""Every recorded byte is checked, also where the storage has no CRC: the digest sidecar.

Two bags without chunk CRCs: the shipped example (mcap from the virtual rig, 13,072 messages,
sealed with ``robochlam repair --seal``) and an sqlite3 bag written by the project's recorder.
A bit is flipped in each byte class (a message's payload, its record header, its timestamp, the
schema, the topic's QoS) and at seeded random offsets; every flip must be found (the check
reports it or the bag is refused) or leave what a reader gets exactly as it was, never change
the data silently. Damaged messages are named, dropped by ``--allow-damaged`` and counted.
"""

from __future__ import annotations

import contextlib
import io
import random
import shutil
import sqlite3
import struct
from pathlib import Path
from typing import Any

import pytest
from fault_injection import load

from robochlam_nodes.bags.digests import SIDECAR_NAME, read_sidecar, seal_bag, verify_digests
from robochlam_nodes.bags.errors import BagDamagedError, BagError
from robochlam_nodes.bags.integrity import check_bag, readable_bag
from robochlam_nodes.bags.messages import header, make, serialize
from robochlam_nodes.bags.repair import repair_bag
from robochlam_nodes.bags.storage import (
    OP_CHUNK,
    OP_MESSAGE,
    OP_SCHEMA,
    record_offsets,
    scan_mcap,
)
from robochlam_nodes.bags.writer import BagRecorder, qos_profile

ROOT = Path(__file__).resolve().parents[3]
EXAMPLE = ROOT / "bags" / "standard_topics_calL3.11"
THRUST = "/robochlam/thrust/measured"
ACTUATION = "/robochlam/actuator/actuation"
RANDOM_FLIPS = 40


faults_bags = load("faults_bags")
#: Everything a reader gets from a bag: topics with type, definition and QoS; every message.
content = faults_bags.content


def outcome(bag: Path, original: Any) -> str:
    """``found`` (reported or refused), ``unchanged`` (a reader gets the same) or ``silent``."""
    return {"detected": "found", "harmless": "unchanged"}.get(
        faults_bags.flip_outcome(bag, original), "silent")


# -- the shipped example: mcap without chunk CRCs ---------------------------------------------


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any, dict[str, Any]]:
    copy = tmp_path_factory.mktemp("example") / EXAMPLE.name
    shutil.copytree(EXAMPLE, copy)
    mcap = next(copy.glob("*.mcap"))
    scan = scan_mcap(mcap)
    assert scan.crc_chunks == 0 and scan.chunks, "the example is meant to have no chunk CRCs"
    records = record_offsets(mcap)
    first_chunk_end = next(pos + 9 + n for op, pos, n in records if op == OP_CHUNK)
    inner = [(op, pos, n) for op, pos, n in records if pos < first_chunk_end and op != OP_CHUNK]
    messages = [(pos, n) for op, pos, n in inner if op == OP_MESSAGE]
    schemas = [(pos, n) for op, pos, n in inner if op == OP_SCHEMA]
    thrust_cid = next(c.id for c in scan.channels.values() if c.topic == THRUST)
    data = mcap.read_bytes()
    thrust = [(pos, n) for pos, n in messages
              if struct.unpack_from("<H", data, pos + 9)[0] == thrust_cid]
    # Schemas outside the chunks are the summary's.
    chunk_spans = [(pos, pos + 9 + n) for op, pos, n in records if op == OP_CHUNK]
    summary_schema = next(pos for op, pos, _ in records if op == OP_SCHEMA
                          and not any(a <= pos < b for a, b in chunk_spans))
    offsets = {"messages": messages, "thrust": thrust, "schemas": schemas,
               "summary_schema": summary_schema, "size": len(data)}
    return copy, content(copy), offsets


def _flipped_copy(bag: Path, work: Path, flips: list[tuple[int, int]]) -> Path:
    target = work / "flipped"
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(bag, target)
    mcap = next(target.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    for pos, bit in flips:
        data[pos] ^= 1 << bit
    mcap.write_bytes(bytes(data))
    return target


def test_the_shipped_example_verifies_against_its_committed_sidecar(example) -> None:
    bag, _, _ = example
    integrity = check_bag(bag)
    assert integrity.ok, integrity.describe()
    assert integrity.verification == "digests"
    assert integrity.unchecked_chunks > 0  # no CRC: the sidecar is what checks it


def _mcap_classes(offsets: dict[str, Any]) -> dict[str, int]:
    """Byte offsets of one flip in each class of the first chunk and the summary."""
    pos, n = offsets["thrust"][57]
    schema_pos, schema_len = offsets["schemas"][-1]
    # message record: opcode u8, length u64, channel u16, sequence u32, log time u64,
    # publish time u64, payload
    return {
        # WrenchStamped CDR ends with force x, y, z and torque x, y, z (float64 each)
        "payload (force.x)": pos + 9 + n - 48 + 6,
        "payload (header stamp)": pos + 9 + 22 + 4 + 1,
        "record opcode": pos,
        "record length": pos + 1,
        "record channel id": pos + 9,
        "record sequence": pos + 9 + 2,
        "log time (low bit)": pos + 9 + 6,
        "log time (high byte)": pos + 9 + 6 + 6,
        "publish time": pos + 9 + 14,
        "schema name in the chunk": schema_pos + 9 + 2 + 4 + 3,
        "schema definition in the chunk": schema_pos + 9 + schema_len - 20,
        "schema name in the summary": offsets["summary_schema"] + 9 + 2 + 4 + 3,
    }


@pytest.mark.parametrize("name", [
    "payload (force.x)", "payload (header stamp)", "record opcode", "record length",
    "record channel id", "record sequence", "log time (low bit)", "log time (high byte)",
    "publish time", "schema name in the chunk", "schema definition in the chunk",
    "schema name in the summary",
])
def test_a_flip_in_each_byte_class_of_an_mcap_without_crcs_is_found_never_silent(
    example, tmp_path: Path, name: str
) -> None:
    bag, original, offsets = example
    pos = _mcap_classes(offsets)[name]
    flipped = _flipped_copy(bag, tmp_path, [(pos, 0)])
    result = outcome(flipped, original)
    assert result != "silent", f"{name}: the data changed and the check said nothing"
    if name.startswith(("payload", "log time", "record channel")):
        assert result == "found", f"{name}: a flip that changes the data must be found"


def test_seeded_random_flips_in_the_example_are_found_or_change_nothing(
    example, tmp_path: Path
) -> None:
    bag, original, offsets = example
    rng = random.Random(29)
    results: dict[str, int] = {"found": 0, "unchanged": 0, "silent": 0}
    for _ in range(RANDOM_FLIPS):
        flips = [(rng.randrange(offsets["size"]), rng.randrange(8)) for _ in range(2)]
        results[outcome(_flipped_copy(bag, tmp_path, flips), original)] += 1
    assert results["silent"] == 0, results
    assert results["found"] > 0, results


def test_a_damaged_payload_is_named_and_refused_by_every_reading_path(
    example, tmp_path: Path
) -> None:
    bag, (_, original), offsets = example
    flipped = _flipped_copy(bag, tmp_path, [(_mcap_classes(offsets)["payload (force.x)"], 3)])
    integrity = check_bag(flipped)
    t_ns = [t for topic, t, _ in original if topic == THRUST][57]
    assert [(d.topic, d.index, d.t_ns) for d in integrity.damaged_messages] == [
        (THRUST, 57, t_ns)]
    stamp = f"{t_ns // 10**9}.{t_ns % 10**9:09d}"
    with pytest.raises(BagDamagedError, match=rf"message 57 on {THRUST} \(bag time {stamp} s\)"), \
            readable_bag(flipped):
        pass


def test_allow_damaged_drops_the_damaged_message_and_counts_it(example, tmp_path: Path) -> None:
    bag, (_, original), offsets = example
    flipped = _flipped_copy(bag, tmp_path, [(_mcap_classes(offsets)["payload (force.x)"], 3)])
    thrust = [m for m in original if m[0] == THRUST]
    with readable_bag(flipped, allow_damaged=True) as (path, integrity):
        assert integrity.salvaged
        assert integrity.lost == {THRUST: 1}
        _, messages = content(path)
        assert [m for m in messages if m[0] == THRUST] == thrust[:57] + thrust[58:]
        assert check_bag(path).ok  # the salvaged copy carries its own sidecar


def test_repair_drops_the_damaged_message_and_names_it(example, tmp_path: Path) -> None:
    bag, _, offsets = example
    flipped = _flipped_copy(bag, tmp_path, [(_mcap_classes(offsets)["log time (low bit)"], 0)])
    before = {p.name: p.read_bytes() for p in flipped.iterdir()}
    report = repair_bag(flipped)
    assert not report.was_intact and report.output is not None
    assert [(d.topic, d.index) for d in report.dropped] == [(THRUST, 57)]
    assert report.lost == {THRUST: 1}
    assert "dropped for not matching their digest" in report.summary_line()
    assert {p.name: p.read_bytes() for p in flipped.iterdir()} == before
    assert check_bag(report.output).ok


def _cli(argv: list[str]) -> tuple[int, str, str]:
    from robochlam_nodes.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def test_replay_of_a_damaged_bag_exits_1_naming_the_message(example, tmp_path: Path) -> None:
    bag, _, offsets = example
    flipped = _flipped_copy(bag, tmp_path, [(_mcap_classes(offsets)["payload (force.x)"], 3)])
    code, _, err = _cli(["replay", str(flipped)])
    assert code == 1
    assert err.startswith("ERROR: ") and f"message 57 on {THRUST}" in err


@pytest.mark.parametrize("tool", ["track", "fit"])
def test_track_and_fit_refuse_a_damaged_bag_naming_the_message(
    example, tmp_path: Path, tool: str
) -> None:
    bag, _, offsets = example
    flipped = _flipped_copy(bag, tmp_path, [(_mcap_classes(offsets)["payload (force.x)"], 3)])
    if tool == "track":
        cal = tmp_path / "cal.yaml"
        cal.write_text("meters_per_pixel: 0.0008\nbase_pixel: [30.0, 80.0]\n"
                       "rest_direction_deg: 0.0\ntail_length_m: 0.2\n")
        argv = ["track", str(flipped), "--calibration", str(cal), "--out",
                str(tmp_path / "s.json"), "--quiet"]
    else:
        argv = ["fit", str(flipped), "--tail", str(ROOT / "bags" / "paper_tail.yaml")]
    code, _, err = _cli(argv)
    assert code == 1, err
    assert f"message 57 on {THRUST}" in err


def test_an_unsealed_bag_without_crcs_is_unverifiable_not_intact(example, tmp_path: Path) -> None:
    bag, original, _ = example
    bare = tmp_path / "bare"
    shutil.copytree(bag, bare)
    (bare / SIDECAR_NAME).unlink()
    integrity = check_bag(bare)
    assert integrity.ok and integrity.verification == "unverifiable"
    assert any("unverifiable" in n for n in integrity.notes)
    report = repair_bag(bare)
    assert report.was_intact and report.unverifiable
    assert "unverifiable" in report.summary_line() and "is intact" not in report.summary_line()
    code, out, _ = _cli(["repair", "--seal", str(bare)])
    assert code == 0 and "sealed" in out
    assert check_bag(bare).verification == "digests"
    assert content(bare) == original  # sealing touched no storage byte
    with pytest.raises(BagError, match="sealed already"):
        seal_bag(bare)


# -- sqlite3, written by the project's recorder -----------------------------------------------


def _wrench(k: int) -> bytes:
    force = make("geometry_msgs/msg/Vector3", x=float(k))
    return serialize(make("geometry_msgs/msg/WrenchStamped", header=header(1.0 + k * 1e-3),
                          wrench=make("geometry_msgs/msg/Wrench", force=force)))


def _actuation(k: int) -> bytes:
    return serialize(make("robochlam_msgs/msg/Actuation", header=header(1.0 + k * 1e-2),
                          amplitude=0.435, angular_frequency=1.31, phase=0.1 * k))


@pytest.fixture(scope="module")
def sqlite_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    path = tmp_path_factory.mktemp("sqlite") / "bag"
    with BagRecorder(path, storage="sqlite3", sync=False) as bag:
        bag.add_topic(THRUST, "geometry_msgs/msg/WrenchStamped", qos_profile(depth=10))
        bag.add_topic(ACTUATION, "robochlam_msgs/msg/Actuation")
        for k in range(300):
            bag.write(THRUST, 1_000_000_000 + k * 1_000_000, _wrench(k))
            if k % 10 == 0:
                bag.write(ACTUATION, 1_000_000_000 + k * 1_000_000, _actuation(k))
    assert check_bag(path).verification == "digests"
    return path, content(path)


def _flip_sql(db: Path, sql: str) -> None:
    conn = sqlite3.connect(db)
    try:
        conn.create_function("flipbit", 2, lambda blob, at: bytes(
            b ^ (1 if i == at else 0) for i, b in enumerate(blob)))
        conn.create_function("flipchar", 1, lambda text: text[:5] + chr(ord(text[5]) ^ 1)
                             + text[6:])
        conn.execute(sql)
        conn.commit()
    finally:
        conn.close()


SQL_FLIPS = {
    "payload": "UPDATE messages SET data = flipbit(data, 40) WHERE id = 120",
    "timestamp": "UPDATE messages SET timestamp = timestamp + 1 WHERE id = 120",
    "record topic id": "UPDATE messages SET topic_id = 3 - topic_id WHERE id = 120",
    "schema type": "UPDATE topics SET type = flipchar(type) WHERE name = '" + THRUST + "'",
    "schema definition": "UPDATE message_definitions SET encoded_message_definition = "
                         "flipchar(encoded_message_definition) WHERE topic_type = "
                         "'geometry_msgs/msg/WrenchStamped'",
    "QoS": "UPDATE topics SET offered_qos_profiles = replace(offered_qos_profiles, "
           "'depth: 10', 'depth: 11') WHERE name = '" + THRUST + "'",
    "a message deleted": "DELETE FROM messages WHERE id = 120",
}


@pytest.mark.parametrize("name", list(SQL_FLIPS))
def test_a_change_in_each_byte_class_of_an_sqlite3_bag_is_found(
    sqlite_bag, tmp_path: Path, name: str
) -> None:
    bag, original = sqlite_bag
    copy = tmp_path / "bag"
    shutil.copytree(bag, copy)
    _flip_sql(next(copy.glob("*.db3")), SQL_FLIPS[name])
    assert content(copy) != original, f"{name}: the edit changed nothing a reader sees"
    assert outcome(copy, original) == "found", name


def test_seeded_random_flips_in_an_sqlite3_file_are_found_or_change_nothing(
    sqlite_bag, tmp_path: Path
) -> None:
    bag, original = sqlite_bag
    db = next(bag.glob("*.db3"))
    data = db.read_bytes()
    rng = random.Random(29)
    results: dict[str, int] = {"found": 0, "unchanged": 0, "silent": 0}
    for trial in range(RANDOM_FLIPS):
        copy = tmp_path / f"flip{trial}"
        shutil.copytree(bag, copy)
        flipped = bytearray(data)
        for _ in range(2):
            flipped[rng.randrange(len(flipped))] ^= 1 << rng.randrange(8)
        next(copy.glob("*.db3")).write_bytes(bytes(flipped))
        results[outcome(copy, original)] += 1
        shutil.rmtree(copy)
    assert results["silent"] == 0, results
    assert results["found"] > 0, results


def test_a_flipped_sqlite3_payload_is_dropped_and_counted_with_allow_damaged(
    sqlite_bag, tmp_path: Path
) -> None:
    bag, (_, original) = sqlite_bag
    copy = tmp_path / "bag"
    shutil.copytree(bag, copy)
    _flip_sql(next(copy.glob("*.db3")), SQL_FLIPS["payload"])
    check = verify_digests(copy, read_sidecar(copy / SIDECAR_NAME))
    assert len(check.damaged) == 1 and check.damaged[0].topic == THRUST
    with readable_bag(copy, allow_damaged=True) as (path, integrity):
        assert integrity.lost == {THRUST: 1}
        _, messages = content(path)
        assert len(messages) == len(original) - 1
        assert set(messages) < set(original)
        assert next(path.glob("*.db3"))  # the salvaged copy stays sqlite3


def test_digests_after_a_kill_cover_what_the_storage_holds(tmp_path: Path) -> None:
    """A recorder that never closes (as after SIGKILL): repair verifies every kept message."""
    bag = BagRecorder(tmp_path / "bag", storage="mcap", sync=False).open()
    bag.add_topic(THRUST, "geometry_msgs/msg/WrenchStamped")
    # ~3 MB: chunks of 1 MiB go to the file between flushes, each after the digests' flush.
    payload = _wrench(0)
    for k in range(30000):
        bag.write(THRUST, 1_000_000_000 + k * 1_000_000, payload)
    report = repair_bag(tmp_path / "bag")
    assert report.output is not None
    assert not report.dropped, report.summary_line()
    assert report.message_count > 0
    assert check_bag(report.output).ok
