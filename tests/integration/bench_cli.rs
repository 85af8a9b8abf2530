//! `articulate bench --quick --json` as a real process: every figure is reported and
//! positive. No timing assertions: the figures depend on the machine and its load.

use std::process::Command;

use serde_json::Value;

fn positive(v: &Value, path: &str) {
    let mut x = v;
    for key in path.split('.') {
        x = &x[key];
    }
    let f = x
        .as_f64()
        .unwrap_or_else(|| panic!("{path} missing or not a number in {v:#}"));
    assert!(f > 0.0, "{path} = {f}, expected > 0");
}

// The model is too slow unoptimized for the quick run's phases (events need the daemon to keep
// up with 8x real time): run with `cargo test --release` (as .ci/run does).
#[cfg_attr(
    debug_assertions,
    ignore = "needs an optimized build: cargo test --release"
)]
#[test]
fn quick_bench_reports_every_figure() {
    let child = Command::new(super::common::bin())
        .args(["bench", "--quick", "--json"])
        .env("ARTICULATE_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    // Watchdog only as a failure guard: the quick run takes ~30-60 s; a hang must fail the
    // suite instead of stalling it.
    let out = match rx.recv_timeout(std::time::Duration::from_secs(300)) {
        Ok(out) => out.unwrap(),
        Err(_) => {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
            panic!("articulate bench --quick did not finish within 300 s");
        }
    };
    assert!(
        out.status.success(),
        "bench failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    for metric in [
        "ipc_one_way_us",
        "ingest_us",
        "event_ms",
        "event_total_ms",
        "event_daemon_ms",
    ] {
        for field in ["n", "p50", "p99", "p999", "max"] {
            positive(&v, &format!("{metric}.{field}"));
        }
    }
    // The quick run's event phase: 2 streams of 4800 frames at 4x real time.
    assert_eq!(v["event_streams"], 2, "{v:#}");
    positive(&v, "event_stream_s");
    positive(&v, "event_rate_hz");
    // Every event received before the stop names a deciding frame this process sent.
    assert_eq!(v["event_unattributed"], 0, "{v:#}");
    positive(&v, "streams_sustained");
    positive(&v, "nproc");
    positive(&v, "rss.after_first_minute_kib");
    positive(&v, "rss.after_all_kib");
    let cells = v["sweep_ms"].as_array().expect("sweep_ms is a list");
    assert!(!cells.is_empty());
    for c in cells {
        for field in ["frames", "truncation", "dims", "ms"] {
            positive(c, field);
        }
    }
    assert_eq!(v["quick"], Value::Bool(true));
}
