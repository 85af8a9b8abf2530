//! The Python client (`clients/python`) against the real daemon, as part of `cargo test`:
//! `clients/python/ci.sh` makes its venv under `target/` (once; pinned requirements from
//! PyPI) and runs its pytest suite, which starts this build's `articulate` as real processes
//! (layout against `articulate layout`, a Python capture and subscribers against the Rust
//! `replay` + `listen` path, bad frames counted as from Rust, and the bridge's ROS 2 route:
//! `bridge --ros2` over a Python zenoh session, decoded by rosbags against the .msg file).

use std::process::{Command, Stdio};
use std::time::Duration;

/// Longest the venv's set-up and the suite may take before the test fails (a guard against a
/// hang, not a timing assertion: a fresh venv downloads its packages once).
const GUARD: Duration = Duration::from_secs(900);

#[test]
fn python_client_suite_passes_against_the_daemon() {
    if std::env::var_os("ARTICULATE_SKIP_PYTHON").is_some() {
        eprintln!("ARTICULATE_SKIP_PYTHON is set: the Python client's suite is not run");
        return;
    }
    let root = env!("CARGO_MANIFEST_DIR");
    let script = format!("{root}/clients/python/ci.sh");
    let child = Command::new("bash")
        .arg(&script)
        .arg("-q")
        .env("ARTICULATE_BIN", crate::common::bin())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {script}: {e}"));
    let pid = child.id();
    let (tx, rx) = crossbeam_channel::bounded(1);
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    let out = match rx.recv_timeout(GUARD) {
        Ok(out) => out.unwrap(),
        Err(_) => {
            // SAFETY: kill(2) on our own child, not yet reaped (its waiter still blocks).
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
            panic!("{script} ran past {GUARD:?}");
        }
    };
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stdout}{stderr}");
    assert!(
        out.status.success(),
        "{script} failed ({}); it needs python3 with venv, and PyPI for a fresh venv \
         (ARTICULATE_SKIP_PYTHON=1 skips it):\n{stdout}\n{stderr}",
        out.status
    );
    // pytest's summary: every test ran, none failed or was skipped.
    let summary = stdout.lines().last().unwrap_or_default();
    assert!(
        summary.contains(" passed") && !summary.contains("failed") && !summary.contains("skipped"),
        "unexpected pytest summary: {summary}"
    );
}
