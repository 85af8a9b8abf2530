//! One daemon per service name: before it opens anything, a daemon takes an exclusive lock
//! (`flock`, through [`File::try_lock`]) on a file per service it serves (`ipc.frames_service`,
//! `ipc.events_service`), in `<temp dir>/articulate-<uid>/`. A second daemon on the same names
//! finds a lock taken and refuses to start, naming the daemon that holds it (the holder writes
//! its pid and command line into the file). The kernel releases the lock when its holder exits,
//! however it exits, so a SIGKILLed daemon leaves no stale lock: the file stays, its lock does
//! not.
//!
//! The file is named by a hash of the service name and the iceoryx2 root path and prefix, the
//! namespace the service lives in (daemons on another iceoryx2 root do not collide).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::PathBuf;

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

/// The directory of the lock files: per user, as iceoryx2's own files are.
fn lock_dir() -> PathBuf {
    // SAFETY: getuid(2) cannot fail and touches no memory.
    let uid = unsafe { libc::getuid() };
    std::env::temp_dir().join(format!("articulate-{uid}"))
}

/// The lock file of `service` in iceoryx2's current namespace.
fn lock_path(service: &str) -> PathBuf {
    // Reading iceoryx2's config warns when there is no config file: errors only, as for nodes.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let global = &iceoryx2::config::Config::global_config().global;
    let key = format!("{}\0{}\0{service}", global.root_path(), global.prefix);
    lock_dir().join(format!("daemon-{:016x}.lock", fnv1a(key.as_bytes())))
}

impl ServiceLocks {
    /// Takes the lock of each of `services`, or fails naming the daemon that holds one.
    pub(super) fn acquire(services: &[&str]) -> Result<Self, IpcError> {
        let dir = lock_dir();
        let io = |path: &PathBuf| {
            let path = path.display().to_string();
            move |source| IpcError::Lock { path, source }
        };
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let mut files = Vec::with_capacity(services.len());
        for service in services {
            let path = lock_path(service);
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(io(&path))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    let mut holder = String::new();
                    let _ = file.read_to_string(&mut holder);
                    let holder = holder.trim();
                    return Err(IpcError::ServiceTaken {
                        service: (*service).to_string(),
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
    }

    #[test]
    fn the_lock_file_name_is_stable() {
        // FNV-1a's published test vector: the name must not change between builds.
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
