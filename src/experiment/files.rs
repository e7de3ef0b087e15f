//! Writing a results folder safely: whole-file replacement, digests.
//!
//! Every file of a results folder is written to a temporary name in the same
//! folder and renamed over its final name once complete, so a reader (or a later
//! run) sees either the old file or the new one, never a truncated one. The
//! temporary name starts with `.` and carries the writer's process id, so it can
//! collide neither with a result file nor with another process's temporary file.
//!
//! Nothing is written through a link (issue #26): a destination that is a symbolic
//! link, a FIFO, a socket, a device or a folder is refused ([`check_destination`]);
//! the temporary file is created new (`O_CREAT | O_EXCL | O_NOFOLLOW`), so a link
//! planted at its name is removed, never followed; lock files are opened with
//! `O_NOFOLLOW` and must be regular files; and the folders of a results folder
//! (`<out>/<id>`, `trials`, `trials/<label>`) must be real folders, not links
//! ([`ensure_folder`]).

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

/// What is at `path` when it is something emrl does not write over or open as a
/// lock file: `"a symbolic link"`, `"a FIFO (named pipe)"`, `"a socket"`, `"a device"`,
/// `"a folder"`. `None` for a regular file, for nothing at all, and when `path` cannot
/// be examined (the write then fails with the system's reason).
pub fn special_kind(path: &Path) -> Option<&'static str> {
    let t = std::fs::symlink_metadata(path).ok()?.file_type();
    crate::input::kind_of(&t)
}

/// Refuses a destination that is not a regular file or a new name
/// ([`ExperimentError::NotRegular`], naming `path` and what it is).
pub fn check_destination(path: &Path) -> Result<(), ExperimentError> {
    match special_kind(path) {
        None => Ok(()),
        Some(kind) => Err(ExperimentError::NotRegular {
            path: path.display().to_string(),
            kind: kind.to_string(),
        }),
    }
}

/// Makes the folder `path` of a results folder (and its parents) if it is missing,
/// and refuses it if it is a symbolic link (even to a folder) or anything but a
/// folder ([`ExperimentError::NotAFolder`]): so a link such as `trials -> /elsewhere`
/// is never followed. Only the last component is checked; the folders above it are
/// the ones the user named (`--out`) or were checked when they were made.
pub fn ensure_folder(path: &Path) -> Result<(), ExperimentError> {
    if is_folder(path)? {
        return Ok(());
    }
    std::fs::create_dir_all(path).map_err(|e| ExperimentError::io(path, e))?;
    // Made now, or by another process meanwhile: it must be a folder either way.
    check_folder(path)
}

/// Refuses `path` unless it is a folder, not a link to one ([`ensure_folder`] without
/// making it).
pub fn check_folder(path: &Path) -> Result<(), ExperimentError> {
    if is_folder(path)? {
        Ok(())
    } else {
        Err(ExperimentError::io(
            path,
            std::io::ErrorKind::NotFound.into(),
        ))
    }
}

/// Whether `path` is a real folder (`false`: nothing there); a link or a file there
/// is [`ExperimentError::NotAFolder`].
fn is_folder(path: &Path) -> Result<bool, ExperimentError> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_dir() => Ok(true),
        Ok(m) => Err(ExperimentError::NotAFolder {
            path: path.display().to_string(),
            kind: crate::input::kind_of(&m.file_type())
                .unwrap_or("a file")
                .to_string(),
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(ExperimentError::io(path, e)),
    }
}

/// `O_NOFOLLOW` (and `O_NONBLOCK`, so that a FIFO swapped in cannot block the open)
/// for the files emrl opens to write.
fn no_follow(o: &mut std::fs::OpenOptions) -> &mut std::fs::OpenOptions {
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK);
    }
    o
}

/// Creates the temporary file of `path` ([`temp_path`]) new and empty, and returns
/// its name and handle: a stale file (or a link) at that name, left by an earlier
/// process with the same pid, is removed first (removing a link leaves its target
/// alone), and the file is created with `O_CREAT | O_EXCL | O_NOFOLLOW`, so nothing
/// is ever written through a link there. The destination itself is checked first
/// ([`check_destination`]). Errors name `path`, not the temporary name.
pub fn new_temp(path: &Path) -> Result<(PathBuf, std::fs::File), ExperimentError> {
    check_destination(path)?;
    let tmp = temp_path(path);
    match std::fs::remove_file(&tmp) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(ExperimentError::io(path, e)),
    }
    let file = no_follow(std::fs::OpenOptions::new().write(true).create_new(true))
        .open(&tmp)
        .map_err(|e| ExperimentError::io(path, e))?;
    Ok((tmp, file))
}

/// Writes `path` by `write(file)` and a rename; on failure the temporary file is
/// removed and `path` is left as it was. `file` is the temporary file, created new
/// ([`new_temp`]) and written through this handle only, never reopened by name; a
/// destination that is a link, a special file or a folder is refused before anything
/// is written. The rename replaces the name `path`: had a link been put there
/// meanwhile, the link is replaced, its target is not written.
pub fn replace_with(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> Result<(), ExperimentError>,
) -> Result<(), ExperimentError> {
    let (tmp, mut file) = new_temp(path)?;
    let written = write(&mut file);
    drop(file);
    finish(path, &tmp, written)
}

/// Renames `tmp` over `path` after a successful write; removes it otherwise.
fn finish(
    path: &Path,
    tmp: &Path,
    written: Result<(), ExperimentError>,
) -> Result<(), ExperimentError> {
    if let Err(e) = written {
        let _ = std::fs::remove_file(tmp);
        return Err(e);
    }
    std::fs::rename(tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(tmp);
        ExperimentError::io(path, e)
    })
}

/// Writes `bytes` to `path` via a temporary file and a rename ([`replace_with`]);
/// on Unix the file gets the permission bits `mode` (e.g. `0o755` for a script)
/// before the rename, when given.
pub fn replace_mode(path: &Path, bytes: &[u8], mode: Option<u32>) -> Result<(), ExperimentError> {
    use std::io::Write;
    let (tmp, mut file) = new_temp(path)?;
    let written = file
        .write_all(bytes)
        .and_then(|()| {
            #[cfg(unix)]
            if let Some(m) = mode {
                use std::os::unix::fs::PermissionsExt;
                file.set_permissions(std::fs::Permissions::from_mode(m))?;
            }
            #[cfg(not(unix))]
            let _ = mode;
            Ok(())
        })
        .map_err(|e| ExperimentError::io(path, e));
    drop(file);
    finish(path, &tmp, written)
}

/// Writes `bytes` to `path` via a temporary file and a rename.
pub fn replace(path: &Path, bytes: &[u8]) -> Result<(), ExperimentError> {
    replace_mode(path, bytes, None)
}

/// The SHA-256 digest of `bytes`, as lower-case hex.
pub fn digest(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Reads a regular file of at most `limit` bytes ([`crate::input::read_regular`]: a
/// FIFO, a device such as `/dev/zero` or a folder is refused before it is opened, a
/// larger file before it is read).
pub fn read_capped(path: &Path, limit: u64) -> Result<Vec<u8>, ExperimentError> {
    crate::input::read_regular(path, limit).map_err(|e| ExperimentError::read(path, e))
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
    let mut file = open_lock(&path)?;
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

/// Opens (creating) the lock file `path`, without following a link: a symbolic link,
/// a FIFO, a device or a folder there is refused ([`ExperimentError::NotRegular`]),
/// checked before the open, by the open (`O_NOFOLLOW`) and on the open file. Lock
/// files are kept between runs, so `O_EXCL` does not apply; the pid a lock holder
/// writes goes into the regular file opened here, never through a link.
fn open_lock(path: &Path) -> Result<std::fs::File, ExperimentError> {
    let not_regular = |kind: &str| ExperimentError::NotRegular {
        path: path.display().to_string(),
        kind: kind.to_string(),
    };
    if let Some(kind) = special_kind(path) {
        return Err(not_regular(kind));
    }
    let file = no_follow(
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false),
    )
    .open(path)
    .map_err(|e| {
        #[cfg(unix)]
        if e.raw_os_error() == Some(libc::ELOOP) {
            return not_regular("a symbolic link");
        }
        ExperimentError::io(path, e)
    })?;
    let meta = file.metadata().map_err(|e| ExperimentError::io(path, e))?;
    if let Some(kind) = crate::input::kind_of(&meta.file_type()) {
        return Err(not_regular(kind));
    }
    Ok(file)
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

    #[cfg(unix)]
    #[test]
    fn nothing_is_written_through_a_link() {
        let dir = tempfile::tempdir().unwrap();
        let victim = dir.path().join("victim");
        std::fs::write(&victim, "precious").unwrap();
        // A link at the destination is refused by name.
        let p = dir.path().join("a.json");
        std::os::unix::fs::symlink(&victim, &p).unwrap();
        let e = replace(&p, b"new").unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}: is a symbolic link", p.display())),
            "{e}"
        );
        // A link planted at the temporary name is removed, not followed.
        let q = dir.path().join("b.json");
        std::os::unix::fs::symlink(&victim, temp_path(&q)).unwrap();
        replace(&q, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&q).unwrap(), "new");
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
        assert!(!temp_path(&q).exists());
        // A lock file behind a link is not opened; a linked folder is not made or used.
        let d = dir.path().join("exp");
        std::fs::create_dir(&d).unwrap();
        std::os::unix::fs::symlink(&victim, d.join(LOCK_FILE)).unwrap();
        let e = lock_folder(&d).unwrap_err().to_string();
        assert!(e.contains("run.lock: is a symbolic link"), "{e}");
        let e = lock_folder_shared(&d).unwrap_err().to_string();
        assert!(e.contains("run.lock: is a symbolic link"), "{e}");
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
        let t = d.join("trials");
        std::os::unix::fs::symlink(dir.path(), &t).unwrap();
        let e = ensure_folder(&t).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!(
                "{}: is a symbolic link, not a folder",
                t.display()
            )),
            "{e}"
        );
        ensure_folder(&d.join("new/deeper")).unwrap();
        assert!(d.join("new/deeper").is_dir());
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        std::fs::write(&p, "old").unwrap();
        let r = replace_with(&p, |file| {
            std::io::Write::write_all(file, b"half").unwrap();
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
