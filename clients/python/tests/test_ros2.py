"""The bridge's ROS 2 route, `articulate bridge --role daemon --ros2`, over a real zenoh session
on loopback only (peer mode, an explicit tcp/127.0.0.1 endpoint, multicast scouting off).

Each event arrives as the bytes zenoh-bridge-ros2dds would hand to DDS for the topic
/articulate/<host>/keyword_events, and is decoded here by an independent CDR implementation
(rosbags' typesys, with the type registered from the committed .msg file, not from our code):
every field of every event the daemon published must round-trip exactly, and re-encoding the
decoded message must give the same bytes.
"""

import json
import queue
import socket
import time

import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from conftest import BUNDLED_CSV, ROOT, WATCHDOG, Env, Proc, articulate_bin

MSG = ROOT / "clients" / "ros2" / "articulate_msgs" / "msg" / "KeywordEvent.msg"
TYPE = "articulate_msgs/msg/KeywordEvent"
FIELDS = ["stream", "keyword", "letters", "start_frame", "end_frame", "start_ns", "end_ns",
          "event", "publish_ns", "decided_frame", "kind", "count", "period_ns",
          "period_spread_ns"]


def expected(record: dict) -> dict:
    """The message fields of a JSON event record (an occurrence's record leaves the bout fields
    out: kind 0, count 1, no period)."""
    kinds = {"occurrence": 0, "bout_started": 1, "bout_ended": 2}
    return {**record, "kind": kinds[record.get("kind", "occurrence")],
            "count": record.get("count", 1), "period_ns": record.get("period_ns", 0),
            "period_spread_ns": record.get("period_spread_ns", 0)}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def session(connect: str) -> zenoh.Session:
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", "[]")
    c.insert_json5("connect/endpoints", json.dumps([connect]))
    return zenoh.open(c)


def test_ros2_events_decode_against_the_message_definition(tmp_path, procs):
    jsonl = tmp_path / "events.jsonl"
    env = Env(tmp_path, "ros2", f'events_jsonl = "{jsonl}"', demo=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    daemon = Proc.daemon(env)
    procs.append(daemon)
    bridge = Proc([articulate_bin(), "bridge", "--config", env.config, "--role", "daemon",
                   "--host", "ros2_test", "--listen", endpoint, "--ros2"], capture_stdout=True)
    procs.append(bridge)
    bridge.wait_stderr("bridge ready")

    samples = queue.Queue()
    z = session(endpoint)
    sub = z.declare_subscriber(
        "articulate/ros2_test/keyword_events",
        lambda s: samples.put((str(s.key_expr), s.payload.to_bytes())))
    # Events wait in the bridge's events buffer until a zenoh subscriber matches: none is lost
    # to the subscription's propagation.
    replay = Proc([articulate_bin(), "replay", BUNDLED_CSV, "--config", env.config,
                   "--speed", "0"], capture_stdout=True)
    procs.append(replay)
    assert replay.wait_exit() == 0, "\n".join(replay.stderr_seen)
    daemon.terminate()
    published = [json.loads(l) for l in jsonl.read_text().splitlines()]
    assert published, "the daemon published no event"
    assert env.final_stats()["events_published"] == len(published)

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(MSG.read_text(), TYPE))
    deadline = time.monotonic() + WATCHDOG
    received = []
    while len(received) < len(published):
        left = deadline - time.monotonic()
        assert left > 0, f"{len(received)} of {len(published)} events arrived"
        try:
            received.append(samples.get(timeout=left))
        except queue.Empty:
            pass
    bridge.terminate()
    sub.undeclare()
    z.close()
    assert samples.empty(), "more samples than events"

    letter_counts = set()
    for (key, data), want in zip(received, published):
        assert key == "articulate/ros2_test/keyword_events"
        assert data[:4] == b"\x00\x01\x00\x00", data[:4].hex()
        msg = store.deserialize_cdr(data, TYPE)
        got = {f: getattr(msg, f) for f in FIELDS}
        got["letters"] = [int(x) for x in got["letters"]]
        assert got == {f: expected(want)[f] for f in FIELDS}
        assert bytes(store.serialize_cdr(msg, TYPE)) == data
        letter_counts.add(len(want["letters"]) % 2)
    # Both paddings before start_frame occur (none after an odd letter count, 4 bytes after an
    # even one), so a misaligned field cannot pass unnoticed.
    assert letter_counts == {0, 1}, letter_counts
