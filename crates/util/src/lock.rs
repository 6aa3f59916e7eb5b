//! Exclusive locks on outputs, so that two processes never write the same results
//! folder, benchmark or checkpoint: the second is refused at once with a message naming
//! the output. The lock is the operating system's (`flock` on Linux) on a small file
//! beside or inside the output; it is released when its holder exits, however it exits,
//! so a killed run leaves nothing to clean up and resumes as before.

use std::fs::{File, OpenOptions, TryLockError};
use std::path::{Path, PathBuf};

use crate::FileError;

/// A held lock; dropped, it is released.
#[derive(Debug)]
pub struct Lock {
    _file: File,
    path: PathBuf,
}

impl Lock {
    /// The lock file of `target`: `target/.tpgp.lock` for a folder, `.{name}.lock` beside
    /// a file (which need not exist yet).
    pub fn file_of(target: &Path) -> PathBuf {
        if target.is_dir() {
            return target.join(".tpgp.lock");
        }
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        target.with_file_name(format!(".{name}.lock"))
    }

    /// Takes the lock of `target` (an existing folder, or a file path whose folder
    /// exists), or says that another process holds it.
    pub fn acquire(target: &Path) -> Result<Self, FileError> {
        let path = Self::file_of(target);
        let file = OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|e| {
                FileError::new(
                    target,
                    format!("cannot create the lock {}: {e}", path.display()),
                )
            })?;
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: file, path }),
            Err(TryLockError::WouldBlock) => Err(FileError::new(
                target,
                format!(
                    "another process is writing this (it holds {}); wait for it to finish or \
                     choose another output",
                    path.display()
                ),
            )),
            Err(TryLockError::Error(e)) => Err(FileError::new(
                target,
                format!("cannot lock {}: {e}", path.display()),
            )),
        }
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let dir = tempfile::tempdir().unwrap();
        let first = Lock::acquire(dir.path()).unwrap();
        assert_eq!(first.path(), dir.path().join(".tpgp.lock"));
        // A second open file description is a second holder, as another process is.
        let e = Lock::acquire(dir.path()).unwrap_err().to_string();
        assert!(e.contains("another process is writing"), "{e}");
        drop(first);
        let again = Lock::acquire(dir.path()).unwrap();
        drop(again);
        // A file's lock sits beside it, whether or not the file exists yet.
        let f = dir.path().join("bench.h5");
        let l = Lock::acquire(&f).unwrap();
        assert_eq!(l.path(), dir.path().join(".bench.h5.lock"));
        assert!(Lock::acquire(&f).is_err());
        assert!(!f.exists());
    }
}
