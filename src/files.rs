//! Reading and writing whole files with the library's errors.
//!
//! - [`read`] reads a file into memory; a file that does not fit (an endless device, say a
//!   symlink to /dev/zero) is [`Error::OutOfMemory`], not an I/O error (issue 20).
//! - [`write_atomic`] / [`write_atomic_with`] write to a temporary file beside the destination
//!   (`.<name>.lm-tmp-<pid>-<n>`), flush it to disk and rename it into place, so a kill or a full
//!   disk never leaves a half-written file under the final name: the destination holds either
//!   its old content (or nothing) or the complete new one. On an error the temporary file is
//!   removed.
//! - [`check_writable`] tells, before a long computation, whether an output can be created in
//!   its directory.

use std::fs::File;
use std::io::{BufWriter, ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

/// Reads the whole file at `path`.
pub fn read(path: &Path) -> Result<Vec<u8>> {
    let name = path.display().to_string();
    let io = |e: std::io::Error| -> Error {
        if e.kind() == ErrorKind::OutOfMemory {
            Error::OutOfMemory(format!("{name}: the file does not fit in memory: {e}"))
        } else {
            Error::Io { path: name.clone(), message: format!("cannot read file: {e}") }
        }
    };
    let mut file = File::open(path).map_err(io)?;
    let hint = file.metadata().map(|m| m.len()).unwrap_or(0);
    let mut bytes = Vec::new();
    // The size is only a hint (it may change, and devices report 0), but a regular file larger
    // than memory fails here without reading it.
    bytes
        .try_reserve_exact(usize::try_from(hint).unwrap_or(usize::MAX))
        .map_err(|_| Error::OutOfMemory(format!("{name}: the file ({hint} bytes) does not fit in memory")))?;
    file.read_to_end(&mut bytes).map_err(io)?;
    Ok(bytes)
}

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// The temporary file beside `path` that [`write_atomic_with`] writes first.
fn temporary_for(path: &Path) -> PathBuf {
    let name = path.file_name().map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.lm-tmp-{}-{n}", std::process::id()))
}

/// Writes `bytes` to `path` atomically (see the module doc).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes what `fill` writes to `path` atomically (see the module doc). Errors are
/// [`Error::Io`] naming `path`.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<&File>) -> std::io::Result<()>,
) -> Result<()> {
    let name = path.display().to_string();
    let tmp = temporary_for(path);
    let file = File::create(&tmp).map_err(|e| Error::Io {
        path: name.clone(),
        message: format!("cannot create file (temporary {}): {e}", tmp.display()),
    })?;
    let written = fill_and_sync(&file, fill);
    drop(file);
    let done = written.map_err(|e| format!("cannot write file: {e}")).and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|e| format!("cannot rename the temporary file into place: {e}"))
    });
    done.map_err(|message| {
        let _ = std::fs::remove_file(&tmp);
        Error::Io { path: name, message }
    })
}

/// Runs `fill` on a buffered writer of `file`, flushes it and syncs the file to disk.
fn fill_and_sync(
    file: &File,
    fill: impl FnOnce(&mut BufWriter<&File>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut out = BufWriter::with_capacity(1 << 16, file);
    fill(&mut out)?;
    out.flush()?;
    drop(out);
    file.sync_all()
}

/// Err(Io) naming `path` when a file cannot be created beside it (its directory is missing or
/// unwritable, or `path` is a directory), tested by creating and removing a temporary file.
pub fn check_writable(path: &Path) -> Result<()> {
    let name = path.display().to_string();
    if path.is_dir() {
        return Err(Error::Io { path: name, message: "is a directory, not a file".into() });
    }
    let tmp = temporary_for(path);
    match File::create(&tmp) {
        Ok(_) => {
            let _ = std::fs::remove_file(&tmp);
            Ok(())
        }
        Err(e) => Err(Error::Io { path: name, message: format!("cannot create file: {e}") }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/scratch-files");
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(format!("{name}-{}", std::process::id()))
    }

    #[test]
    fn atomic_write_replaces_whole_and_leaves_no_temporary() {
        let path = scratch("atomic.bin");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new content").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new content");
        // A failing writer leaves the old file and no temporary.
        let r = write_atomic_with(&path, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(
            matches!(&r, Err(Error::Io { path: p, message }) if p.contains("atomic.bin") && message.contains("disk full")),
            "{r:?}"
        );
        assert_eq!(std::fs::read(&path).unwrap(), b"new content");
        let dir = path.parent().unwrap();
        let stray: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(&format!("lm-tmp-{}", std::process::id())))
            .collect();
        assert!(stray.is_empty(), "{stray:?}");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn unwritable_paths_are_io_naming_the_path() {
        let missing = scratch("no-such-dir").join("out.obj");
        match check_writable(&missing) {
            Err(Error::Io { path, .. }) => {
                assert!(path.contains("no-such-dir") && path.ends_with("/out.obj"), "{path}")
            }
            other => panic!("{other:?}"),
        }
        match write_atomic(&missing, b"x") {
            Err(Error::Io { path, .. }) => assert!(path.ends_with("out.obj"), "{path}"),
            other => panic!("{other:?}"),
        }
        let dir = scratch("a-dir");
        std::fs::create_dir_all(&dir).unwrap();
        assert!(matches!(check_writable(&dir), Err(Error::Io { .. })));
        assert!(check_writable(&scratch("fine.obj")).is_ok());
    }

    #[test]
    fn missing_files_are_io() {
        assert!(matches!(read(&scratch("missing.obj")), Err(Error::Io { .. })));
    }
}
