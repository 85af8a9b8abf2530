//! Checkpoints (`daemon.state_dir`): one JSON file per stream, written atomically and durably
//! (a temporary file, fsynced, renamed over the old one, the directory fsynced), read back when
//! the stream's first frame arrives. A file that cannot be used, or whose stream failed, is
//! quarantined: renamed `*.rejected`, with an ERROR.
//!
//! Each checkpoint records its resume point, the last frame pushed into the stage before it
//! was taken (`last_sequence`), and, once the checkpoint is durable, the same number goes to a
//! sidecar `stream-<id>.resume` (written the same way) that the ingest thread reads when the
//! stream is first seen ([`crate::ipc::ingest::read_resume_point`]). Schema-1 files (from
//! before resume points) still load, with none.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use serde::Serialize;

/// Version of the checkpoint file layout (2: `last_sequence` added).
const CHECKPOINT_SCHEMA: u32 = 2;
/// The oldest layout still read.
const OLDEST_CHECKPOINT_SCHEMA: u32 = 1;

/// The largest next event number a checkpoint may carry: 2^53, beyond which a JSON reader that
/// parses numbers as doubles (JavaScript, many others) can no longer tell consecutive event
/// numbers apart, and far beyond what a stream can publish (a thousand events a second for a
/// hundred thousand years). It also keeps the numbering far from wrapping at `u64::MAX`.
pub(super) const MAX_NEXT_EVENT: u64 = 1 << 53;

/// One stream's checkpoint file, `<state_dir>/stream-<id>.json`.
#[derive(Debug, Serialize, serde::Deserialize)]
pub(super) struct Checkpoint {
    schema: u32,
    stream: u32,
    /// The next event's sequence number.
    pub(super) next_event: u64,
    /// The last frame pushed into the stage before it was checkpointed (none in a schema-1
    /// file, or when no frame was pushed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) last_sequence: Option<u64>,
    /// Unix time of writing, ms.
    written_unix_ms: u64,
    /// What the stage saved.
    pub(super) stage: serde_json::Value,
}

/// Where and how often streams are checkpointed (`daemon.state_dir`, `checkpoint_interval_s`).
#[derive(Debug, Clone)]
pub(super) struct Checkpoints {
    pub(super) dir: Option<PathBuf>,
    pub(super) interval: Duration,
    /// Files quarantined so far (the daemon's counter).
    pub(super) rejected: Arc<AtomicU64>,
}

impl Checkpoint {
    /// Checks the envelope: this layout, this stream, an event number with room to grow
    /// (at most [`MAX_NEXT_EVENT`]). The stage's state is checked by the stage's factory.
    fn check(&self, id: u32) -> Result<(), String> {
        if !(OLDEST_CHECKPOINT_SCHEMA..=CHECKPOINT_SCHEMA).contains(&self.schema) {
            return Err(format!(
                "schema {}, this daemon reads {OLDEST_CHECKPOINT_SCHEMA} to {CHECKPOINT_SCHEMA}",
                self.schema
            ));
        }
        if self.stream != id {
            return Err(format!("it is stream {}'s", self.stream));
        }
        if self.next_event > MAX_NEXT_EVENT {
            return Err(format!(
                "next_event = {} (at most {MAX_NEXT_EVENT})",
                self.next_event
            ));
        }
        Ok(())
    }
}

impl Checkpoints {
    pub(super) fn path(&self, id: u32) -> Option<PathBuf> {
        self.dir
            .as_ref()
            .map(|d| d.join(format!("stream-{id}.json")))
    }

    /// The stream's checkpoint, if there is one that parses and whose envelope is sound
    /// ([`Checkpoint::check`]). One that is not is quarantined ([`Checkpoints::reject`]).
    pub(super) fn load(&self, id: u32) -> Option<Checkpoint> {
        let path = self.path(id)?;
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(e) => {
                tracing::warn!(
                    stream = id,
                    "cannot read {}: {e}; starting afresh",
                    path.display()
                );
                return None;
            }
        };
        match serde_json::from_str::<Checkpoint>(&text)
            .map_err(|e| e.to_string())
            .and_then(|cp| cp.check(id).map(|()| cp))
        {
            Ok(cp) => Some(cp),
            Err(why) => {
                self.reject(id, &why, "starting the stream afresh");
                None
            }
        }
    }

    /// Quarantines the stream's checkpoint: renames it `*.rejected` (kept for inspection, never
    /// read or overwritten by the stream's next life) with an ERROR saying `why` and `what_next`,
    /// and counts it. Nothing happens without a file.
    pub(super) fn reject(&self, id: u32, why: &str, what_next: &str) {
        let Some(path) = self.path(id) else { return };
        if !path.exists() {
            return;
        }
        let to = path.with_extension("json.rejected");
        self.rejected.fetch_add(1, Ordering::Relaxed);
        tracing::error!(
            stream = id,
            "checkpoint {} rejected ({why}); {what_next}, the file is kept as {}",
            path.display(),
            to.display()
        );
        if let Err(e) = std::fs::rename(&path, &to) {
            tracing::error!(stream = id, "cannot rename {}: {e}", path.display());
        }
    }

    /// Writes the stream's checkpoint atomically and durably ([`write_durably`]), then its
    /// resume sidecar (`last_sequence`, if any) the same way: when this returns `Ok`, a daemon
    /// killed at any point after it continues from this checkpoint.
    pub(super) fn write(
        &self,
        id: u32,
        next_event: u64,
        last_sequence: Option<u64>,
        stage: serde_json::Value,
    ) -> std::io::Result<()> {
        let (Some(dir), Some(path)) = (&self.dir, self.path(id)) else {
            return Ok(());
        };
        let cp = Checkpoint {
            schema: CHECKPOINT_SCHEMA,
            stream: id,
            next_event,
            last_sequence,
            written_unix_ms: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_millis() as u64),
            stage,
        };
        let bytes = serde_json::to_vec(&cp).map_err(std::io::Error::other)?;
        write_durably(&path, &bytes)?;
        if let Some(seq) = last_sequence {
            let sidecar = crate::ipc::ingest::resume_path(dir, id);
            write_durably(&sidecar, format!("{seq}\n").as_bytes())?;
        }
        Ok(())
    }
}

/// Replaces `path` with `bytes` so that a crash at any point leaves either the old file or
/// the new one, and the new one survives a power loss once this returns: writes
/// `<path>.tmp`, fsyncs it, renames it over `path` and fsyncs the directory.
pub(super) fn write_durably(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(bytes)?;
    f.sync_all()?;
    drop(f);
    std::fs::rename(&tmp, path)?;
    sync_dir(path)
}

/// Fsyncs the directory holding `path` (so a rename in it is durable).
pub(super) fn sync_dir(path: &std::path::Path) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => std::path::Path::new("."),
    };
    std::fs::File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checkpoints(dir: &std::path::Path) -> Checkpoints {
        Checkpoints {
            dir: Some(dir.to_path_buf()),
            interval: Duration::from_secs(60),
            rejected: Arc::default(),
        }
    }

    /// Writes stream 4's checkpoint with `next_event`, then edits its JSON with `edit`.
    fn written(c: &Checkpoints, next_event: u64, edit: impl Fn(&mut serde_json::Value)) {
        c.write(4, next_event, Some(41), serde_json::json!({"any": "state"}))
            .unwrap();
        let path = c.path(4).unwrap();
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        edit(&mut v);
        std::fs::write(&path, v.to_string()).unwrap();
    }

    #[test]
    fn a_sound_checkpoint_loads_and_keeps_its_event_number() {
        let dir = tempfile::tempdir().unwrap();
        let c = checkpoints(dir.path());
        assert!(c.load(4).is_none(), "no file, no checkpoint");
        written(&c, MAX_NEXT_EVENT, |_| {});
        let cp = c.load(4).unwrap();
        assert_eq!(cp.next_event, MAX_NEXT_EVENT);
        assert_eq!(cp.stage["any"], "state");
        assert_eq!(c.rejected.load(Ordering::Relaxed), 0);
    }

    /// What the check says, the next event number written and an edit of the file's JSON.
    type Case = (&'static str, u64, fn(&mut serde_json::Value));

    #[test]
    fn an_unsound_envelope_is_quarantined_and_counted() {
        let cases: [Case; 5] = [
            // Event numbers that would wrap at u64::MAX, or come close.
            ("next_event = 18446744073709551615", u64::MAX, |_| {}),
            ("next_event = 9007199254740993", MAX_NEXT_EVENT + 1, |_| {}),
            ("it is stream 5's", 0, |v| v["stream"] = 5.into()),
            ("schema 7", 0, |v| v["schema"] = 7.into()),
            ("schema 0", 0, |v| v["schema"] = 0.into()),
        ];
        for (i, (why, next_event, edit)) in cases.into_iter().enumerate() {
            let dir = tempfile::tempdir().unwrap();
            let c = checkpoints(dir.path());
            written(&c, next_event, edit);
            let text = std::fs::read_to_string(c.path(4).unwrap()).unwrap();
            assert!(c.load(4).is_none(), "case {i}: {why}");
            assert!(!c.path(4).unwrap().exists(), "case {i}: moved away");
            let rejected = dir.path().join("stream-4.json.rejected");
            assert_eq!(std::fs::read_to_string(rejected).unwrap(), text);
            assert_eq!(c.rejected.load(Ordering::Relaxed), 1);
            // What the check said, so the ERROR names it.
            let cp: Checkpoint = serde_json::from_str(&text).unwrap();
            assert!(cp.check(4).unwrap_err().contains(why), "case {i}");
        }
    }

    #[test]
    fn a_checkpoint_carries_its_resume_point_and_a_durable_sidecar() {
        let dir = tempfile::tempdir().unwrap();
        let c = checkpoints(dir.path());
        c.write(4, 9, Some(1234), serde_json::json!({"s": 1}))
            .unwrap();
        let cp = c.load(4).unwrap();
        assert_eq!((cp.next_event, cp.last_sequence), (9, Some(1234)));
        assert_eq!(
            crate::ipc::ingest::read_resume_point(dir.path(), 4),
            Some(1234)
        );
        // No temporary file is left behind.
        let names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
        // A later checkpoint replaces both.
        c.write(4, 12, Some(2000), serde_json::json!({"s": 2}))
            .unwrap();
        assert_eq!(c.load(4).unwrap().stage["s"], 2);
        assert_eq!(
            crate::ipc::ingest::read_resume_point(dir.path(), 4),
            Some(2000)
        );
    }

    #[test]
    fn a_schema_1_checkpoint_still_loads_with_no_resume_point() {
        let dir = tempfile::tempdir().unwrap();
        let c = checkpoints(dir.path());
        written(&c, 3, |v| {
            v["schema"] = 1.into();
            v.as_object_mut().unwrap().remove("last_sequence");
        });
        let cp = c.load(4).unwrap();
        assert_eq!((cp.next_event, cp.last_sequence), (3, None));
    }
}
