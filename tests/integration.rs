//! Integration tests: the real `articulate` binary (over real iceoryx2 shared memory for the
//! daemon). One test binary; one module per command or concern.
//!
//! Daemon tests give each test its own service names (test name + pid + counter) and temp dir,
//! so tests run in parallel; processes are synchronised on readiness (log lines, exits), never
//! on sleeps; a watchdog only turns a hang into a failure.

/// `articulate bench --quick --json` end to end.
#[path = "integration/bench_cli.rs"]
mod bench_cli;
/// `articulate bridge` over zenoh on loopback: frames and events across two bridges, a
/// bridge killed and restarted, bad input refused.
#[path = "integration/bridge.rs"]
mod bridge;
/// `daemon.state_dir`: checkpoints written and continued from.
#[path = "integration/checkpoint.rs"]
mod checkpoint;
/// `articulate chunk` on small files.
#[path = "integration/chunk_cli.rs"]
mod chunk_cli;
/// `replay` and `listen` into a pipe whose reader has gone: a quiet end, no panic.
#[path = "integration/closed_stdout.rs"]
mod closed_stdout;
/// Process harness: spawning, readiness, signals, stats.
#[path = "integration/common.rs"]
mod common;
/// `articulate eval`, and `segment --model/--report` feeding it.
#[path = "integration/eval_cli.rs"]
mod eval_cli;
/// Exactly-once events across a SIGKILL of the daemon or of the capture.
#[path = "integration/exactly_once.rs"]
mod exactly_once;
/// Faults contained: corrupted checkpoints, a panicking stream, a second daemon, idle streams
/// released, capture times running backwards.
#[path = "integration/faults.rs"]
mod faults;
/// A seeded property-based fuzz harness per parser (CSV, BVH, ASF, AMC, config).
#[path = "integration/fuzz.rs"]
mod fuzz;
/// Hostile input for every reader and numeric option: one-line errors, exit 2, no hang.
#[path = "integration/hostile.rs"]
mod hostile;
/// Frames in: validation, counters, every frame received, publisher faults, shutdown.
#[path = "integration/ingest.rs"]
mod ingest;
/// Three processes end to end: planted unit motions found; subscriber faults.
#[path = "integration/pipeline.rs"]
mod pipeline;
/// The Python client's pytest suite against the real daemon (clients/python/ci.sh).
#[path = "integration/python_client.rs"]
mod python_client;
/// Motion-capture readers (BVH, ASF/AMC, CSV selection), rotation features and `convert`.
#[path = "integration/readers.rs"]
mod readers;
/// The batch sampler end to end: reference chains against the peer's settings and `segment`.
#[path = "integration/sampler.rs"]
mod sampler;
