//! Atomic writes: the data goes to a temporary file beside the target (same folder, so
//! the rename is atomic on one filesystem), synced, then renamed over it. A crash or an
//! error never leaves a half-written file under the final name, and a failed write
//! removes its temporary file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::FileError;

/// The temporary name beside `path`: `.{name}.tmp-{pid}` (hidden, one per process).
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Lets `fill` write the whole file at a temporary path, then renames it to `path`.
/// `fill`'s error (any displayable type) becomes a [`FileError`] naming `path`.
pub fn write_via<E: std::fmt::Display>(
    path: &Path,
    fill: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), FileError> {
    if path.file_name().is_none() {
        return Err(FileError::new(path, "not a file path"));
    }
    let tmp = temp_path(path);
    let r = fill(&tmp)
        .map_err(|e| FileError::new(path, e.to_string()))
        .and_then(|()| {
            // Durable before it becomes visible under the final name.
            File::open(&tmp)
                .and_then(|f| f.sync_all())
                .and_then(|()| std::fs::rename(&tmp, path))
                .map_err(|e| FileError::new(path, e.to_string()))
        });
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

/// Streams the file through a buffered writer, atomically.
pub fn write_with(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), FileError> {
    write_via(path, |tmp| -> std::io::Result<()> {
        let mut w = BufWriter::new(File::create(tmp)?);
        body(&mut w)?;
        w.into_inner().map_err(|e| e.into_error())?.flush()
    })
}

/// Writes `bytes` as the whole file, atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    write_with(path, |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_keeps_the_old_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_bytes(&p, b"old").unwrap();
        let e = write_with(&p, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("a.txt") && e.to_string().contains("disk full"));
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "a temporary file was left behind");
        write_bytes(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
    }
}
