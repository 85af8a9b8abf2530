//! `articulate layout [--config F]`: the IPC contract as JSON, for clients in other languages.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use articulate::chunk::EventKind;
use articulate::config::Config;
use articulate::ipc::payload::{
    ACK_FAILED, ACK_SCHEMA_VERSION, FRAME_CHECKPOINT, FRAME_GAP, FRAME_RELIABLE, layouts,
};
use articulate::ipc::ports::{self, ACKS_QOS, EVENTS_QOS, FRAMES_QOS, WAKE_QOS};
use articulate::ipc::{
    ACK_NONE, ACK_PROGRESS, ACK_RESUME, EVENT_SCHEMA_VERSION, MAX_LETTERS, MAX_VALUES,
    SCHEMA_VERSION,
};
use serde_json::json;

/// Prints the payload layouts (type names, sizes, alignments, field offsets), the flag and
/// ack constants, and the services' names and QoS, as one JSON object: what a peer in another
/// language must match (the Python client's tests compare themselves with it).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Configuration file (for the `[ipc]` service names).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let ipc = &config.ipc;
    let contract = json!({
        "schema_version": SCHEMA_VERSION,
        "event_schema_version": EVENT_SCHEMA_VERSION,
        "ack_schema_version": ACK_SCHEMA_VERSION,
        "event_kinds": [EventKind::Occurrence, EventKind::BoutStarted, EventKind::BoutEnded],
        "max_values": MAX_VALUES,
        "max_letters": MAX_LETTERS,
        "frame_flags": {"reliable": FRAME_RELIABLE, "checkpoint": FRAME_CHECKPOINT, "gap": FRAME_GAP},
        "ack_kinds": {"progress": ACK_PROGRESS, "resume": ACK_RESUME, "failed": ACK_FAILED},
        "ack_none": ACK_NONE,
        "payloads": layouts(),
        "services": {
            "frames": {"name": ipc.frames_service, "payload": "Frame", "qos": FRAMES_QOS},
            "events": {"name": ipc.events_service, "payload": "UnitMotionEvent", "qos": EVENTS_QOS},
            "acks": {
                "name": ports::acks_service_name(&ipc.frames_service),
                "payload": "FrameAck",
                "qos": ACKS_QOS,
            },
            "wake": WAKE_QOS,
        },
    });
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", serde_json::to_string_pretty(&contract)?)?;
    Ok(ExitCode::SUCCESS)
}
