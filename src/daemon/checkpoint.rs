//! Checkpoints (`daemon.state_dir`): one JSON file per stream, written atomically (a temporary
//! file renamed over the old one), read back when the stream's first frame arrives.

use std::path::PathBuf;
use std::time::Duration;

use serde::Serialize;

/// Version of the checkpoint file layout.
const CHECKPOINT_SCHEMA: u32 = 1;

/// One stream's checkpoint file, `<state_dir>/stream-<id>.json`.
#[derive(Debug, Serialize, serde::Deserialize)]
pub(super) struct Checkpoint {
    schema: u32,
    stream: u32,
    /// The next event's sequence number.
    pub(super) next_event: u64,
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
}

impl Checkpoints {
    pub(super) fn path(&self, id: u32) -> Option<PathBuf> {
        self.dir
            .as_ref()
            .map(|d| d.join(format!("stream-{id}.json")))
    }

    /// The stream's checkpoint, if there is one that parses. One that does not is renamed
    /// `*.rejected` (kept for inspection, never overwritten by the new life) with a warning.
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
        match serde_json::from_str::<Checkpoint>(&text) {
            Ok(cp) if cp.schema == CHECKPOINT_SCHEMA && cp.stream == id => Some(cp),
            Ok(cp) => {
                self.reject(id, &format!("schema {} of stream {}", cp.schema, cp.stream));
                None
            }
            Err(e) => {
                self.reject(id, &e.to_string());
                None
            }
        }
    }

    pub(super) fn reject(&self, id: u32, why: &str) {
        let Some(path) = self.path(id) else { return };
        let to = path.with_extension("json.rejected");
        tracing::warn!(
            stream = id,
            "checkpoint {} unusable ({why}); starting the stream afresh, the file is kept as {}",
            path.display(),
            to.display()
        );
        if let Err(e) = std::fs::rename(&path, &to) {
            tracing::error!(stream = id, "cannot rename {}: {e}", path.display());
        }
    }

    /// Writes the stream's checkpoint atomically (a temporary file renamed over the old one).
    pub(super) fn write(
        &self,
        id: u32,
        next_event: u64,
        stage: serde_json::Value,
    ) -> std::io::Result<()> {
        let Some(path) = self.path(id) else {
            return Ok(());
        };
        let cp = Checkpoint {
            schema: CHECKPOINT_SCHEMA,
            stream: id,
            next_event,
            written_unix_ms: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_millis() as u64),
            stage,
        };
        let tmp = path.with_extension("json.tmp");
        let bytes = serde_json::to_vec(&cp).map_err(std::io::Error::other)?;
        std::fs::write(&tmp, bytes)?;
        std::fs::rename(&tmp, &path)
    }
}
