"""The ctypes payloads and the QoS constants against the Rust side's `articulate layout`.

A payload or service changed in Rust and not here fails these tests (and the real-process tests
in test_daemon.py, which open the daemon's services with them).
"""

import ctypes
import json
import subprocess

import pytest

import articulate_client as ac
from articulate_client import payload as pl
from articulate_client import qos

from conftest import articulate_bin

# The ctypes type of each Rust field type `articulate layout` names.
CTYPES = {
    "u32": ctypes.c_uint32,
    "u64": ctypes.c_uint64,
    "[f32; 128]": ctypes.c_float * 128,
    "[u32; 32]": ctypes.c_uint32 * 32,
}


@pytest.fixture(scope="module")
def contract() -> dict:
    out = subprocess.run([articulate_bin(), "layout"], capture_output=True, text=True,
                         check=True, timeout=60)
    return json.loads(out.stdout)


def test_every_rust_payload_has_a_ctypes_twin(contract):
    assert sorted(p["rust_name"] for p in contract["payloads"]) == sorted(pl.PAYLOADS)


@pytest.mark.parametrize("name", sorted(pl.PAYLOADS))
def test_payload_layout_equals_rust(contract, name):
    rust = next(p for p in contract["payloads"] if p["rust_name"] == name)
    py = pl.PAYLOADS[name]
    assert py.type_name() == rust["type_name"]
    assert ctypes.sizeof(py) == rust["size"]
    assert ctypes.alignment(py) == rust["align"]
    fields = [(f, t) for f, t in py._fields_]
    assert [f for f, _ in fields] == [f["name"] for f in rust["fields"]]
    for (fname, ftype), r in zip(fields, rust["fields"]):
        assert getattr(py, fname).offset == r["offset"], f"{name}.{fname} offset"
        assert getattr(py, fname).size == r["size"], f"{name}.{fname} size"
        expected = CTYPES[r["rust_type"]]
        assert ctypes.sizeof(ftype) == ctypes.sizeof(expected), f"{name}.{fname} type"
        assert getattr(ftype, "_type_", ftype) == getattr(expected, "_type_", expected), \
            f"{name}.{fname} is {ftype}, Rust has {r['rust_type']}"


def test_constants_equal_rust(contract):
    assert (pl.SCHEMA_VERSION, pl.EVENT_SCHEMA_VERSION, pl.ACK_SCHEMA_VERSION) == (
        contract["schema_version"], contract["event_schema_version"],
        contract["ack_schema_version"])
    assert list(pl.EVENT_KINDS) == contract["event_kinds"]
    assert (pl.MAX_VALUES, pl.MAX_LETTERS) == (contract["max_values"], contract["max_letters"])
    assert {"reliable": pl.FRAME_RELIABLE, "checkpoint": pl.FRAME_CHECKPOINT,
            "gap": pl.FRAME_GAP} == contract["frame_flags"]
    assert {"progress": pl.ACK_PROGRESS, "resume": pl.ACK_RESUME,
            "failed": pl.ACK_FAILED} == contract["ack_kinds"]
    assert pl.ACK_NONE == contract["ack_none"]


def test_service_names_and_qos_equal_rust(contract):
    s = contract["services"]
    assert s["frames"]["name"] == qos.FRAMES_SERVICE
    assert s["events"]["name"] == qos.EVENTS_SERVICE
    assert s["acks"]["name"] == qos.acks_service_name(qos.FRAMES_SERVICE)
    for key, mine in (("frames", qos.FRAMES_QOS), ("events", qos.EVENTS_QOS),
                      ("acks", qos.ACKS_QOS)):
        assert s[key]["qos"] == mine.__dict__, key
        assert pl.PAYLOADS[s[key]["payload"]] is not None
    assert s["wake"] == qos.WAKE_QOS.__dict__


def test_a_frame_holds_1_to_max_values_as_in_rust():
    pub = object.__new__(ac.FramePublisher)  # frame() needs no ports
    pub.stream_id, pub.sequence = 7, 41
    f = pub.frame([1.5, -2.0, 3.25], capture_ns=99)
    assert (f.schema_version, f.stream_id, f.sequence, f.capture_ns, f.n_values, f.flags) == (
        2, 7, 41, 99, 3, 0)
    assert list(f.values[:3]) == [1.5, -2.0, 3.25] and f.values[3] == 0.0
    assert pub.frame([0.0] * pl.MAX_VALUES).n_values == pl.MAX_VALUES
    for bad in ([], [0.0] * (pl.MAX_VALUES + 1)):
        with pytest.raises(ValueError, match=f"1 to {pl.MAX_VALUES} values, got {len(bad)}"):
            pub.frame(bad)
