//! One writer per run directory: an OS file lock on `<run dir>/.gbac.lock`, held for the
//! life of a [`RunLock`].
//!
//! The lock is the operating system's (`flock` on Unix, `LockFileEx` on Windows, through
//! [`std::fs::File::try_lock`]): it goes with the process, so a process killed with
//! `kill -9` leaves no stale lock. The file also says who holds it (process id, command
//! line, start time), for the message another process gets. Within one process the lock is
//! shared: the runner and the trainer it drives each ask for it, and hold the same one.
//!
//! Only writers lock (a trainer, a resume, a test of the run writing `results.json`);
//! readers such as `report` or TensorBoard read the files as they are.

use std::collections::HashMap;
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Weak};

use crate::PpoError;

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = ".gbac.lock";

/// The locks this process holds, by run directory (canonical path).
static HELD: Mutex<Option<HashMap<PathBuf, Weak<Held>>>> = Mutex::new(None);

/// An open, locked lock file; unlocked when the last [`RunLock`] on it is dropped (or the
/// process ends).
#[derive(Debug)]
struct Held {
    file: File,
}

impl Drop for Held {
    fn drop(&mut self) {
        let _ = self.file.unlock();
    }
}

/// A held run-directory lock: an OS file lock on `<run dir>/.gbac.lock` that goes with the
/// process (a `kill -9` leaves none), shared within the process. Clones share it.
///
/// ```
/// let dir = tempfile::tempdir()?;
/// let lock = gbac_ppo::RunLock::acquire(dir.path())?;
/// // The same process may ask again (the runner, then its trainer): it shares the lock.
/// let again = gbac_ppo::RunLock::acquire(dir.path())?;
/// assert_eq!(lock.dir(), again.dir());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct RunLock {
    dir: PathBuf,
    _held: Arc<Held>,
}

impl RunLock {
    /// Lock the run directory `dir` (created if missing) for this process.
    ///
    /// # Errors
    /// [`PpoError::RunDirInUse`] when another process holds it, with that process's id and
    /// command; [`PpoError::Io`] when the directory or its lock file cannot be made.
    pub fn acquire(dir: &Path) -> Result<Self, PpoError> {
        std::fs::create_dir_all(dir).map_err(PpoError::io(dir))?;
        let key = dir.canonicalize().map_err(PpoError::io(dir))?;
        let mut held = HELD.lock().unwrap_or_else(|p| p.into_inner());
        let map = held.get_or_insert_with(HashMap::new);
        if let Some(existing) = map.get(&key).and_then(Weak::upgrade) {
            return Ok(Self {
                dir: dir.to_path_buf(),
                _held: existing,
            });
        }
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(PpoError::io(&path))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                return Err(PpoError::RunDirInUse {
                    dir: dir.to_path_buf(),
                    holder: describe(&holder),
                });
            }
            Err(TryLockError::Error(e)) => return Err(PpoError::io(&path)(e)),
        }
        // Ours now: say who holds it.
        let who = format!(
            "pid {}\ncommand {}\nsince {}\n",
            std::process::id(),
            std::env::args().collect::<Vec<_>>().join(" "),
            crate::tensorboard::unix_now() as u64
        );
        file.set_len(0)
            .and_then(|()| file.rewind())
            .and_then(|()| file.write_all(who.as_bytes()))
            .and_then(|()| file.flush())
            .map_err(PpoError::io(&path))?;
        let shared = Arc::new(Held { file });
        map.insert(key, Arc::downgrade(&shared));
        Ok(Self {
            dir: dir.to_path_buf(),
            _held: shared,
        })
    }

    /// The run directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

/// "process 1234 (`pong --total-steps ...`), since <unix secs>" from a lock file's text.
fn describe(text: &str) -> String {
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name).map(|v| v.trim().to_string()))
    };
    match (field("pid "), field("command ")) {
        (Some(pid), Some(cmd)) => format!("process {pid} (`{cmd}`)"),
        (Some(pid), None) => format!("process {pid}"),
        _ => "another process".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_holder_is_named_from_the_lock_file() {
        assert_eq!(
            describe("pid 42\ncommand pong --total-steps 10\nsince 1\n"),
            "process 42 (`pong --total-steps 10`)"
        );
        assert_eq!(describe(""), "another process");
    }

    #[test]
    fn a_second_open_file_is_refused_while_the_lock_is_held() {
        let dir = tempfile::tempdir().unwrap();
        let lock = RunLock::acquire(dir.path()).unwrap();
        // What another process sees: an open file of its own that cannot take the lock.
        let other = File::open(dir.path().join(LOCK_FILE)).unwrap();
        assert!(matches!(other.try_lock(), Err(TryLockError::WouldBlock)));
        let text = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert!(
            text.starts_with(&format!("pid {}\n", std::process::id())),
            "{text}"
        );
        drop(lock);
        other.try_lock().expect("released with the last RunLock");
    }
}
