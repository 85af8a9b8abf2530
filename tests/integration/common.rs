use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use articulate::daemon::Stats;
use crossbeam_channel::Receiver;

/// Longest any single wait may take before the test fails (a guard, not a synchronisation).
pub const WATCHDOG: Duration = Duration::from_secs(120);

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// An isolated environment: temp dir, unique service names, a config file.
pub struct Env {
    pub dir: tempfile::TempDir,
    pub frames: String,
    pub config: PathBuf,
    pub stats: PathBuf,
}

impl Env {
    /// `daemon_extra` are more `[daemon]` keys; `extra` is TOML merged over the config.
    pub fn new(test: &str, daemon_extra: &str, extra: &str) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let base = format!("articulate-it/{test}/{}/{n}", std::process::id());
        let frames = format!("{base}/frames");
        let events = format!("{base}/events");
        let stats = dir.path().join("stats.json");
        let config = dir.path().join("config.toml");
        let own = format!(
            "[ipc]\nframes_service = \"{frames}\"\nevents_service = \"{events}\"\n\
             [daemon]\nstats_file = \"{}\"\nstats_interval_s = 3600.0\n{daemon_extra}\n",
            stats.display()
        );
        // `extra` may name sections of its own, [daemon] included: merge key by key.
        let mut table: toml::Table = toml::from_str(&own).unwrap();
        let over: toml::Table = toml::from_str(extra).unwrap();
        for (section, keys) in over {
            match (table.get_mut(&section), keys) {
                (Some(toml::Value::Table(t)), toml::Value::Table(k)) => t.extend(k),
                (_, v) => {
                    table.insert(section, v);
                }
            }
        }
        let text = toml::to_string(&table).unwrap();
        std::fs::write(&config, text).unwrap();
        Self {
            dir,
            frames,
            config,
            stats,
        }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// The daemon's final counters (written at shutdown).
    pub fn final_stats(&self) -> Stats {
        let s: Stats =
            serde_json::from_str(&std::fs::read_to_string(&self.stats).unwrap()).unwrap();
        assert!(s.final_record, "stats file is not the final record");
        s
    }
}

/// A child process whose stderr (and optionally stdout) lines arrive on channels.
pub struct Proc {
    pub child: Child,
    pub stderr: Receiver<String>,
    pub stdout: Option<Receiver<String>>,
    pub stderr_seen: Vec<String>,
}

fn lines(r: impl std::io::Read + Send + 'static) -> Receiver<String> {
    let (tx, rx) = crossbeam_channel::unbounded();
    std::thread::spawn(move || {
        for line in BufReader::new(r).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_articulate")
}

impl Proc {
    pub fn spawn(args: &[&str], capture_stdout: bool) -> Self {
        Self::spawn_env(args, capture_stdout, &[])
    }

    /// [`Proc::spawn`] with more environment variables.
    pub fn spawn_env(args: &[&str], capture_stdout: bool, env: &[(&str, &str)]) -> Self {
        let stdout = if capture_stdout {
            Stdio::piped()
        } else {
            Stdio::null()
        };
        Self::spawn_io(args, stdout, env)
    }

    /// [`Proc::spawn`] with standard output to `stdout` (e.g. a pipe of the test's own).
    pub fn spawn_io(args: &[&str], stdout: Stdio, env: &[(&str, &str)]) -> Self {
        let mut child = Command::new(bin())
            .args(args)
            .env("ARTICULATE_LOG", "info")
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = lines(child.stderr.take().unwrap());
        let stdout = child.stdout.take().map(lines);
        Self {
            child,
            stderr,
            stdout,
            stderr_seen: Vec::new(),
        }
    }

    pub fn daemon(env: &Env) -> Self {
        Self::daemon_env(env, &[])
    }

    /// [`Proc::daemon`] with more environment variables.
    pub fn daemon_env(env: &Env, vars: &[(&str, &str)]) -> Self {
        let args = ["daemon", "--config", env.config.to_str().unwrap()];
        let mut p = Self::spawn_env(&args, false, vars);
        p.wait_stderr("daemon ready");
        p
    }

    /// `articulate listen --json` with stdout captured, once it is subscribed.
    pub fn listen(env: &Env) -> Self {
        let mut p = Self::spawn(
            &["listen", "--json", "--config", env.config.to_str().unwrap()],
            true,
        );
        p.wait_stderr("listening on");
        p
    }

    /// `articulate replay CSV --config <env> ARGS...` with stdout captured.
    pub fn replay(env: &Env, csv: &std::path::Path, args: &[&str]) -> Self {
        let mut all = vec![
            "replay",
            csv.to_str().unwrap(),
            "--config",
            env.config.to_str().unwrap(),
        ];
        all.extend_from_slice(args);
        Self::spawn(&all, true)
    }

    /// Blocks until a stderr line contains `pat` (the readiness event); panics on EOF/watchdog.
    pub fn wait_stderr(&mut self, pat: &str) -> String {
        let deadline = Instant::now() + WATCHDOG;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.stderr.recv_timeout(left) {
                Ok(line) => {
                    self.stderr_seen.push(line.clone());
                    if line.contains(pat) {
                        return line;
                    }
                }
                Err(e) => panic!(
                    "waiting for {pat:?} on stderr: {e}; seen:\n{}",
                    self.stderr_seen.join("\n")
                ),
            }
        }
    }

    pub fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill(2) on our own child.
        let rc = unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        assert_eq!(rc, 0, "kill({}, {sig})", self.child.id());
    }

    /// SIGTERM, then asserts a clean exit (stderr shown if not).
    pub fn terminate(&mut self) {
        self.signal(libc::SIGTERM);
        let status = self.wait_exit();
        assert!(
            status.success(),
            "{status}: {}",
            self.stderr_seen.join("\n")
        );
    }

    /// Terminates a `listen --json` and parses every event it printed.
    pub fn listened_events(&mut self) -> Vec<articulate::online::EventRecord> {
        self.terminate();
        self.stdout_lines()
            .iter()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    }

    /// [`Proc::listened_events`] without the bout events: the keyword occurrences.
    pub fn listened_occurrences(&mut self) -> Vec<articulate::online::EventRecord> {
        let mut events = self.listened_events();
        events.retain(|e| e.kind == articulate::chunk::EventKind::Occurrence);
        events
    }

    /// Waits for exit under the watchdog, collecting the rest of stderr.
    pub fn wait_exit(&mut self) -> ExitStatus {
        let deadline = Instant::now() + WATCHDOG;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                // The reader thread ends at EOF; collect what is left.
                while let Ok(line) = self.stderr.recv_timeout(Duration::from_secs(10)) {
                    self.stderr_seen.push(line);
                }
                return status;
            }
            match self.stderr.recv_timeout(Duration::from_millis(100)) {
                Ok(line) => self.stderr_seen.push(line),
                Err(_) if Instant::now() > deadline => {
                    let _ = self.child.kill();
                    panic!(
                        "process did not exit; stderr:\n{}",
                        self.stderr_seen.join("\n")
                    );
                }
                Err(_) => {}
            }
        }
    }

    /// Every stdout line until EOF (under the watchdog).
    pub fn stdout_lines(&mut self) -> Vec<String> {
        let rx = self.stdout.as_ref().expect("stdout captured");
        let mut out = Vec::new();
        let deadline = Instant::now() + WATCHDOG;
        loop {
            match rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
                Ok(l) => out.push(l),
                Err(crossbeam_channel::RecvTimeoutError::Disconnected) => return out,
                Err(e) => panic!("stdout: {e}"),
            }
        }
    }

    pub fn stderr_count(&self, pat: &str) -> usize {
        self.stderr_seen.iter().filter(|l| l.contains(pat)).count()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        // A failing test must not leave processes behind.
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Writes a seeded synthetic recording as CSV; returns its path and frame count.
pub fn synthetic_csv(env: &Env, spec: &articulate::synth::SynthSpec) -> (PathBuf, usize) {
    let s = articulate::synth::Synthetic::generate(spec);
    (write_csv(env, "rec.csv", &s), s.recording.n_frames())
}

/// Writes a generated recording as CSV `name` in the test's directory; returns its path.
pub fn write_csv(env: &Env, name: &str, s: &articulate::synth::Synthetic) -> PathBuf {
    let path = env.path(name);
    let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    s.write_csv(&mut f).unwrap();
    path
}

/// Writes `text` to `name` in `dir`; returns its path.
pub fn write_file(dir: &std::path::Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Writes rows `rows` of the recording as a CSV of its own (header kept).
pub fn csv_part(
    env: &Env,
    synth: &articulate::synth::Synthetic,
    name: &str,
    rows: std::ops::Range<usize>,
) -> PathBuf {
    let mut all = Vec::new();
    synth.write_csv(&mut all).unwrap();
    let text = String::from_utf8(all).unwrap();
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    for l in lines.skip(rows.start).take(rows.len()) {
        out.push_str(l);
        out.push('\n');
    }
    let path = env.path(name);
    std::fs::write(&path, out).unwrap();
    path
}

/// Parses `sent N frames` from a replay's stdout.
pub fn sent_frames(lines: &[String]) -> u64 {
    let line = lines
        .iter()
        .find(|l| l.starts_with("sent "))
        .unwrap_or_else(|| panic!("no 'sent' line in {lines:?}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// The frames a replay's publisher could not deliver, from its stdout: the last
/// ", undelivered N" (the final line's, or the "sent" line's when it ended before that).
pub fn replay_undelivered(lines: &[String]) -> u64 {
    let text = lines.join("\n");
    let word = ", undelivered ";
    let at = text
        .rfind(word)
        .unwrap_or_else(|| panic!("no {word:?} in {text}"))
        + word.len();
    text[at..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no number after {word:?} in {text}"))
}

/// True if an iceoryx2 node of process `pid` still exists (alive or dead).
pub fn node_of_pid_exists(pid: u32) -> bool {
    use iceoryx2::node::{NodeState, NodeView};
    use iceoryx2::prelude::*;
    let mut found = false;
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        let details = match &state {
            NodeState::Alive(v) => v.details().clone(),
            NodeState::Dead(v) => v.details().clone(),
            _ => None,
        };
        if let Some(d) = details
            && d.process_id().value() as u32 == pid
        {
            found = true;
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    })
    .unwrap();
    found
}

/// Runs `articulate ARGS` to its end and returns what it printed and its exit status.
pub fn articulate(args: &[&str]) -> std::process::Output {
    Command::new(bin()).args(args).output().unwrap()
}

/// How long a command given hostile input may run before it is killed and the test fails (a
/// guard against hangs, not a timing assertion: every such command should end at once).
pub const HOSTILE_GUARD: Duration = Duration::from_secs(60);

/// Runs `articulate ARGS` to its end, killing it if it runs past [`HOSTILE_GUARD`] (the test
/// then fails naming the command).
pub fn articulate_guarded(args: &[&str]) -> std::process::Output {
    let child = Command::new(bin())
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let (tx, rx) = crossbeam_channel::bounded(1);
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(HOSTILE_GUARD) {
        Ok(out) => out.unwrap(),
        Err(_) => {
            // SAFETY: kill(2) on our own child, not yet reaped (its waiter still blocks).
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
            let _ = rx.recv();
            panic!("articulate {args:?} ran past {HOSTILE_GUARD:?}");
        }
    }
}

/// Whether `out` is the project's answer to bad input: exit code 2 and exactly one stderr
/// line, `error: ...`, containing `says`; if not, what it was instead.
pub fn one_line_error(out: &std::process::Output, says: &str) -> Result<(), String> {
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = stderr.lines().collect();
    if out.status.code() == Some(2)
        && lines.len() == 1
        && lines[0].starts_with("error: ")
        && lines[0].contains(says)
    {
        Ok(())
    } else {
        Err(format!(
            "expected exit 2 and one line `error: ...{says}...`, got {} and:\n{stderr}",
            out.status
        ))
    }
}

/// Asserts [`one_line_error`].
#[track_caller]
pub fn assert_one_line_error(out: &std::process::Output, says: &str, what: &str) {
    if let Err(e) = one_line_error(out, says) {
        panic!("{what}: {e}");
    }
}

/// Whether `out` ended either successfully or with one line `error: ...` and exit code 2 (no
/// panic, abort or multi-line report).
pub fn ok_or_one_line_error(out: &std::process::Output) -> Result<(), String> {
    if out.status.success() {
        Ok(())
    } else {
        one_line_error(out, "")
    }
}

/// Panics listing `failures` (one per case, each naming it), if there are any.
#[track_caller]
pub fn assert_no_failures(failures: &[String]) {
    assert!(
        failures.is_empty(),
        "{} case(s) failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// Frames of a stream the daemon received once. A reliable capture sends a frame again in two
/// cases, and the daemon counts each copy as received: a probe after a second of silent acks
/// (the copy is rejected as a duplicate), and the frames after one lost in flight on a loaded
/// machine (rejected as a gap, then sent again from the missing one).
pub fn received_once(s: &articulate::daemon::StreamStats) -> u64 {
    let refused = |reason: &str| s.rejected.get(reason).copied().unwrap_or(0);
    s.received - refused("duplicate") - refused("gap")
}
