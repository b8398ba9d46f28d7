//! The lock of a run directory: one process runs in it at a time.

use super::{io_err, RunError};
use std::fs::File;
use std::io::{Read, Write};
use std::path::Path;

/// The lock file of a run directory.
pub const LOCK_FILE: &str = ".lock";

/// A run directory held by this process: an OS lock on `out/.lock` (which also names the
/// holder's PID), released when dropped or when the process ends, however it ends.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

/// Takes `out`'s lock, or fails naming the process that holds it.
pub fn lock(out: &Path) -> Result<RunLock, RunError> {
    let path = out.join(LOCK_FILE);
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(io_err(&path))?;
    match file.try_lock() {
        Ok(()) => {
            file.set_len(0).map_err(io_err(&path))?;
            write!(file, "{}", std::process::id()).map_err(io_err(&path))?;
            Ok(RunLock { _file: file })
        }
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            Err(RunError::State {
                path: out.to_path_buf(),
                message: format!(
                    "is in use by another reg process (PID {}); wait for it to end or stop it, or choose another --out",
                    holder.trim()
                ),
            })
        }
        Err(std::fs::TryLockError::Error(e)) => Err(io_err(&path)(e)),
    }
}
