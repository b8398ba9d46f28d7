//! One writer per output file or folder: the lock that [`super::DatasetWriter`] and the
//! Minari writer hold while they write.

use super::hdf5io::io_err;
use super::DataError;
use std::path::{Path, PathBuf};

/// A writer's hold on its target: an OS lock on `<tmp>.lock` (`<target>.partial.lock`),
/// taken before the temporary file is created and removed when the writer ends. Without it a
/// second writer of the same target would truncate the first one's temporary file (or
/// remove its folder), and the first would then rename a corrupt file into place as if it
/// were complete. libhdf5's own file locks do not cover this: it truncates before it locks,
/// and they are often turned off (`HDF5_USE_FILE_LOCKING=FALSE`).
pub(crate) struct TargetLock {
    path: PathBuf,
    _file: std::fs::File,
}

impl TargetLock {
    /// Takes the lock of `target`, written through `tmp`, or fails naming the target.
    pub(crate) fn take(target: &Path, tmp: &Path) -> Result<TargetLock, DataError> {
        use std::os::unix::fs::MetadataExt;
        let mut name = tmp.file_name().unwrap_or_default().to_os_string();
        name.push(".lock");
        let path = tmp.with_file_name(name);
        loop {
            let file = std::fs::OpenOptions::new()
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(io_err(&path))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    return Err(DataError::Invalid(format!(
                        "{}: is already being written ({} is held by its writer); wait for that to finish, or write to another path",
                        target.display(),
                        path.display()
                    )))
                }
                Err(std::fs::TryLockError::Error(e)) => return Err(io_err(&path)(e)),
            }
            // The writer before us may have removed the file between our open and our lock;
            // a lock on a removed file holds nothing, so take the one at the path again.
            let held = file.metadata().map_err(io_err(&path))?;
            let now = std::fs::metadata(&path);
            if now.is_ok_and(|m| (m.dev(), m.ino()) == (held.dev(), held.ino())) {
                return Ok(TargetLock { path, _file: file });
            }
        }
    }
}

impl Drop for TargetLock {
    fn drop(&mut self) {
        // Removed while still locked: a writer that opened it before sees the removal.
        let _ = std::fs::remove_file(&self.path);
    }
}
