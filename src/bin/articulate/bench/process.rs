//! The bench's processes: a daemon child it starts, signals and reaps, and the hidden
//! `--helper-publish` child that stamps frames for the IPC reference phase.

use super::*;

pub(super) fn sigterm(pid: u32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGTERM);
    }
}

/// A daemon child process with its own services, config and stats file.
pub(super) struct Daemon {
    pub(super) child: Child,
    pub(super) dir: PathBuf,
    pub(super) stats: PathBuf,
    /// Its services (the bridge phase names them to its bridges).
    #[cfg_attr(not(feature = "bridge"), allow(dead_code))]
    pub(super) frames: String,
    pub(super) events: String,
}

impl Daemon {
    /// Starts `articulate daemon` with `config` (services, stats file set here); returns once
    /// its frames subscriber and listener exist.
    pub(super) fn start(
        node: &Node<Svc>,
        phase: &str,
        mut config: Config,
    ) -> anyhow::Result<(Self, FramePublisher)> {
        let pid = std::process::id();
        let base = format!("articulate-bench-{pid}-{phase}");
        let dir = std::env::temp_dir().join(&base);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let stats = dir.join("stats.json");
        config.ipc.frames_service = format!("{base}/frames");
        config.ipc.events_service = format!("{base}/events");
        config.daemon.stats_file = Some(stats.clone());
        let path = dir.join("config.toml");
        std::fs::write(&path, toml::to_string(&config)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let publisher = FramePublisher::new(node, &config.ipc.frames_service)?;
        let child = Command::new(std::env::current_exe()?)
            .arg("daemon")
            .arg("--config")
            .arg(&path)
            .env(
                "ARTICULATE_LOG",
                std::env::var("ARTICULATE_LOG").unwrap_or_else(|_| "warn".into()),
            )
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .context("cannot start the daemon")?;
        let mut d = Self {
            child,
            dir,
            stats,
            frames: config.ipc.frames_service,
            events: config.ipc.events_service,
        };
        let waited = Instant::now();
        while publisher.n_subscribers() == 0 {
            if d.child.try_wait()?.is_some() || waited.elapsed() > Duration::from_secs(30) {
                bail!("the {phase} daemon did not come up");
            }
            if node.wait(Duration::from_millis(2)).is_err() {
                bail!("interrupted");
            }
        }
        Ok((d, publisher))
    }

    pub(super) fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The latest counters (None before the first stats interval).
    pub(super) fn stats(&self) -> Option<Stats> {
        let text = std::fs::read_to_string(&self.stats).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// SIGTERM, wait, and the final counters.
    pub(super) fn stop(mut self) -> anyhow::Result<Stats> {
        sigterm(self.child.id());
        let status = self.child.wait()?;
        if !status.success() {
            bail!("the daemon exited with {status}");
        }
        let stats = self.stats().context("the daemon wrote no final stats")?;
        if !stats.final_record {
            bail!("the daemon's stats file is not its final record");
        }
        let _ = std::fs::remove_dir_all(&self.dir);
        Ok(stats)
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            sigterm(self.child.id());
            let _ = self.child.wait();
        }
    }
}

/// The hidden helper: publishes stamped frames at a rate (the `ipc_one_way_us` sender).
pub(super) fn helper_publish(service: &str, count: u64, rate_hz: f64) -> anyhow::Result<ExitCode> {
    let node = ports::node(&format!("articulate-bench-helper-{}", std::process::id()))?;
    let publisher = FramePublisher::new(&node, service)?;
    let waited = Instant::now();
    while publisher.n_subscribers() == 0 {
        if waited.elapsed() > Duration::from_secs(30)
            || node.wait(Duration::from_millis(2)).is_err()
        {
            bail!("no subscriber on {service}");
        }
    }
    let values = [0.5f32; 16];
    let start = Instant::now();
    for seq in 0..count {
        let due = Duration::from_secs_f64(seq as f64 / rate_hz);
        let now = start.elapsed();
        if due > now && node.wait(due - now).is_err() {
            break;
        }
        let frame = Frame::new(0, seq, monotonic_ns(), &values)?;
        if !publisher.send_delivered(&node, &frame, Duration::from_secs(10))? {
            break;
        }
    }
    Ok(ExitCode::SUCCESS)
}
