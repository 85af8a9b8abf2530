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
    // Watchdog only as a failure guard: the quick run takes 1-2 minutes; a hang must fail the
    // suite instead of stalling it.
    let out = match rx.recv_timeout(std::time::Duration::from_secs(600)) {
        Ok(out) => out.unwrap(),
        Err(_) => {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
            panic!("articulate bench --quick did not finish within 600 s");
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
    // Both emission families ran the event phase, found unit motions and cost CPU.
    let emissions = v["emissions"].as_array().expect("emissions is a list");
    let names: Vec<&str> = emissions
        .iter()
        .map(|e| e["emission"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["gaussian", "ar"], "{v:#}");
    for e in emissions {
        for metric in ["event_ms", "event_daemon_ms"] {
            positive(e, &format!("{metric}.n"));
            positive(e, &format!("{metric}.p99"));
        }
        for field in ["daemon_cpu_s", "stream_s", "cores_per_stream"] {
            positive(e, field);
        }
    }
    assert_eq!(v["quick"], Value::Bool(true));
    bridge_phase_reports_every_figure(&v["bridge"]);
}

/// The bridge phase (`cargo test` builds the feature): counts, not times.
fn bridge_phase_reports_every_figure(b: &Value) {
    for metric in ["frame_straight_us", "frame_bridged_us", "event_hop_us"] {
        for field in ["n", "p50", "p99", "p999", "max"] {
            positive(b, &format!("{metric}.{field}"));
        }
    }
    // Every event reached both subscribers of the bench, and each is in the hop's sample.
    positive(b, "events_iceoryx2");
    assert_eq!(b["events_zenoh"], b["events_iceoryx2"], "{b:#}");
    assert_eq!(b["events_matched"], b["events_iceoryx2"], "{b:#}");
    assert_eq!(b["event_hop_us"]["n"], b["events_matched"], "{b:#}");
    // The bundled recording at 10x through both bridges: nothing lost, every frame processed.
    let runs = b["lossless"].as_array().expect("lossless is a list");
    assert_eq!(runs.len(), 1, "{b:#}");
    for r in runs {
        let n = &r["frames"];
        assert_eq!(n, 4800, "{r:#}");
        for field in [
            "sent",
            "acknowledged",
            "daemon_accepted",
            "daemon_processed",
        ] {
            assert_eq!(&r[field], n, "{field}: {r:#}");
        }
        for field in ["lost", "daemon_lost", "daemon_dropped"] {
            assert_eq!(r[field], 0, "{field}: {r:#}");
        }
    }
    let passes = b["throughput"].as_array().expect("throughput is a list");
    assert_eq!(passes.len(), 2, "{b:#}");
    for p in passes {
        positive(p, "frames_per_s");
    }
    positive(b, "throughput_ratio");
}
