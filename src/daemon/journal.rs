//! What makes events exactly-once across a daemon kill (`daemon.journal`, docs/ipc.md
//! "Exactly once"): each stream's event journal and the daemon-wide record of what was
//! published.
//!
//! - [`Journal`], `stream-<id>.journal`: every event the stream's worker decides, one JSON line
//!   (the event format without publish time), fsynced before the event goes to the publisher.
//!   A torn last line (a kill mid-write) is dropped when the file is read. At each checkpoint
//!   the file is rewritten keeping only the entries a restart could still need.
//! - [`PublishedLog`], `published.log`: after each event it sent, the publisher thread appends
//!   `<stream> <number>` (a plain write: it survives a process kill, not a power loss);
//!   compacted to one line per stream past [`COMPACT_BYTES`] and at shutdown.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use super::checkpoint::write_durably;
use crate::ipc::UnitMotionEvent;
use crate::ipc::publish::Published;
use crate::online::EventRecord;

/// `published.log` is compacted when it grows past this many bytes.
pub(super) const COMPACT_BYTES: u64 = 1 << 20;

/// The highest event number published (or handed over) per stream.
pub(super) type Marks = Arc<Mutex<BTreeMap<u32, u64>>>;

/// The valid prefix of a line-oriented file: its complete lines that `parse` accepts, up to the
/// first that it does not (a torn tail), and the byte length of that prefix.
fn valid_lines<T>(text: &str, mut parse: impl FnMut(&str) -> Option<T>) -> (Vec<T>, usize) {
    let mut out = Vec::new();
    let mut len = 0;
    for line in text.split_inclusive('\n') {
        if !line.ends_with('\n') {
            break;
        }
        match parse(line.trim_end()) {
            Some(v) => out.push(v),
            None => break,
        }
        len += line.len();
    }
    (out, len)
}

/// One stream's event journal, `stream-<id>.journal`.
pub(super) struct Journal {
    path: PathBuf,
    file: std::fs::File,
    /// The entries in the file, by event number.
    entries: BTreeMap<u64, EventRecord>,
    line: Vec<u8>,
}

impl Journal {
    /// The journal of stream `id` in `dir`.
    pub(super) fn path(dir: &Path, id: u32) -> PathBuf {
        dir.join(format!("stream-{id}.journal"))
    }

    /// Opens (or creates) the journal of stream `id` in `dir` with the entries a previous life
    /// left; a torn last line is cut off.
    pub(super) fn open(dir: &Path, id: u32) -> std::io::Result<Self> {
        let path = Self::path(dir, id);
        let text = match std::fs::read(&path) {
            Ok(bytes) => String::from_utf8_lossy(&bytes).into_owned(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(e),
        };
        let (records, len) = valid_lines(&text, |l| {
            serde_json::from_str::<EventRecord>(l)
                .ok()
                .filter(|r| r.event.is_some())
        });
        if len < text.len() {
            tracing::warn!(
                stream = id,
                bytes = text.len() - len,
                "{}: a torn last entry is dropped",
                path.display()
            );
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        file.set_len(len as u64)?;
        let entries = records
            .into_iter()
            .map(|r| (r.event.unwrap_or_default(), r))
            .collect();
        Ok(Self {
            path,
            file,
            entries,
            line: Vec::new(),
        })
    }

    /// The entries, by event number.
    pub(super) fn entries(&self) -> &BTreeMap<u64, EventRecord> {
        &self.entries
    }

    /// Appends `events` and syncs the file's data: once this returns they survive a crash.
    pub(super) fn append(&mut self, events: &[UnitMotionEvent]) -> std::io::Result<()> {
        if events.is_empty() {
            return Ok(());
        }
        self.line.clear();
        for e in events {
            let mut r = EventRecord::from(e);
            r.publish_ns = None;
            serde_json::to_writer(&mut self.line, &r).map_err(std::io::Error::other)?;
            self.line.push(b'\n');
            self.entries.insert(e.event_sequence(), r);
        }
        self.file.write_all(&self.line)?;
        self.file.sync_data()
    }

    /// Rewrites the file keeping only the entries `keep` accepts (tmp + rename).
    pub(super) fn rewrite(&mut self, keep: impl Fn(u64) -> bool) -> std::io::Result<()> {
        self.entries.retain(|&n, _| keep(n));
        self.line.clear();
        for r in self.entries.values() {
            serde_json::to_writer(&mut self.line, r).map_err(std::io::Error::other)?;
            self.line.push(b'\n');
        }
        write_durably(&self.path, &self.line)?;
        self.file = std::fs::OpenOptions::new().append(true).open(&self.path)?;
        Ok(())
    }
}

/// The daemon-wide `published.log`: the publisher thread's record of the last event it sent
/// per stream.
pub(super) struct PublishedLog {
    path: PathBuf,
    file: std::fs::File,
    bytes: u64,
    marks: Marks,
}

impl PublishedLog {
    /// `published.log` in `dir`.
    pub(super) fn path(dir: &Path) -> PathBuf {
        dir.join("published.log")
    }

    /// Opens the log in `dir` and reads what a previous life published (a torn last line is
    /// cut off); the marks are shared with the workers.
    pub(super) fn open(dir: &Path) -> std::io::Result<Self> {
        let path = Self::path(dir);
        let text = match std::fs::read(&path) {
            Ok(bytes) => String::from_utf8_lossy(&bytes).into_owned(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(e),
        };
        let (lines, len) = valid_lines(&text, |l| {
            let (s, n) = l.split_once(' ')?;
            Some((s.parse::<u32>().ok()?, n.parse::<u64>().ok()?))
        });
        let mut marks = BTreeMap::new();
        for (s, n) in lines {
            let m = marks.entry(s).or_insert(n);
            *m = (*m).max(n);
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        file.set_len(len as u64)?;
        Ok(Self {
            path,
            file,
            bytes: len as u64,
            marks: Arc::new(Mutex::new(marks)),
        })
    }

    /// The last published number per stream, shared.
    pub(super) fn marks(&self) -> Marks {
        self.marks.clone()
    }

    /// Rewrites the log as one line per stream (tmp + rename).
    pub(super) fn compact(&mut self) -> std::io::Result<()> {
        let mut text = String::new();
        for (s, n) in crate::lock(&self.marks).iter() {
            text.push_str(&format!("{s} {n}\n"));
        }
        write_durably(&self.path, text.as_bytes())?;
        self.file = std::fs::OpenOptions::new().append(true).open(&self.path)?;
        self.bytes = text.len() as u64;
        Ok(())
    }
}

impl Published for PublishedLog {
    fn published(&mut self, event: &UnitMotionEvent) {
        let (s, n) = (event.stream_id(), event.event_sequence());
        {
            let mut marks = crate::lock(&self.marks);
            let m = marks.entry(s).or_insert(n);
            *m = (*m).max(n);
        }
        let mut buf = [0u8; 32];
        let mut cursor = std::io::Cursor::new(&mut buf[..]);
        let _ = writeln!(cursor, "{s} {n}");
        let len = cursor.position() as usize;
        if let Err(e) = self.file.write_all(&buf[..len]) {
            tracing::error!("cannot write {}: {e}", self.path.display());
        }
        self.bytes += len as u64;
        if self.bytes > COMPACT_BYTES
            && let Err(e) = self.compact()
        {
            tracing::error!("cannot compact {}: {e}", self.path.display());
        }
    }

    fn close(&mut self) {
        if let Err(e) = self.compact() {
            tracing::error!("cannot compact {}: {e}", self.path.display());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::online::Occurrence;

    fn event(stream: u32, n: u64) -> UnitMotionEvent {
        let occ = Occurrence {
            stream_id: stream,
            word: crate::chunk::Occurrence {
                keyword: n as u32 % 5,
                letters: vec![1, 2, n as u32],
                start_letter: 0,
                start_frame: 10 * n,
                end_frame: 10 * n + 4,
            },
            start_ns: n,
            end_ns: n + 3,
            decided_frame: 10 * n + 9,
            kind: crate::chunk::EventKind::Occurrence,
            count: 1,
            period_ns: 0,
            period_spread_ns: 0,
        };
        UnitMotionEvent::new(&occ, n, 77).unwrap()
    }

    #[test]
    fn journal_entries_survive_reopening_without_their_publish_time() {
        let dir = tempfile::tempdir().unwrap();
        let mut j = Journal::open(dir.path(), 3).unwrap();
        assert!(j.entries().is_empty());
        j.append(&[event(3, 0), event(3, 1)]).unwrap();
        j.append(&[event(3, 2)]).unwrap();
        drop(j);
        let j = Journal::open(dir.path(), 3).unwrap();
        let numbers: Vec<u64> = j.entries().keys().copied().collect();
        assert_eq!(numbers, [0, 1, 2]);
        let mut want = EventRecord::from(&event(3, 1));
        want.publish_ns = None;
        assert_eq!(j.entries()[&1], want);
    }

    #[test]
    fn a_torn_last_journal_line_is_dropped_and_appends_continue_after_the_good_ones() {
        let dir = tempfile::tempdir().unwrap();
        let mut j = Journal::open(dir.path(), 0).unwrap();
        j.append(&[event(0, 0), event(0, 1)]).unwrap();
        drop(j);
        let path = Journal::path(dir.path(), 0);
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str(r#"{"stream":0,"keyword":1,"let"#);
        std::fs::write(&path, &text).unwrap();
        let mut j = Journal::open(dir.path(), 0).unwrap();
        assert_eq!(j.entries().len(), 2);
        j.append(&[event(0, 2)]).unwrap();
        drop(j);
        let j = Journal::open(dir.path(), 0).unwrap();
        assert_eq!(j.entries().keys().copied().collect::<Vec<_>>(), [0, 1, 2]);
        assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 3);
    }

    #[test]
    fn a_rewrite_keeps_only_what_is_asked_and_appends_go_on() {
        let dir = tempfile::tempdir().unwrap();
        let mut j = Journal::open(dir.path(), 1).unwrap();
        j.append(&(0..6).map(|n| event(1, n)).collect::<Vec<_>>())
            .unwrap();
        j.rewrite(|n| n >= 4).unwrap();
        j.append(&[event(1, 6)]).unwrap();
        drop(j);
        let j = Journal::open(dir.path(), 1).unwrap();
        assert_eq!(j.entries().keys().copied().collect::<Vec<_>>(), [4, 5, 6]);
    }

    #[test]
    fn the_published_log_keeps_the_last_number_per_stream_and_compacts() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = PublishedLog::open(dir.path()).unwrap();
        let marks = log.marks();
        for n in 0..5 {
            log.published(&event(0, n));
        }
        log.published(&event(7, 2));
        assert_eq!(marks.lock().unwrap().get(&0), Some(&4));
        drop(log);
        // A kill mid-write leaves a torn line.
        let path = PublishedLog::path(dir.path());
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap();
        f.write_all(b"0 9").unwrap();
        drop(f);
        let mut log = PublishedLog::open(dir.path()).unwrap();
        let seen = log.marks().lock().unwrap().clone();
        assert_eq!(seen, BTreeMap::from([(0, 4), (7, 2)]));
        assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 6);
        log.close();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "0 4\n7 2\n");
        // Growing past the threshold compacts on its own.
        let mut log = PublishedLog::open(dir.path()).unwrap();
        let per_line = "0 100000\n".len() as u64;
        for n in 0..(COMPACT_BYTES / per_line + 10) {
            log.published(&event(0, 100_000 + n));
        }
        let size = std::fs::metadata(&path).unwrap().len();
        assert!(size < COMPACT_BYTES, "{size} bytes");
        let last = 100_000 + COMPACT_BYTES / per_line + 9;
        drop(log);
        let log = PublishedLog::open(dir.path()).unwrap();
        assert_eq!(log.marks().lock().unwrap().get(&0), Some(&last));
    }
}
