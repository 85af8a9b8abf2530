//! The iceoryx2 side of the daemon (docs/architecture.md, docs/ipc.md).
//!
//! - [`payload`]: the shared-memory types [`Frame`] and [`UnitMotionEvent`] (public, so other
//!   programs publish frames and subscribe to events with a few lines; see `examples/`).
//! - [`ingest`]: the ingest thread, woken by iceoryx2 (WaitSet), validating frames into
//!   per-stream bounded rings.
//! - [`publish`]: events from a channel to iceoryx2 subscribers and an optional JSON Lines sink.
//! - [`ports`]: opening the services with the QoS both sides agree on, for library users.
//! - [`capture`]: the capture side of the exactly-once protocol: a frames publisher that
//!   numbers, buffers and re-sends frames on the daemon's acknowledgements.
//! - [`wire`]: the payloads as bytes and JSON off shared memory, checked on the way in (the
//!   cross-host bridge).
//! - [`ros2`]: events as CDR-encoded ROS 2 messages (`articulate_msgs/msg/KeywordEvent`), for
//!   the bridge's ROS 2 route.

pub mod capture;
pub mod ingest;
pub mod payload;
pub mod ports;
pub mod publish;
pub mod ros2;
pub mod wire;

pub use payload::{
    ACK_NONE, ACK_PROGRESS, ACK_RESUME, EVENT_SCHEMA_VERSION, FRAME_CHECKPOINT, FRAME_GAP,
    FRAME_RELIABLE, Frame, FrameAck, MAX_LETTERS, MAX_VALUES, SCHEMA_VERSION, UnitMotionEvent,
};

/// Errors of the IPC layer.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A frame with no values or more than the payload holds.
    #[error("a frame holds 1 to {capacity} values, got {found}")]
    TooManyValues {
        /// Given.
        found: usize,
        /// [`MAX_VALUES`].
        capacity: usize,
    },
    /// An event with no letters or more than the payload holds.
    #[error("an event holds 1 to {capacity} letters, got {found}")]
    TooManyLetters {
        /// Given.
        found: usize,
        /// [`MAX_LETTERS`].
        capacity: usize,
    },
    /// An event whose frame span is empty or reversed.
    #[error("an event's frame span [{start}, {end}) is empty")]
    EmptySpan {
        /// Start frame.
        start: u64,
        /// End frame (exclusive).
        end: u64,
    },
    /// A payload written with another schema version.
    #[error("payload schema version {found}, expected {expected}")]
    SchemaVersion {
        /// The payload's version ([`SCHEMA_VERSION`], [`EVENT_SCHEMA_VERSION`]).
        expected: u32,
        /// Found in the payload.
        found: u32,
    },
    /// An event of a kind this build does not know.
    #[error("event kind {found} is unknown (0 occurrence, 1 bout started, 2 bout ended)")]
    EventKind {
        /// The payload's kind code.
        found: u32,
    },
    /// No subscriber took a frame in time.
    #[error("no daemon took frame {sequence} within {seconds} s")]
    NotDelivered {
        /// The frame's sequence number.
        sequence: u64,
        /// How long it was offered.
        seconds: f64,
    },
    /// An iceoryx2 call failed.
    #[error("iceoryx2: cannot {what}: {message}")]
    Iceoryx {
        /// What was being done ("open service articulate/frames").
        what: String,
        /// iceoryx2's error, printed.
        message: String,
    },
    /// Another daemon serves a service this one was to serve.
    #[error(
        "another daemon is serving {service:?} ({holder}; lock file {path}): stop it, or give \
         this one other [ipc] service names"
    )]
    ServiceTaken {
        /// The service name.
        service: String,
        /// Who holds it: pid and command line.
        holder: String,
        /// The lock file.
        path: String,
    },
    /// The daemon's lock file could not be made or locked.
    #[error("cannot lock {path}: {source}")]
    Lock {
        /// The lock file or its directory.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Writing the JSON Lines sink failed.
    #[error("cannot write events to {path}: {source}")]
    Sink {
        /// The sink ("-" for standard output).
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
}

impl IpcError {
    /// Wraps an iceoryx2 error with what was being done.
    pub fn iceoryx(what: impl Into<String>, e: impl std::fmt::Debug) -> Self {
        Self::Iceoryx {
            what: what.into(),
            message: format!("{e:?}"),
        }
    }
}

/// Nanoseconds of CLOCK_MONOTONIC (the capture clock of `replay` and the daemon's publish time).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes a timespec we own; CLOCK_MONOTONIC is always available on
    // Linux, and the return value is checked.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0);
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}
