//! Reading the files a user names: experiment files, map YAML files and their images,
//! saved agents (and the files of a results folder read back).
//!
//! Every such file is read by [`read_regular`]: its type is checked *before* it is
//! opened, so a FIFO (which would block the open until a writer comes, forever), a
//! socket, a device such as `/dev/zero` (which would be read without end) or a folder
//! is refused with [`ReadError::NotRegular`] naming what it is. A symbolic link to a
//! regular file is read (it is the user's own path). The file is then opened with
//! `O_NONBLOCK`, so one swapped in after the check cannot block either, and checked
//! again on the open handle; at most `limit` bytes are read.

use std::path::Path;
use thiserror::Error;

/// Why a file could not be read; the message does not name the file (the caller's
/// error does).
#[derive(Debug, Error)]
pub enum ReadError {
    /// A FIFO, a socket, a device or a folder.
    #[error(
        "is {kind}, not a regular file; emrl reads only regular files (a FIFO would block, \
         a device may never end)"
    )]
    NotRegular { kind: &'static str },
    /// Larger than the limit for this kind of file.
    #[error("larger than {limit} bytes, the limit for this kind of file")]
    TooLarge { limit: u64 },
    /// The system's reason (missing, no permission, …).
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// What a file of type `t` is when it is not a regular file: `"a symbolic link"`,
/// `"a folder"`, `"a FIFO (named pipe)"`, `"a socket"`, `"a device"`, or
/// `"not a regular file"`; `None` for a regular file.
pub fn kind_of(t: &std::fs::FileType) -> Option<&'static str> {
    if t.is_file() {
        return None;
    }
    if t.is_symlink() {
        return Some("a symbolic link");
    }
    if t.is_dir() {
        return Some("a folder");
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return Some("a FIFO (named pipe)");
        }
        if t.is_socket() {
            return Some("a socket");
        }
        if t.is_char_device() || t.is_block_device() {
            return Some("a device");
        }
    }
    Some("something other than a file")
}

/// Opens the regular file `path` for reading (a link to one is followed); anything
/// else is refused before it is opened (see the module's text).
pub fn open_regular(path: &Path) -> Result<std::fs::File, ReadError> {
    let meta = std::fs::metadata(path)?;
    if let Some(kind) = kind_of(&meta.file_type()) {
        return Err(ReadError::NotRegular { kind });
    }
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path)?;
    // Swapped for something else between the check and the open.
    if let Some(kind) = kind_of(&file.metadata()?.file_type()) {
        return Err(ReadError::NotRegular { kind });
    }
    Ok(file)
}

/// Reads the whole regular file `path` ([`open_regular`]) of at most `limit` bytes.
pub fn read_regular(path: &Path, limit: u64) -> Result<Vec<u8>, ReadError> {
    use std::io::Read;
    let file = open_regular(path)?;
    let len = file.metadata()?.len();
    if len > limit {
        return Err(ReadError::TooLarge { limit });
    }
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(ReadError::TooLarge { limit });
    }
    Ok(bytes)
}

impl From<ReadError> for std::io::Error {
    /// A refused file as an error of kind `InvalidInput` (too large: `InvalidData`)
    /// whose message says what it is.
    fn from(e: ReadError) -> Self {
        match e {
            ReadError::Io(e) => e,
            ReadError::TooLarge { .. } => {
                std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string())
            }
            ReadError::NotRegular { .. } => {
                std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string())
            }
        }
    }
}

/// [`read_regular`] without a size limit, as an `io::Result` (a file that is not a
/// regular file is an error of kind `InvalidInput`): for the files of a results folder,
/// which emrl wrote and reads back.
pub fn read(path: &Path) -> std::io::Result<Vec<u8>> {
    Ok(read_regular(path, u64::MAX)?)
}

/// [`read`] as UTF-8 text.
pub fn read_to_string(path: &Path) -> std::io::Result<String> {
    String::from_utf8(read(path)?)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_files_and_links_to_them_are_read_and_the_rest_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f");
        std::fs::write(&p, b"hello").unwrap();
        assert_eq!(read_regular(&p, 5).unwrap(), b"hello");
        assert!(matches!(
            read_regular(&p, 4),
            Err(ReadError::TooLarge { limit: 4 })
        ));
        assert!(matches!(
            read_regular(dir.path(), 5),
            Err(ReadError::NotRegular { kind: "a folder" })
        ));
        #[cfg(unix)]
        {
            let l = dir.path().join("l");
            std::os::unix::fs::symlink(&p, &l).unwrap();
            assert_eq!(read_regular(&l, 5).unwrap(), b"hello");
            assert!(matches!(
                read_regular(Path::new("/dev/zero"), 5),
                Err(ReadError::NotRegular { kind: "a device" })
            ));
        }
        assert!(matches!(
            read_regular(&dir.path().join("missing"), 5),
            Err(ReadError::Io(_))
        ));
    }
}
