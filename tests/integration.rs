//! Integration tests: the real `articulate` binary (over real iceoryx2 shared memory for the
//! daemon). One test binary; one module per command or concern.
//!
//! Daemon tests give each test its own service names (test name + pid + counter) and temp dir,
//! so tests run in parallel; processes are synchronised on readiness (log lines, exits), never
//! on sleeps; a watchdog only turns a hang into a failure.

/// `articulate bench --quick --json` end to end (issue 5).
#[path = "integration/bench_cli.rs"]
mod bench_cli;
// `daemon.state_dir`: checkpoints written and continued from (issue 4).
#[path = "integration/checkpoint.rs"]
mod checkpoint;
// `articulate chunk` on small files (issue 3).
#[path = "integration/chunk_cli.rs"]
mod chunk_cli;

// `articulate eval`, and `segment --model/--report` feeding it (issue 6).
/// Process harness: spawning, readiness, signals, stats.
#[path = "integration/common.rs"]
mod common;
#[path = "integration/eval_cli.rs"]
mod eval_cli;
/// Frames in: validation, counters, every frame received, publisher faults, shutdown.
#[path = "integration/ingest.rs"]
mod ingest;
/// Three processes end to end: planted unit motions found; subscriber faults.
#[path = "integration/pipeline.rs"]
mod pipeline;
