//! Events as ROS 2 messages: the CDR encoding of `articulate_msgs/msg/KeywordEvent`
//! (`clients/ros2/articulate_msgs/msg/KeywordEvent.msg`), for `articulate bridge --ros2`
//! (docs/ipc.md, "Across hosts").
//!
//! zenoh-bridge-ros2dds carries a ROS 2 topic `/a/b` on the zenoh key `a/b` (the leading `/`
//! dropped, its namespace, if configured, in front) with the message's serialized bytes as DDS
//! has them: a 4-byte encapsulation header, then the fields in XCDR1 (plain CDR). Here that is
//! little-endian (`00 01 00 00`), each field aligned to its own size counted from the end of
//! the header, a sequence as a `uint32` count and then its elements.

use super::UnitMotionEvent;

/// The message type, as ROS 2 names it.
pub const KEYWORD_EVENT_TYPE: &str = "articulate_msgs/msg/KeywordEvent";

/// The message definition the encoding follows (the file ROS 2 users build).
pub const KEYWORD_EVENT_MSG: &str =
    include_str!("../../clients/ros2/articulate_msgs/msg/KeywordEvent.msg");

/// The encapsulation header: CDR, little-endian, no options.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The ROS 2 topic of `host`'s events: `/articulate/<host>/keyword_events`.
pub fn keyword_events_topic(host: &str) -> String {
    format!("/articulate/{host}/keyword_events")
}

/// The zenoh key zenoh-bridge-ros2dds (without a namespace) carries `topic` on.
pub fn topic_key(topic: &str) -> &str {
    topic.strip_prefix('/').unwrap_or(topic)
}

/// Whether `name` is one token of a ROS 2 name: ASCII letters, digits and `_`, not empty,
/// not starting with a digit.
pub fn is_name_token(name: &str) -> bool {
    name.bytes().next().is_some_and(|b| !b.is_ascii_digit())
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
}

/// A little-endian CDR body after its encapsulation header.
struct Cdr {
    bytes: Vec<u8>,
}

impl Cdr {
    fn new() -> Self {
        let mut bytes = Vec::with_capacity(256);
        bytes.extend_from_slice(&CDR_LE_HEADER);
        Self { bytes }
    }

    /// Pads to a multiple of `n` bytes from the end of the header.
    fn align(&mut self, n: usize) {
        let body = self.bytes.len() - CDR_LE_HEADER.len();
        self.bytes.resize(self.bytes.len() + (n - body % n) % n, 0);
    }

    fn u32(&mut self, v: u32) {
        self.align(4);
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }

    fn u64(&mut self, v: u64) {
        self.align(8);
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }

    fn u32s(&mut self, v: &[u32]) {
        self.u32(v.len() as u32);
        v.iter().for_each(|&x| self.u32(x));
    }
}

/// `e` as a serialized `articulate_msgs/msg/KeywordEvent`, encapsulation header first.
pub fn keyword_event_cdr(e: &UnitMotionEvent) -> Vec<u8> {
    let mut c = Cdr::new();
    c.u32(e.stream_id());
    c.u32(e.keyword_id());
    c.u32s(e.letters());
    c.u64(e.start_frame());
    c.u64(e.end_frame());
    c.u64(e.start_ns());
    c.u64(e.end_ns());
    c.u64(e.event_sequence());
    c.u64(e.publish_ns());
    c.u64(e.decided_frame());
    c.u32(e.kind().code());
    c.u32(e.count());
    c.u64(e.period_ns());
    c.u64(e.period_spread_ns());
    c.bytes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::online::EventRecord;

    fn event(letters: Vec<u32>) -> UnitMotionEvent {
        UnitMotionEvent::from_record(&EventRecord {
            stream: 3,
            keyword: 7,
            letters,
            start_frame: 0x10,
            end_frame: 0x20,
            start_ns: 0x0102_0304_0506_0708,
            end_ns: 0x1112_1314_1516_1718,
            event: Some(5),
            publish_ns: Some(0x2122_2324_2526_2728),
            decided_frame: Some(0x30),
            kind: crate::chunk::EventKind::BoutEnded,
            count: Some(7),
            period_ns: Some(0x4142_4344_4546_4748),
            period_spread_ns: Some(0x5152_5354_5556_5758),
        })
        .unwrap()
    }

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    /// Bytes worked out by hand from the rules above: an odd letter count needs no padding
    /// before `start_frame` (offset 16), an even one 4 bytes (offset 20 -> 24).
    #[test]
    fn the_encoding_aligns_each_field_from_the_header() {
        let tail = "1000000000000000\
                    2000000000000000\
                    0807060504030201\
                    1817161514131211\
                    0500000000000000\
                    2827262524232221\
                    3000000000000000\
                    02000000\
                    07000000\
                    4847464544434241\
                    5857565554535251";
        let odd = keyword_event_cdr(&event(vec![9]));
        assert_eq!(
            hex(&odd),
            format!("00010000 03000000 07000000 01000000 09000000 {tail}").replace(' ', "")
        );
        let even = keyword_event_cdr(&event(vec![9, 10]));
        assert_eq!(
            hex(&even),
            format!("00010000 03000000 07000000 02000000 09000000 0a000000 00000000 {tail}")
                .replace(' ', "")
        );
    }

    /// The definition names the fields the encoder writes, in its order and types.
    #[test]
    fn the_message_file_declares_the_encoded_fields() {
        let fields: Vec<&str> = KEYWORD_EVENT_MSG
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .collect();
        assert_eq!(
            fields,
            [
                "uint32 stream",
                "uint32 keyword",
                "uint32[<=32] letters",
                "uint64 start_frame",
                "uint64 end_frame",
                "uint64 start_ns",
                "uint64 end_ns",
                "uint64 event",
                "uint64 publish_ns",
                "uint64 decided_frame",
                "uint32 kind",
                "uint32 count",
                "uint64 period_ns",
                "uint64 period_spread_ns",
            ]
        );
        assert_eq!(crate::ipc::MAX_LETTERS, 32);
    }

    #[test]
    fn topics_and_name_tokens() {
        assert_eq!(
            keyword_events_topic("lab"),
            "/articulate/lab/keyword_events"
        );
        assert_eq!(
            topic_key("/articulate/lab/keyword_events"),
            "articulate/lab/keyword_events"
        );
        for ok in ["lab", "rig_2", "_x", "A"] {
            assert!(is_name_token(ok), "{ok}");
        }
        for bad in ["", "2lab", "my-host", "a.b", "a/b", "é"] {
            assert!(!is_name_token(bad), "{bad}");
        }
    }
}
