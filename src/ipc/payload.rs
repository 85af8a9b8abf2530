//! The shared-memory payloads of the IPC contract (docs/ipc.md, "IPC payload layout").
//!
//! Both types are `#[repr(C)]`, contain only fixed-size fields (no pointers, no heap), derive
//! [`ZeroCopySend`] and carry an explicit iceoryx2 type name that includes the schema version,
//! so a peer built against another layout fails to open the service instead of misreading it.
//! Fields are private: constructors validate, and accessors of a received payload never read
//! past the bounded arrays even when a foreign peer wrote an inconsistent count.
//!
//! The byte layout for C/C++ peers is documented in docs/ipc.md ("IPC payload layout") and
//! pinned by tests with [`std::mem::offset_of!`].

use iceoryx2::prelude::ZeroCopySend;

use super::IpcError;
use crate::chunk::EventKind;
use crate::frame::FrameIndex;
use crate::metrics::Span;
use crate::online::{EventRecord, Occurrence};

/// Version of the [`Frame`] layout; bumped with any change of it (and the type name with it).
pub const SCHEMA_VERSION: u32 = 2;
/// Version of the [`UnitMotionEvent`] layout (3: the event kind, the bout count and period).
pub const EVENT_SCHEMA_VERSION: u32 = 3;
/// Capacity of [`Frame`] values (joint channels per frame).
pub const MAX_VALUES: usize = 128;
/// Capacity of [`UnitMotionEvent`] letters (elemental motions per unit motion): the streaming
/// chunker reports no longer occurrence.
pub const MAX_LETTERS: usize = crate::chunk::stream::MAX_KEYWORD_LETTERS;

fn check_version(expected: u32, found: u32) -> Result<(), IpcError> {
    if found == expected {
        Ok(())
    } else {
        Err(IpcError::SchemaVersion { expected, found })
    }
}

/// A bounded array's count must be in 1..=capacity.
fn check_count(
    n: usize,
    capacity: usize,
    err: impl FnOnce(usize, usize) -> IpcError,
) -> Result<(), IpcError> {
    if n == 0 || n > capacity {
        Err(err(n, capacity))
    } else {
        Ok(())
    }
}

/// One frame of a capture stream: `n_values` joint-channel values at one instant.
///
/// Layout (size 544, alignment 8): see docs/ipc.md.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("articulate.Frame.v2")]
pub struct Frame {
    schema_version: u32,
    stream_id: u32,
    sequence: FrameIndex,
    capture_ns: u64,
    n_values: u32,
    flags: u32,
    values: [f32; MAX_VALUES],
}

/// [`Frame::flags`] bit 0: the capture numbers the stream's frames contiguously and re-sends
/// them on request ([`FrameAck`] `RESUME`); the daemon then rejects duplicates and gaps.
pub const FRAME_RELIABLE: u32 = 1;
/// [`Frame::flags`] bit 1: the capture asks the daemon to make the stream durable soon (a
/// checkpoint after the drain that processed this frame), so it can forget its frames.
pub const FRAME_CHECKPOINT: u32 = 1 << 1;
/// [`Frame::flags`] bit 2: the capture cannot re-send the frames before this one: the daemon
/// accepts the gap (and counts the frames lost).
pub const FRAME_GAP: u32 = 1 << 2;

impl Frame {
    /// A frame of stream `stream_id`, sequence number `sequence` (the publisher's frame index),
    /// captured at `capture_ns` (CLOCK_MONOTONIC ns unless the capture clock says otherwise).
    ///
    /// Fails if there are more than [`MAX_VALUES`] values or none. Values are not checked for
    /// finiteness here: the daemon rejects and counts non-finite frames at ingest.
    pub fn new(
        stream_id: u32,
        sequence: FrameIndex,
        capture_ns: u64,
        values: &[f32],
    ) -> Result<Self, IpcError> {
        check_count(values.len(), MAX_VALUES, |found, capacity| {
            IpcError::TooManyValues { found, capacity }
        })?;
        let mut frame = Self {
            schema_version: SCHEMA_VERSION,
            stream_id,
            sequence,
            capture_ns,
            n_values: values.len() as u32,
            flags: 0,
            values: [0.0; MAX_VALUES],
        };
        frame.values[..values.len()].copy_from_slice(values);
        Ok(frame)
    }

    /// [`Frame::new`] with `flags` ([`FRAME_RELIABLE`], [`FRAME_CHECKPOINT`], [`FRAME_GAP`];
    /// unknown bits are kept and ignored by the daemon).
    pub fn with_flags(
        stream_id: u32,
        sequence: FrameIndex,
        capture_ns: u64,
        values: &[f32],
        flags: u32,
    ) -> Result<Self, IpcError> {
        let mut frame = Self::new(stream_id, sequence, capture_ns, values)?;
        frame.flags = flags;
        Ok(frame)
    }

    /// Checks a received frame's header: schema version and value count within capacity.
    pub fn check(&self) -> Result<(), IpcError> {
        check_version(SCHEMA_VERSION, self.schema_version)?;
        check_count(self.n_values as usize, MAX_VALUES, |found, capacity| {
            IpcError::TooManyValues { found, capacity }
        })
    }

    /// The flag bits (0 from a peer that predates them: today's unreliable behaviour).
    pub fn flags(&self) -> u32 {
        self.flags
    }

    /// Replaces the flag bits.
    pub fn set_flags(&mut self, flags: u32) {
        self.flags = flags;
    }

    /// [`FRAME_RELIABLE`] is set.
    pub fn is_reliable(&self) -> bool {
        self.flags & FRAME_RELIABLE != 0
    }

    /// [`FRAME_CHECKPOINT`] is set.
    pub fn wants_checkpoint(&self) -> bool {
        self.flags & FRAME_CHECKPOINT != 0
    }

    /// [`FRAME_GAP`] is set.
    pub fn accepts_gap(&self) -> bool {
        self.flags & FRAME_GAP != 0
    }

    /// The schema version the writer used.
    pub fn schema_version(&self) -> u32 {
        self.schema_version
    }

    /// The stream (person, rig) this frame belongs to.
    pub fn stream_id(&self) -> u32 {
        self.stream_id
    }

    /// The publisher's frame sequence number (input row for `replay`).
    pub fn sequence(&self) -> FrameIndex {
        self.sequence
    }

    /// Capture time in nanoseconds.
    pub fn capture_ns(&self) -> u64 {
        self.capture_ns
    }

    /// The number of values as written (may exceed [`MAX_VALUES`] in a corrupt frame; see
    /// [`Frame::check`]).
    pub fn n_values(&self) -> usize {
        self.n_values as usize
    }

    /// The values, clamped to the capacity.
    pub fn values(&self) -> &[f32] {
        &self.values[..self.n_values().min(MAX_VALUES)]
    }
}

/// One occurrence of a unit motion (keyword) in a stream, published when its last letter
/// settles, or the start or end of a bout of them ([`EventKind`]).
///
/// Layout (size 224, alignment 8): see docs/ipc.md.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("articulate.UnitMotionEvent.v3")]
pub struct UnitMotionEvent {
    schema_version: u32,
    stream_id: u32,
    event_sequence: u64,
    keyword_id: u32,
    n_letters: u32,
    start_frame: FrameIndex,
    end_frame: FrameIndex,
    start_ns: u64,
    end_ns: u64,
    publish_ns: u64,
    decided_frame: FrameIndex,
    kind: u32,
    count: u32,
    period_ns: u64,
    period_spread_ns: u64,
    letters: [u32; MAX_LETTERS],
}

impl UnitMotionEvent {
    /// An event for `occ`, number `event_sequence` of its stream, published at `publish_ns`.
    ///
    /// Fails if the letters are empty or exceed [`MAX_LETTERS`], or if the span is empty or
    /// reversed.
    pub fn new(occ: &Occurrence, event_sequence: u64, publish_ns: u64) -> Result<Self, IpcError> {
        let word = &occ.word;
        check_count(word.letters.len(), MAX_LETTERS, |found, capacity| {
            IpcError::TooManyLetters { found, capacity }
        })?;
        if word.end_frame <= word.start_frame {
            return Err(IpcError::EmptySpan {
                start: word.start_frame,
                end: word.end_frame,
            });
        }
        let mut letters = [0; MAX_LETTERS];
        letters[..word.letters.len()].copy_from_slice(&word.letters);
        Ok(Self {
            schema_version: EVENT_SCHEMA_VERSION,
            stream_id: occ.stream_id,
            event_sequence,
            keyword_id: word.keyword,
            n_letters: word.letters.len() as u32,
            start_frame: word.start_frame,
            end_frame: word.end_frame,
            start_ns: occ.start_ns,
            end_ns: occ.end_ns,
            publish_ns,
            decided_frame: occ.decided_frame,
            kind: occ.kind.code(),
            count: occ.count,
            period_ns: occ.period_ns,
            period_spread_ns: occ.period_spread_ns,
            letters,
        })
    }

    /// Checks a received event's header: schema version, kind and letter count within
    /// capacity.
    pub fn check(&self) -> Result<(), IpcError> {
        check_version(EVENT_SCHEMA_VERSION, self.schema_version)?;
        if EventKind::from_code(self.kind).is_none() {
            return Err(IpcError::EventKind { found: self.kind });
        }
        check_count(self.n_letters as usize, MAX_LETTERS, |found, capacity| {
            IpcError::TooManyLetters { found, capacity }
        })
    }

    /// An occurrence, or the start or end of a bout (an unknown code reads as an occurrence;
    /// [`UnitMotionEvent::check`] refuses it).
    pub fn kind(&self) -> EventKind {
        EventKind::from_code(self.kind).unwrap_or_default()
    }

    /// A bout's repetitions so far (1 for an occurrence).
    pub fn count(&self) -> u32 {
        self.count
    }

    /// A bout's mean period, ns (0 for an occurrence).
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The standard deviation of a bout's periods, ns (0 for an occurrence).
    pub fn period_spread_ns(&self) -> u64 {
        self.period_spread_ns
    }

    /// The schema version the writer used.
    pub fn schema_version(&self) -> u32 {
        self.schema_version
    }

    /// The stream.
    pub fn stream_id(&self) -> u32 {
        self.stream_id
    }

    /// The event's number within its stream (0, 1, 2, ...).
    pub fn event_sequence(&self) -> u64 {
        self.event_sequence
    }

    /// The keyword (unit motion) id.
    pub fn keyword_id(&self) -> u32 {
        self.keyword_id
    }

    /// The keyword's letters, clamped to the capacity.
    pub fn letters(&self) -> &[u32] {
        &self.letters[..(self.n_letters as usize).min(MAX_LETTERS)]
    }

    /// Sequence number of the first frame.
    pub fn start_frame(&self) -> FrameIndex {
        self.start_frame
    }

    /// Sequence number one past the last frame.
    pub fn end_frame(&self) -> FrameIndex {
        self.end_frame
    }

    /// The frames it spans.
    pub fn span(&self) -> Span {
        Span {
            start: self.start_frame,
            end: self.end_frame,
        }
    }

    /// Capture time of the first frame, ns.
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// Capture time at the end of the span, ns.
    pub fn end_ns(&self) -> u64 {
        self.end_ns
    }

    /// When the daemon published the event (CLOCK_MONOTONIC ns).
    pub fn publish_ns(&self) -> u64 {
        self.publish_ns
    }

    /// Sequence number of the frame whose processing decided the event: `decided_frame -
    /// end_frame` frames is the settle delay, and a capture process that remembers when it sent
    /// that frame measures the daemon's own latency.
    pub fn decided_frame(&self) -> FrameIndex {
        self.decided_frame
    }

    /// Stamps the publish time (the publisher does, just before sending).
    pub fn set_publish_ns(&mut self, ns: u64) {
        self.publish_ns = ns;
    }

    /// The event as one JSON Lines record of the event format (docs/ipc.md; no newline).
    pub fn to_json(&self) -> String {
        serde_json::to_string(&EventRecord::from(self)).expect("an EventRecord always serializes")
    }
}

impl UnitMotionEvent {
    /// The event of a record written by [`UnitMotionEvent::to_json`] (or the daemon's journal):
    /// its number must be set; the publish time is the record's or 0.
    pub fn from_record(r: &EventRecord) -> Result<Self, IpcError> {
        let occ = Occurrence {
            stream_id: r.stream,
            word: crate::chunk::Occurrence {
                keyword: r.keyword,
                letters: r.letters.clone(),
                start_letter: 0,
                start_frame: r.start_frame,
                end_frame: r.end_frame,
            },
            start_ns: r.start_ns,
            end_ns: r.end_ns,
            decided_frame: r.decided_frame.unwrap_or(r.end_frame),
            kind: r.kind,
            count: r.count.unwrap_or(1),
            period_ns: r.period_ns.unwrap_or(0),
            period_spread_ns: r.period_spread_ns.unwrap_or(0),
        };
        Self::new(&occ, r.event.unwrap_or(0), r.publish_ns.unwrap_or(0))
    }
}

/// Version of the [`FrameAck`] layout (its type name carries it).
pub const ACK_SCHEMA_VERSION: u32 = 1;
/// [`FrameAck::kind`]: what the daemon has of a stream (after a drain or a checkpoint).
pub const ACK_PROGRESS: u32 = 0;
/// [`FrameAck::kind`]: the daemon rejected a reliable frame (a gap or a duplicate) and wants
/// [`FrameAck::next`] next.
pub const ACK_RESUME: u32 = 1;
/// [`FrameAck::kind`]: the stream failed in the daemon (its stage panicked): the daemon discards
/// its frames, up to [`FrameAck::processed`] so far, and never processes another.
pub const ACK_FAILED: u32 = 2;
/// "None" in the sequence fields of a [`FrameAck`].
pub const ACK_NONE: u64 = u64::MAX;

/// The daemon's acknowledgement of a stream's frames, on `<frames_service>/acks`
/// (docs/ipc.md, "Acknowledgements").
///
/// Sequence fields hold [`ACK_NONE`] for "none"; the accessors return `Option`s.
/// Layout (size 48, alignment 8): see docs/ipc.md.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("articulate.FrameAck.v1")]
pub struct FrameAck {
    schema_version: u32,
    stream_id: u32,
    kind: u32,
    reserved: u32,
    epoch: u64,
    processed: u64,
    durable: u64,
    next: u64,
}

fn none_as_max(v: Option<u64>) -> u64 {
    v.unwrap_or(ACK_NONE)
}

fn max_as_none(v: u64) -> Option<u64> {
    (v != ACK_NONE).then_some(v)
}

impl FrameAck {
    /// A `PROGRESS` ack: the stage of `stream_id` processed up to `processed`, a durable
    /// checkpoint covers up to `durable`, the daemon accepted frames up to `next - 1`.
    pub fn progress(
        stream_id: u32,
        epoch: u64,
        processed: Option<u64>,
        durable: Option<u64>,
        next: Option<u64>,
    ) -> Self {
        Self {
            schema_version: ACK_SCHEMA_VERSION,
            stream_id,
            kind: ACK_PROGRESS,
            reserved: 0,
            epoch,
            processed: none_as_max(processed),
            durable: none_as_max(durable),
            next: none_as_max(next),
        }
    }

    /// A `RESUME` ack: send `next` next (`None`: the daemon holds nothing of the stream; send
    /// from the oldest frame you still have, marked [`FRAME_GAP`]).
    pub fn resume(stream_id: u32, epoch: u64, next: Option<u64>) -> Self {
        Self {
            kind: ACK_RESUME,
            next: none_as_max(next),
            ..Self::progress(stream_id, epoch, None, None, None)
        }
    }

    /// A `FAILED` ack: stream `stream_id` failed; its frame `discarded` was discarded, as every
    /// frame of it will be.
    pub fn failed(stream_id: u32, epoch: u64, discarded: u64) -> Self {
        Self {
            kind: ACK_FAILED,
            ..Self::progress(stream_id, epoch, Some(discarded), None, None)
        }
    }

    /// Checks a received ack: schema version and a known kind.
    pub fn check(&self) -> Result<(), IpcError> {
        if self.schema_version != ACK_SCHEMA_VERSION {
            return Err(IpcError::SchemaVersion {
                expected: ACK_SCHEMA_VERSION,
                found: self.schema_version,
            });
        }
        if self.kind > ACK_FAILED {
            return Err(IpcError::iceoryx(
                "read an ack",
                format!("kind {}", self.kind),
            ));
        }
        Ok(())
    }

    /// The stream.
    pub fn stream_id(&self) -> u32 {
        self.stream_id
    }

    /// [`ACK_PROGRESS`], [`ACK_RESUME`] or [`ACK_FAILED`].
    pub fn kind(&self) -> u32 {
        self.kind
    }

    /// Whether this is a `RESUME`.
    pub fn is_resume(&self) -> bool {
        self.kind == ACK_RESUME
    }

    /// Whether this is a `FAILED`.
    pub fn is_failed(&self) -> bool {
        self.kind == ACK_FAILED
    }

    /// The daemon's life id (another after every restart).
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The last sequence the stage processed.
    pub fn processed(&self) -> Option<u64> {
        max_as_none(self.processed)
    }

    /// The last sequence a durable checkpoint covers (the capture may forget frames up to it).
    pub fn durable(&self) -> Option<u64> {
        max_as_none(self.durable)
    }

    /// The sequence the daemon wants next.
    pub fn next(&self) -> Option<u64> {
        max_as_none(self.next)
    }
}

impl From<&UnitMotionEvent> for EventRecord {
    fn from(e: &UnitMotionEvent) -> Self {
        let bout = e.kind() != EventKind::Occurrence;
        Self {
            stream: e.stream_id,
            kind: e.kind(),
            keyword: e.keyword_id,
            letters: e.letters().to_vec(),
            start_frame: e.start_frame,
            end_frame: e.end_frame,
            start_ns: e.start_ns,
            end_ns: e.end_ns,
            count: bout.then_some(e.count),
            period_ns: bout.then_some(e.period_ns),
            period_spread_ns: bout.then_some(e.period_spread_ns),
            event: Some(e.event_sequence),
            publish_ns: Some(e.publish_ns),
            decided_frame: Some(e.decided_frame),
        }
    }
}

/// One field of a payload, as `articulate layout` prints it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct FieldLayout {
    /// The field's name (as in docs/ipc.md).
    pub name: &'static str,
    /// Its byte offset ([`std::mem::offset_of!`]).
    pub offset: usize,
    /// Its size in bytes.
    pub size: usize,
    /// Its Rust type (`u32`, `u64`, `[f32; 128]`).
    pub rust_type: &'static str,
}

/// A payload's layout: what a peer in another language must reproduce exactly.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct PayloadLayout {
    /// The Rust type's name.
    pub rust_name: &'static str,
    /// The iceoryx2 type name the service records.
    pub type_name: &'static str,
    /// `size_of`.
    pub size: usize,
    /// `align_of`.
    pub align: usize,
    /// Every field, in order.
    pub fields: Vec<FieldLayout>,
}

fn field<T, F>(name: &'static str, offset: usize, _: fn(&T) -> &F) -> FieldLayout {
    FieldLayout {
        name,
        offset,
        size: std::mem::size_of::<F>(),
        rust_type: std::any::type_name::<F>(),
    }
}

/// The layout of payload `$t` with fields `$f` (every field, in declaration order: a unit test
/// checks that they tile the type).
macro_rules! payload_layout {
    ($t:ident { $($f:ident),+ $(,)? }) => {
        PayloadLayout {
            rust_name: stringify!($t),
            // SAFETY: type_name only returns the derive's string.
            type_name: unsafe { <$t as ZeroCopySend>::type_name() },
            size: std::mem::size_of::<$t>(),
            align: std::mem::align_of::<$t>(),
            fields: vec![$(field(stringify!($f), std::mem::offset_of!($t, $f), |p: &$t| &p.$f)),+],
        }
    };
}

/// The layouts of every payload of the contract: [`Frame`], [`UnitMotionEvent`], [`FrameAck`].
pub fn layouts() -> Vec<PayloadLayout> {
    vec![
        payload_layout!(Frame {
            schema_version,
            stream_id,
            sequence,
            capture_ns,
            n_values,
            flags,
            values,
        }),
        payload_layout!(UnitMotionEvent {
            schema_version,
            stream_id,
            event_sequence,
            keyword_id,
            n_letters,
            start_frame,
            end_frame,
            start_ns,
            end_ns,
            publish_ns,
            decided_frame,
            kind,
            count,
            period_ns,
            period_spread_ns,
            letters,
        }),
        payload_layout!(FrameAck {
            schema_version,
            stream_id,
            kind,
            reserved,
            epoch,
            processed,
            durable,
            next,
        }),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    /// The layouts `articulate layout` prints list every field: in order, without gaps or
    /// overlaps, up to the type's size (so a field added to a payload and not to
    /// [`layouts`] fails here, and one added to both fails the Python client's layout test).
    #[test]
    fn layouts_tile_every_payload() {
        let all = layouts();
        assert_eq!(all.len(), 3);
        for l in &all {
            let mut end = 0;
            for f in &l.fields {
                assert_eq!(
                    f.offset, end,
                    "{}.{} does not follow its predecessor",
                    l.rust_name, f.name
                );
                end = f.offset + f.size;
            }
            assert_eq!(
                end, l.size,
                "{} has bytes no listed field covers",
                l.rust_name
            );
            assert!(l.type_name.starts_with("articulate."), "{}", l.type_name);
        }
        assert_eq!(all[0].fields[6].rust_type, "[f32; 128]");
        assert_eq!(all[1].type_name, "articulate.UnitMotionEvent.v3");
    }

    #[test]
    fn frame_layout_matches_the_documented_offsets() {
        assert_eq!(offset_of!(Frame, schema_version), 0);
        assert_eq!(offset_of!(Frame, stream_id), 4);
        assert_eq!(offset_of!(Frame, sequence), 8);
        assert_eq!(offset_of!(Frame, capture_ns), 16);
        assert_eq!(offset_of!(Frame, n_values), 24);
        assert_eq!(offset_of!(Frame, flags), 28);
        assert_eq!(offset_of!(Frame, values), 32);
        assert_eq!(size_of::<Frame>(), 32 + 4 * MAX_VALUES);
        assert_eq!(size_of::<Frame>(), 544);
        assert_eq!(align_of::<Frame>(), 8);
    }

    #[test]
    fn event_layout_matches_the_documented_offsets() {
        assert_eq!(offset_of!(UnitMotionEvent, schema_version), 0);
        assert_eq!(offset_of!(UnitMotionEvent, stream_id), 4);
        assert_eq!(offset_of!(UnitMotionEvent, event_sequence), 8);
        assert_eq!(offset_of!(UnitMotionEvent, keyword_id), 16);
        assert_eq!(offset_of!(UnitMotionEvent, n_letters), 20);
        assert_eq!(offset_of!(UnitMotionEvent, start_frame), 24);
        assert_eq!(offset_of!(UnitMotionEvent, end_frame), 32);
        assert_eq!(offset_of!(UnitMotionEvent, start_ns), 40);
        assert_eq!(offset_of!(UnitMotionEvent, end_ns), 48);
        assert_eq!(offset_of!(UnitMotionEvent, publish_ns), 56);
        assert_eq!(offset_of!(UnitMotionEvent, decided_frame), 64);
        assert_eq!(offset_of!(UnitMotionEvent, kind), 72);
        assert_eq!(offset_of!(UnitMotionEvent, count), 76);
        assert_eq!(offset_of!(UnitMotionEvent, period_ns), 80);
        assert_eq!(offset_of!(UnitMotionEvent, period_spread_ns), 88);
        assert_eq!(offset_of!(UnitMotionEvent, letters), 96);
        assert_eq!(size_of::<UnitMotionEvent>(), 96 + 4 * MAX_LETTERS);
        assert_eq!(size_of::<UnitMotionEvent>(), 224);
        assert_eq!(align_of::<UnitMotionEvent>(), 8);
    }

    #[test]
    fn ack_layout_matches_the_documented_offsets() {
        assert_eq!(offset_of!(FrameAck, schema_version), 0);
        assert_eq!(offset_of!(FrameAck, stream_id), 4);
        assert_eq!(offset_of!(FrameAck, kind), 8);
        assert_eq!(offset_of!(FrameAck, reserved), 12);
        assert_eq!(offset_of!(FrameAck, epoch), 16);
        assert_eq!(offset_of!(FrameAck, processed), 24);
        assert_eq!(offset_of!(FrameAck, durable), 32);
        assert_eq!(offset_of!(FrameAck, next), 40);
        assert_eq!(size_of::<FrameAck>(), 48);
        assert_eq!(align_of::<FrameAck>(), 8);
        // SAFETY: type_name only returns the derive's string.
        let name = unsafe { <FrameAck as ZeroCopySend>::type_name() };
        assert_eq!(name, format!("articulate.FrameAck.v{ACK_SCHEMA_VERSION}"));
    }

    #[test]
    fn acks_say_none_with_the_sentinel_and_flags_are_separate_bits() {
        let a = FrameAck::progress(3, 9, Some(10), None, Some(11));
        assert_eq!(
            (a.processed(), a.durable(), a.next()),
            (Some(10), None, Some(11))
        );
        assert!(!a.is_resume());
        a.check().unwrap();
        let r = FrameAck::resume(3, 9, None);
        assert!(r.is_resume() && r.next().is_none() && r.processed().is_none());
        let f = Frame::with_flags(0, 1, 2, &[1.0], FRAME_RELIABLE | FRAME_GAP).unwrap();
        assert!(f.is_reliable() && f.accepts_gap() && !f.wants_checkpoint());
        assert_eq!(Frame::new(0, 1, 2, &[1.0]).unwrap().flags(), 0);
    }

    #[test]
    fn an_event_survives_its_record() {
        let e = UnitMotionEvent::new(&occurrence(vec![10, 7, 14], 1200, 1337), 4, 0).unwrap();
        let back = UnitMotionEvent::from_record(&EventRecord::from(&e)).unwrap();
        assert_eq!(back, e);
    }

    #[test]
    fn type_names_carry_the_schema_version() {
        use iceoryx2::prelude::ZeroCopySend;
        // SAFETY: type_name only returns the derive's string.
        let (f, e) = unsafe { (Frame::type_name(), UnitMotionEvent::type_name()) };
        assert_eq!(f, format!("articulate.Frame.v{SCHEMA_VERSION}"));
        assert_eq!(
            e,
            format!("articulate.UnitMotionEvent.v{EVENT_SCHEMA_VERSION}")
        );
    }

    #[test]
    fn frame_constructor_bounds_values() {
        let f = Frame::new(3, 7, 11, &[1.0, 2.0]).unwrap();
        assert_eq!(
            (f.stream_id(), f.sequence(), f.capture_ns(), f.values()),
            (3, 7, 11, &[1.0f32, 2.0][..])
        );
        f.check().unwrap();
        let too_many = vec![0.0; MAX_VALUES + 1];
        insta::assert_snapshot!(
            Frame::new(0, 0, 0, &too_many).unwrap_err(),
            @"a frame holds 1 to 128 values, got 129"
        );
        assert!(Frame::new(0, 0, 0, &[]).is_err());
        assert!(Frame::new(0, 0, 0, &vec![0.0; MAX_VALUES]).is_ok());
    }

    #[test]
    fn corrupt_received_frames_fail_check_and_never_read_out_of_bounds() {
        let mut f = Frame::new(0, 0, 0, &[1.0]).unwrap();
        f.n_values = 1000;
        assert!(f.check().is_err());
        assert_eq!(f.values().len(), MAX_VALUES);
        let mut g = Frame::new(0, 0, 0, &[1.0]).unwrap();
        g.schema_version = 99;
        insta::assert_snapshot!(g.check().unwrap_err(), @"payload schema version 99, expected 2");
    }

    fn occurrence(letters: Vec<u32>, start: FrameIndex, end: FrameIndex) -> Occurrence {
        Occurrence {
            stream_id: 2,
            word: crate::chunk::Occurrence {
                keyword: 5,
                letters,
                start_letter: 0,
                start_frame: start,
                end_frame: end,
            },
            start_ns: 100,
            end_ns: 200,
            decided_frame: end + 150,
            kind: crate::chunk::EventKind::Occurrence,
            count: 1,
            period_ns: 0,
            period_spread_ns: 0,
        }
    }

    #[test]
    fn event_constructor_bounds_letters_and_span() {
        let e = UnitMotionEvent::new(&occurrence(vec![10, 7, 14], 1200, 1337), 4, 999).unwrap();
        e.check().unwrap();
        assert_eq!(e.letters(), &[10, 7, 14]);
        assert_eq!(e.decided_frame(), 1487);
        assert_eq!(
            e.to_json(),
            r#"{"stream":2,"keyword":5,"letters":[10,7,14],"start_frame":1200,"end_frame":1337,"start_ns":100,"end_ns":200,"event":4,"publish_ns":999,"decided_frame":1487}"#
        );
        insta::assert_snapshot!(
            UnitMotionEvent::new(&occurrence(vec![1; MAX_LETTERS + 1], 0, 1), 0, 0).unwrap_err(),
            @"an event holds 1 to 32 letters, got 33"
        );
        insta::assert_snapshot!(
            UnitMotionEvent::new(&occurrence(vec![1], 5, 5), 0, 0).unwrap_err(),
            @"an event's frame span [5, 5) is empty"
        );
    }

    #[test]
    fn a_bout_event_carries_its_kind_count_and_period_through_payload_and_json() {
        let occ = Occurrence {
            kind: EventKind::BoutEnded,
            count: 7,
            period_ns: 1_500_000_000,
            period_spread_ns: 20_000_000,
            ..occurrence(vec![3, 4], 100, 1000)
        };
        let e = UnitMotionEvent::new(&occ, 9, 5).unwrap();
        e.check().unwrap();
        assert_eq!(
            (e.kind(), e.count(), e.period_ns(), e.period_spread_ns()),
            (EventKind::BoutEnded, 7, 1_500_000_000, 20_000_000)
        );
        let json = e.to_json();
        assert_eq!(
            json,
            r#"{"stream":2,"kind":"bout_ended","keyword":5,"letters":[3,4],"start_frame":100,"end_frame":1000,"start_ns":100,"end_ns":200,"count":7,"period_ns":1500000000,"period_spread_ns":20000000,"event":9,"publish_ns":5,"decided_frame":1150}"#
        );
        let back = UnitMotionEvent::from_record(&serde_json::from_str(&json).unwrap()).unwrap();
        assert_eq!(back, e);
        // A kind this build does not know is refused.
        let mut bad = e;
        bad.kind = 3;
        insta::assert_snapshot!(
            bad.check().unwrap_err(),
            @"event kind 3 is unknown (0 occurrence, 1 bout started, 2 bout ended)"
        );
    }
}
