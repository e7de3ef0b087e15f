//! Writing a results folder safely: whole-file replacement, digests.
//!
//! Every file of a results folder is written to a temporary name in the same
//! folder and renamed over its final name once complete, so a reader (or a later
//! run) sees either the old file or the new one, never a truncated one. The
//! temporary name starts with `.` and carries the writer's process id, so it can
//! collide neither with a result file nor with another process's temporary file.

use super::spec::ExperimentError;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The temporary name `path` is written under before the rename: `.<name>.<pid>.tmp<.ext>`
/// (the extension is kept last, for writers that choose a format by it).
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp{ext}", std::process::id()))
}

/// Writes `path` by `write(temp)` and a rename; on failure the temporary file is
/// removed and `path` is left as it was.
pub fn replace_with(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), ExperimentError>,
) -> Result<(), ExperimentError> {
    let tmp = temp_path(path);
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        ExperimentError::io(path, e)
    })
}

/// Writes `bytes` to `path` via a temporary file and a rename.
pub fn replace(path: &Path, bytes: &[u8]) -> Result<(), ExperimentError> {
    replace_with(path, |tmp| {
        std::fs::write(tmp, bytes).map_err(|e| ExperimentError::io(tmp, e))
    })
}

/// The SHA-256 digest of `bytes`, as lower-case hex.
pub fn digest(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Reads a file of at most `limit` bytes (a larger one, or a device such as
/// `/dev/zero`, is refused rather than read without end).
pub fn read_capped(path: &Path, limit: u64) -> Result<Vec<u8>, ExperimentError> {
    use std::io::Read;
    let f = std::fs::File::open(path).map_err(|e| ExperimentError::io(path, e))?;
    let mut buf = Vec::new();
    f.take(limit + 1)
        .read_to_end(&mut buf)
        .map_err(|e| ExperimentError::io(path, e))?;
    if buf.len() as u64 > limit {
        return Err(ExperimentError::TooLarge {
            path: path.display().to_string(),
            limit,
        });
    }
    Ok(buf)
}

/// The name of the lock file in an experiment folder.
pub const LOCK_FILE: &str = "run.lock";

/// An exclusive advisory lock on an experiment folder (`<dir>/run.lock`), held
/// until the value is dropped or the process ends (however it ends).
///
/// It guards what belongs to the whole run: the run record, the manifest and the
/// assembled outputs. Trial files are each written whole (temporary file and
/// rename) and recorded in the manifest with their digest, so a later scheme in
/// which several processes each run a share of the trials needs only to take the
/// lock around the manifest and the assembly, not around the trials — which is what
/// shards do ([`lock_folder_shared`], [`MANIFEST_LOCK_FILE`]).
#[derive(Debug)]
pub struct FolderLock {
    _file: std::fs::File,
}

/// Takes the lock on `dir` (which must exist) without waiting: if another process
/// holds it, fails at once with [`ExperimentError::Locked`] naming its pid, and
/// changes nothing on disk.
pub fn lock_folder(dir: &Path) -> Result<FolderLock, ExperimentError> {
    use std::io::{Seek, Write};
    let path = dir.join(LOCK_FILE);
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(|e| ExperimentError::io(&path, e))?;
    match fs4::fs_std::FileExt::try_lock_exclusive(&file) {
        Ok(true) => {}
        Ok(false) => {
            let pid = std::fs::read_to_string(&path)
                .ok()
                .and_then(|t| t.trim().parse::<u32>().ok());
            return Err(ExperimentError::Locked {
                dir: dir.display().to_string(),
                pid: pid.map_or_else(|| "unknown".to_string(), |p| p.to_string()),
            });
        }
        Err(e) => return Err(ExperimentError::io(&path, e)),
    }
    // The holder's pid, for the message of a run that finds the folder taken.
    file.set_len(0)
        .and_then(|()| file.rewind())
        .and_then(|()| writeln!(file, "{}", std::process::id()))
        .map_err(|e| ExperimentError::io(&path, e))?;
    Ok(FolderLock { _file: file })
}

/// The name of the lock file that guards `manifest.json` and `run.json` while shards
/// write into one experiment folder.
pub const MANIFEST_LOCK_FILE: &str = "manifest.lock";

/// Opens (creating) the lock file `path`.
fn open_lock(path: &Path) -> Result<std::fs::File, ExperimentError> {
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| ExperimentError::io(path, e))
}

/// Takes a *shared* lock on `dir`'s `run.lock` without waiting, as shards do: any number
/// of shards hold it together, while an unsharded run or a merge (which take it
/// exclusively) cannot start, and a shard cannot start while one of them runs
/// ([`ExperimentError::Locked`]).
pub fn lock_folder_shared(dir: &Path) -> Result<FolderLock, ExperimentError> {
    let path = dir.join(LOCK_FILE);
    let file = open_lock(&path)?;
    match fs4::fs_std::FileExt::try_lock_shared(&file) {
        Ok(true) => Ok(FolderLock { _file: file }),
        Ok(false) => {
            let pid = std::fs::read_to_string(&path)
                .ok()
                .and_then(|t| t.trim().parse::<u32>().ok());
            Err(ExperimentError::Locked {
                dir: dir.display().to_string(),
                pid: pid.map_or_else(|| "unknown".to_string(), |p| p.to_string()),
            })
        }
        Err(e) => Err(ExperimentError::io(&path, e)),
    }
}

/// Takes an exclusive lock on the file `path` without waiting (`what` names the holder
/// in the error: e.g. `shard 1/4`).
pub fn try_lock_file(path: &Path, what: &str) -> Result<FolderLock, ExperimentError> {
    let file = open_lock(path)?;
    match fs4::fs_std::FileExt::try_lock_exclusive(&file) {
        Ok(true) => Ok(FolderLock { _file: file }),
        Ok(false) => Err(ExperimentError::Busy {
            path: path.display().to_string(),
            holder: what.to_string(),
        }),
        Err(e) => Err(ExperimentError::io(path, e)),
    }
}

/// Takes an exclusive lock on the file `path`, waiting for it: held for the short
/// read-modify-write of a shared file (a manifest), released on drop.
pub fn lock_file_waiting(path: &Path) -> Result<FolderLock, ExperimentError> {
    let file = open_lock(path)?;
    fs4::fs_std::FileExt::lock_exclusive(&file).map_err(|e| ExperimentError::io(path, e))?;
    Ok(FolderLock { _file: file })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        std::fs::write(&p, "old").unwrap();
        let r = replace_with(&p, |tmp| {
            std::fs::write(tmp, "half").unwrap();
            Err(ExperimentError::Internal("failed midway"))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        replace(&p, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        assert!(temp_path(&p).to_string_lossy().ends_with(".tmp.csv"));
    }

    #[test]
    fn a_held_folder_is_refused_with_the_holders_pid_until_released() {
        let dir = tempfile::tempdir().unwrap();
        let lock = lock_folder(dir.path()).unwrap();
        let e = lock_folder(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("another emrl run holds")
                && e.contains(&format!("pid {}", std::process::id())),
            "{e}"
        );
        drop(lock);
        lock_folder(dir.path()).unwrap();
    }

    #[test]
    fn shards_share_the_folder_but_not_with_a_whole_run() {
        let dir = tempfile::tempdir().unwrap();
        let a = lock_folder_shared(dir.path()).unwrap();
        let b = lock_folder_shared(dir.path()).unwrap();
        let e = lock_folder(dir.path()).unwrap_err();
        assert!(matches!(e, ExperimentError::Locked { .. }), "{e}");
        drop((a, b));
        let whole = lock_folder(dir.path()).unwrap();
        let e = lock_folder_shared(dir.path()).unwrap_err();
        assert!(matches!(e, ExperimentError::Locked { .. }), "{e}");
        drop(whole);
        // One process per shard index; the manifest lock waits and is released on drop.
        let p = dir.path().join("shard-0-of-2.lock");
        let own = try_lock_file(&p, "shard 0/2").unwrap();
        let e = try_lock_file(&p, "shard 0/2").unwrap_err().to_string();
        assert!(e.contains("shard 0/2 is already running"), "{e}");
        drop(own);
        let m = dir.path().join(MANIFEST_LOCK_FILE);
        drop(lock_file_waiting(&m).unwrap());
        drop(lock_file_waiting(&m).unwrap());
    }

    #[test]
    fn digest_is_sha256_hex() {
        assert_eq!(
            digest(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn capped_reads_refuse_large_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big");
        std::fs::write(&p, vec![b'x'; 11]).unwrap();
        assert!(read_capped(&p, 10).is_err());
        assert_eq!(read_capped(&p, 11).unwrap().len(), 11);
    }
}
