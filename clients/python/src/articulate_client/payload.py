"""The shared-memory payloads of the IPC contract, as ctypes structures.

Each structure reproduces the `#[repr(C)]` Rust type of `src/ipc/payload.rs` field for field
(same order, natural alignment, no `_pack_`), and names itself with the same iceoryx2 type name
(`type_name()`), so the service the daemon created accepts it. The tests compare every size,
alignment, offset and type name with `articulate layout`.
"""

import ctypes

#: Version of the Frame layout (its type name carries it).
SCHEMA_VERSION = 2
#: Version of the UnitMotionEvent layout (3: the event kind, a bout's count and period).
EVENT_SCHEMA_VERSION = 3
#: Version of the FrameAck layout.
ACK_SCHEMA_VERSION = 1
#: Capacity of `Frame.values`.
MAX_VALUES = 128
#: Capacity of `UnitMotionEvent.letters`.
MAX_LETTERS = 32

#: `Frame.flags` bit 0: numbered contiguously, re-sent on request (the reliable rules).
FRAME_RELIABLE = 1
#: `Frame.flags` bit 1: make the stream durable soon.
FRAME_CHECKPOINT = 1 << 1
#: `Frame.flags` bit 2: the frames before this one cannot be re-sent.
FRAME_GAP = 1 << 2

#: `UnitMotionEvent.kind` values: one occurrence, a bout's start, a bout's end.
EVENT_OCCURRENCE, EVENT_BOUT_STARTED, EVENT_BOUT_ENDED = 0, 1, 2
#: Their names, as the JSON record's `kind` has them.
EVENT_KINDS = ("occurrence", "bout_started", "bout_ended")

#: `FrameAck.kind` values and the "none" sequence value.
ACK_PROGRESS, ACK_RESUME, ACK_FAILED = 0, 1, 2
ACK_NONE = (1 << 64) - 1


class Frame(ctypes.Structure):
    """One frame of a capture stream (`articulate.Frame.v2`, 544 bytes, alignment 8)."""

    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("stream_id", ctypes.c_uint32),
        ("sequence", ctypes.c_uint64),
        ("capture_ns", ctypes.c_uint64),
        ("n_values", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("values", ctypes.c_float * MAX_VALUES),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name the frames service records."""
        return "articulate.Frame.v2"


class UnitMotionEvent(ctypes.Structure):
    """One unit-motion event (`articulate.UnitMotionEvent.v3`, 224 bytes, alignment 8)."""

    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("stream_id", ctypes.c_uint32),
        ("event_sequence", ctypes.c_uint64),
        ("keyword_id", ctypes.c_uint32),
        ("n_letters", ctypes.c_uint32),
        ("start_frame", ctypes.c_uint64),
        ("end_frame", ctypes.c_uint64),
        ("start_ns", ctypes.c_uint64),
        ("end_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("decided_frame", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("count", ctypes.c_uint32),
        ("period_ns", ctypes.c_uint64),
        ("period_spread_ns", ctypes.c_uint64),
        ("letters", ctypes.c_uint32 * MAX_LETTERS),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name the events service records."""
        return "articulate.UnitMotionEvent.v3"


class FrameAck(ctypes.Structure):
    """The daemon's acknowledgement of a stream's frames (`articulate.FrameAck.v1`, 48 bytes).

    Only reliable captures read acks; the plain `FramePublisher` does not. Defined so the whole
    contract is checked against the daemon's layout.
    """

    _fields_ = [
        ("schema_version", ctypes.c_uint32),
        ("stream_id", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("epoch", ctypes.c_uint64),
        ("processed", ctypes.c_uint64),
        ("durable", ctypes.c_uint64),
        ("next", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name the acks service records."""
        return "articulate.FrameAck.v1"


#: Every payload of the contract, by its Rust name.
PAYLOADS = {"Frame": Frame, "UnitMotionEvent": UnitMotionEvent, "FrameAck": FrameAck}
