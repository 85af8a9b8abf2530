//! One daemon per service name: before it opens anything, a daemon takes an exclusive lock
//! (`flock`, through [`File::try_lock`]) on a file per service it serves (`ipc.frames_service`,
//! `ipc.events_service`), in `articulate-<uid>/` beside iceoryx2's root directory (`/tmp` by
//! default; so a private `/tmp` or another `TMPDIR` separates daemons exactly when it separates
//! their services). The directory is the user's own (created 0700, refused if it is a symbolic
//! link, another user's, or writable by others) and the files are opened without following links,
//! so another user can neither redirect the writes nor hold the lock. A second daemon on the same names
//! finds a lock taken and refuses to start, naming the daemon that holds it (the holder writes
//! its pid and command line into the file). The kernel releases the lock when its holder exits,
//! however it exits, so a SIGKILLed daemon leaves no stale lock: the file stays, its lock does
//! not.
//!
//! The file is named by a hash of the service name and the iceoryx2 root path and prefix, the
//! namespace the service lives in (daemons on another iceoryx2 root do not collide).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use crate::ipc::IpcError;

/// The locks a daemon holds for its life (released when dropped, or by the kernel at exit).
#[derive(Debug)]
pub(super) struct ServiceLocks {
    _files: Vec<File>,
}

/// 64-bit FNV-1a: a file name that stays the same across builds and toolchains (std's hasher
/// may change between Rust releases).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The user's id.
fn uid() -> u32 {
    // SAFETY: getuid(2) cannot fail and touches no memory.
    unsafe { libc::getuid() }
}

/// iceoryx2's root path and prefix (the namespace its services live in).
fn iceoryx2_namespace() -> (String, String) {
    // Reading iceoryx2's config warns when there is no config file: errors only, as for nodes.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let global = &iceoryx2::config::Config::global_config().global;
    (global.root_path().to_string(), global.prefix.to_string())
}

/// The directory of the lock files: per user, beside iceoryx2's `root` directory.
fn lock_dir(root: &str) -> PathBuf {
    let base = Path::new(root.trim_end_matches('/'))
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("/tmp"))
        .to_path_buf();
    base.join(format!("articulate-{}", uid()))
}

/// The lock file's name of `service` in iceoryx2's namespace `root` and `prefix`.
fn lock_file_name(root: &str, prefix: &str, service: &str) -> String {
    let key = format!("{root}\0{prefix}\0{service}");
    format!("daemon-{:016x}.lock", fnv1a(key.as_bytes()))
}

/// Creates `dir` (0700) if missing and checks it is the user's own: a directory, not a link,
/// owned by the user, writable by nobody else.
fn own_dir(dir: &Path) -> Result<(), String> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(e.to_string()),
    }
    let meta = std::fs::symlink_metadata(dir).map_err(|e| e.to_string())?;
    if !meta.file_type().is_dir() {
        return Err("not a directory (a symbolic link?)".into());
    }
    if meta.uid() != uid() {
        return Err(format!("owned by uid {}, not this user", meta.uid()));
    }
    // Others may look (a directory made before 0700 was 0755), never write.
    if meta.mode() & 0o022 != 0 {
        return Err(format!(
            "mode {:o} lets other users write in it",
            meta.mode() & 0o777
        ));
    }
    Ok(())
}

impl ServiceLocks {
    /// Takes the lock of each of `services`, or fails naming the daemon that holds one.
    pub(super) fn acquire(services: &[&str]) -> Result<Self, IpcError> {
        let (root, prefix) = iceoryx2_namespace();
        let dir = lock_dir(&root);
        let io = |path: &PathBuf| {
            let path = path.display().to_string();
            move |source| IpcError::Lock { path, source }
        };
        own_dir(&dir).map_err(|message| {
            io(&dir)(std::io::Error::new(
                std::io::ErrorKind::PermissionDenied,
                message,
            ))
        })?;
        // One service name served twice (frames and events on one name) is one lock.
        let mut files = Vec::with_capacity(services.len());
        for (i, &service) in services.iter().enumerate() {
            if services[..i].contains(&service) {
                continue;
            }
            let path = dir.join(lock_file_name(&root, &prefix, service));
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o600)
                .custom_flags(libc::O_NOFOLLOW)
                .open(&path)
                .map_err(io(&path))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    let mut holder = String::new();
                    let _ = file.read_to_string(&mut holder);
                    let holder = holder.trim();
                    return Err(IpcError::ServiceTaken {
                        service: service.to_string(),
                        holder: if holder.is_empty() {
                            "a daemon that is starting".to_string()
                        } else {
                            holder.to_string()
                        },
                        path: path.display().to_string(),
                    });
                }
                Err(TryLockError::Error(e)) => return Err(io(&path)(e)),
            }
            // Ours now: say who holds it (what a refused daemon prints).
            let args: Vec<String> = std::env::args().collect();
            let me = format!("pid {}, `{}`", std::process::id(), args.join(" "));
            file.set_len(0)
                .and_then(|()| file.rewind())
                .and_then(|()| file.write_all(me.as_bytes()))
                .map_err(io(&path))?;
            files.push(file);
        }
        Ok(Self { _files: files })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_service_locked_once_is_refused_naming_the_holder_and_free_again_when_released() {
        let service = format!("articulate-unit/lock/{}", std::process::id());
        let first = ServiceLocks::acquire(&[&service]).unwrap();
        // A second open file description: flock excludes it even within this process.
        let err = ServiceLocks::acquire(&[&service]).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains(&service), "{msg}");
        assert!(
            msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        drop(first);
        let again = ServiceLocks::acquire(&[&service]).unwrap();
        drop(again);
        // Frames and events on one name: one lock, not a daemon refusing itself.
        let both = ServiceLocks::acquire(&[&service, &service]).unwrap();
        drop(both);
    }

    #[test]
    fn a_lock_directory_that_is_a_link_or_open_to_others_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("articulate-test");
        own_dir(&dir).unwrap();
        let mode = std::fs::metadata(&dir).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o700);
        own_dir(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        assert!(
            own_dir(&dir)
                .unwrap_err()
                .contains("lets other users write")
        );
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        own_dir(&dir).unwrap();
        let link = tmp.path().join("link");
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        assert!(own_dir(&link).unwrap_err().contains("not a directory"));
    }

    #[test]
    fn the_lock_file_name_is_stable() {
        // FNV-1a's published test vector: the name must not change between builds.
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
