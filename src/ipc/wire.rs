//! The payloads off shared memory: as bytes and as JSON, checked on the way in, for transports
//! between hosts (`articulate bridge`, docs/ipc.md "Across hosts").
//!
//! - [`bytes_of`] / [`from_bytes`]: a payload's exact bytes (its documented layout, no
//!   padding), so a remote peer sees what a local one would.
//! - [`FrameGate`]: what a bridge admits into the daemon's frames service from the network:
//!   bytes of the layout or a JSON frame, of the stream its key names, with finite values and
//!   the stream's first width; everything else is refused and counted by reason.
//! - [`decode_ack`]: a [`FrameAck`] from bytes, checked.

use std::collections::BTreeMap;

use super::{Frame, FrameAck, IpcError, MAX_VALUES, UnitMotionEvent};

/// A payload whose every byte is a field: `#[repr(C)]` of integers and floats with no padding,
/// so any bytes of its size are a value and its bytes can be read.
///
/// # Safety
/// Implement only for such types (the layout tests in `payload.rs` pin them).
pub unsafe trait Plain: Copy + 'static {}

// SAFETY: u32, u32, u64, u64, u32, u32, f32[128]: 544 bytes, no padding (payload.rs tests).
unsafe impl Plain for Frame {}
// SAFETY: 4 x u32, 4 x u64: 48 bytes, no padding.
unsafe impl Plain for FrameAck {}
// SAFETY: u32, u32, u64, u32, u32, 6 x u64, u32[32]: 200 bytes, no padding.
unsafe impl Plain for UnitMotionEvent {}

/// The bytes of `payload`, in its documented layout.
pub fn bytes_of<T: Plain>(payload: &T) -> &[u8] {
    // SAFETY: `T: Plain` has no padding, so all size_of::<T>() bytes are initialized.
    unsafe {
        std::slice::from_raw_parts((payload as *const T).cast::<u8>(), std::mem::size_of::<T>())
    }
}

/// The payload `bytes` hold, if they are exactly its size (not yet checked).
pub fn from_bytes<T: Plain>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != std::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: the length matches and every bit pattern is a `T: Plain`; the read is unaligned.
    Some(unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// An ack from the network: its bytes, checked, of the stream its key names.
pub fn decode_ack(bytes: &[u8], key_stream: u32) -> Option<FrameAck> {
    let ack: FrameAck = from_bytes(bytes)?;
    (ack.check().is_ok() && ack.stream_id() == key_stream).then_some(ack)
}

/// A frame as JSON, for captures that do not write the byte layout (the stream is the key's).
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameJson {
    /// The frame's sequence number.
    pub sequence: u64,
    /// Capture time, CLOCK_MONOTONIC ns of the capture host.
    pub capture_ns: u64,
    /// 1 to [`MAX_VALUES`] values.
    pub values: Vec<f32>,
    /// [`Frame::flags`] (0 if absent).
    #[serde(default)]
    pub flags: u32,
}

/// Why a frame from the network was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    /// Neither the byte layout's size nor JSON of a frame, or a key without a stream number.
    Malformed,
    /// Bytes of another schema version.
    Schema,
    /// No values, or more than a frame holds.
    Count,
    /// The payload's stream is not the one its key names.
    Stream,
    /// A NaN or infinite value.
    NonFinite,
    /// A value count other than the stream's first frame's.
    Width,
}

impl Refusal {
    /// Every reason, in the order counters print.
    pub const ALL: [Self; 6] = [
        Self::Malformed,
        Self::Schema,
        Self::Count,
        Self::Stream,
        Self::NonFinite,
        Self::Width,
    ];

    /// The counter's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Malformed => "malformed",
            Self::Schema => "schema",
            Self::Count => "count",
            Self::Stream => "stream",
            Self::NonFinite => "nonfinite",
            Self::Width => "width",
        }
    }
}

/// The stream number a key's last chunk names (`articulate/<host>/frames/<stream>`).
pub fn key_stream(key: &str) -> Option<u32> {
    key.rsplit('/').next()?.parse().ok()
}

/// Admits frames from the network: each stream keeps the width of its first admitted frame.
#[derive(Debug, Default)]
pub struct FrameGate {
    widths: BTreeMap<u32, usize>,
    refused: BTreeMap<Refusal, u64>,
}

impl FrameGate {
    /// The frame `payload` under `key` holds, or why it is refused (counted).
    pub fn admit(&mut self, key: &str, payload: &[u8]) -> Result<Frame, Refusal> {
        let result = self.decode(key, payload);
        if let Err(r) = result {
            *self.refused.entry(r).or_default() += 1;
        }
        result
    }

    fn decode(&mut self, key: &str, payload: &[u8]) -> Result<Frame, Refusal> {
        let stream = key_stream(key).ok_or(Refusal::Malformed)?;
        let frame = if payload.first() == Some(&b'{') {
            let json: FrameJson =
                serde_json::from_slice(payload).map_err(|_| Refusal::Malformed)?;
            Frame::with_flags(
                stream,
                json.sequence,
                json.capture_ns,
                &json.values,
                json.flags,
            )
            .map_err(|_| Refusal::Count)?
        } else {
            let frame: Frame = from_bytes(payload).ok_or(Refusal::Malformed)?;
            match frame.check() {
                Ok(()) => {}
                Err(IpcError::SchemaVersion { .. }) => return Err(Refusal::Schema),
                Err(_) => return Err(Refusal::Count),
            }
            if frame.stream_id() != stream {
                return Err(Refusal::Stream);
            }
            frame
        };
        debug_assert!(frame.n_values() <= MAX_VALUES);
        if !frame.values().iter().all(|v| v.is_finite()) {
            return Err(Refusal::NonFinite);
        }
        let width = *self.widths.entry(stream).or_insert(frame.n_values());
        if width != frame.n_values() {
            return Err(Refusal::Width);
        }
        Ok(frame)
    }

    /// Frames refused, by reason.
    pub fn refused(&self) -> &BTreeMap<Refusal, u64> {
        &self.refused
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(stream: u32, seq: u64, values: &[f32]) -> Frame {
        Frame::new(stream, seq, 1000 + seq, values).unwrap()
    }

    #[test]
    fn bytes_round_trip_every_payload() {
        let f = Frame::with_flags(3, 7, 99, &[1.0, -2.5, 3.25], 5).unwrap();
        assert_eq!(bytes_of(&f).len(), 544);
        assert_eq!(from_bytes::<Frame>(bytes_of(&f)), Some(f));
        let a = FrameAck::resume(3, 42, Some(8));
        assert_eq!(bytes_of(&a).len(), 48);
        assert_eq!(decode_ack(bytes_of(&a), 3), Some(a));
        assert_eq!(decode_ack(bytes_of(&a), 4), None, "another stream's key");
        assert_eq!(decode_ack(&bytes_of(&a)[1..], 3), None, "short");
        assert_eq!(from_bytes::<UnitMotionEvent>(&[0u8; 199]), None);
    }

    #[test]
    fn the_gate_refuses_and_counts_bad_frames() {
        let mut gate = FrameGate::default();
        let key = "articulate/rig/frames/2";
        let good = frame(2, 0, &[1.0, 2.0]);
        assert_eq!(gate.admit(key, bytes_of(&good)), Ok(good));
        let json = br#"{"sequence":1,"capture_ns":5,"values":[0.5,1.5]}"#;
        let admitted = gate.admit(key, json).unwrap();
        assert_eq!(
            (admitted.stream_id(), admitted.sequence(), admitted.values()),
            (2, 1, &[0.5f32, 1.5][..])
        );
        let cases: Vec<(&str, Vec<u8>, Refusal)> = vec![
            (key, b"{not json".to_vec(), Refusal::Malformed),
            (
                key,
                br#"{"sequence":1,"capture_ns":5,"values":[1],"x":1}"#.to_vec(),
                Refusal::Malformed,
            ),
            (
                key,
                br#"{"sequence":1,"capture_ns":5,"values":[]}"#.to_vec(),
                Refusal::Count,
            ),
            // An f32 overflow does not parse (JSON has no NaN or infinity).
            (
                key,
                br#"{"sequence":1,"capture_ns":5,"values":[1e39,0]}"#.to_vec(),
                Refusal::Malformed,
            ),
            (key, bytes_of(&good)[..543].to_vec(), Refusal::Malformed),
            (
                key,
                bytes_of(&frame(2, 3, &[f32::NAN, 0.0])).to_vec(),
                Refusal::NonFinite,
            ),
            (
                key,
                bytes_of(&frame(2, 3, &[1.0, 2.0, 3.0])).to_vec(),
                Refusal::Width,
            ),
            (
                key,
                bytes_of(&frame(9, 3, &[1.0, 2.0])).to_vec(),
                Refusal::Stream,
            ),
            (
                "articulate/rig/frames/x",
                bytes_of(&good).to_vec(),
                Refusal::Malformed,
            ),
        ];
        let mut bad_schema = bytes_of(&good).to_vec();
        bad_schema[0] = 9;
        let mut bad_count = bytes_of(&good).to_vec();
        bad_count[24..28].copy_from_slice(&129u32.to_le_bytes());
        let mut all = cases;
        all.push((key, bad_schema, Refusal::Schema));
        all.push((key, bad_count, Refusal::Count));
        for (k, bytes, want) in &all {
            assert_eq!(gate.admit(k, bytes), Err(*want), "{k} {bytes:?}");
        }
        let total: u64 = gate.refused().values().sum();
        assert_eq!(total, all.len() as u64);
        assert_eq!(gate.refused()[&Refusal::Malformed], 5);
        // The stream's width still stands after every refusal.
        assert!(gate.admit(key, bytes_of(&frame(2, 4, &[3.0, 4.0]))).is_ok());
    }
}
