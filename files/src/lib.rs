//! Files from outside and the files quartet writes, under one set of rules:
//!
//! - **Read by kind, bounded before allocation.** A configuration, robot description,
//!   trajectory or recording is opened without blocking (`O_NONBLOCK`: opening a FIFO
//!   never waits for a writer), checked to be a regular file by `fstat` of what was opened
//!   (a FIFO, device, socket or directory is refused by name), and read only up to its
//!   bound: a file that is longer than its kind may be, or grows past it while read, is
//!   refused, never taken into memory.
//! - **Created exclusively.** A recording is created with `O_CREAT | O_EXCL` ([`create_new`]):
//!   two runs given the same name cannot both write it, and a symbolic link in its place
//!   (dangling or not) is refused instead of followed. A finished file takes its name by
//!   [`rename_noreplace`] unless replacing was asked for.
//! - **Replaced atomically, links never followed.** An output is written to a fresh file
//!   beside it and renamed over its name ([`replace`]): a symbolic link planted at the name
//!   is replaced itself, its target never written.
//!
//! Every error names the file and what was wrong with it in one line.
#![deny(missing_docs)]

use std::fs::File;
use std::io::{Read, Write};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

/// What a path is, as `lstat`/`fstat` say.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A regular file.
    Regular,
    /// A directory.
    Directory,
    /// A named pipe.
    Fifo,
    /// A character device (`/dev/zero`).
    CharDevice,
    /// A block device.
    BlockDevice,
    /// A Unix domain socket.
    Socket,
    /// A symbolic link (only seen by `lstat`).
    Symlink,
}

impl Kind {
    /// The kind of a file type.
    pub fn of(t: std::fs::FileType) -> Kind {
        if t.is_file() {
            Kind::Regular
        } else if t.is_dir() {
            Kind::Directory
        } else if t.is_fifo() {
            Kind::Fifo
        } else if t.is_char_device() {
            Kind::CharDevice
        } else if t.is_block_device() {
            Kind::BlockDevice
        } else if t.is_socket() {
            Kind::Socket
        } else {
            Kind::Symlink
        }
    }

    /// "a FIFO", "a directory", …
    pub fn name(self) -> &'static str {
        match self {
            Kind::Regular => "a regular file",
            Kind::Directory => "a directory",
            Kind::Fifo => "a FIFO (named pipe)",
            Kind::CharDevice => "a character device",
            Kind::BlockDevice => "a block device",
            Kind::Socket => "a socket",
            Kind::Symlink => "a symbolic link",
        }
    }
}

/// Why a file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The OS refused (missing, permission, a full disk).
    #[error("cannot {action} {what} {}: {cause}", path.display())]
    Io {
        /// What was tried: "read", "create", …
        action: &'static str,
        /// The kind of file: "configuration", "recording", …
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// What the OS said.
        cause: std::io::Error,
    },
    /// Not a regular file.
    #[error("{what} {} is {}, not a regular file", path.display(), kind.name())]
    NotRegular {
        /// The kind of file expected.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// What it is.
        kind: Kind,
    },
    /// Longer than its kind may be.
    #[error("{what} {}: {bytes} bytes, more than the {max} a {what} may have", path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size (or what was read before the bound).
        bytes: u64,
        /// The bound.
        max: u64,
        /// "trajectory file", …
        what: &'static str,
    },
    /// Already there, and not to be replaced.
    #[error("{what} {} exists: {why}", path.display())]
    Exists {
        /// The kind of file.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// Why that is refused.
        why: &'static str,
    },
}

impl FileError {
    fn io(
        action: &'static str,
        what: &'static str,
        path: &Path,
        cause: std::io::Error,
    ) -> FileError {
        FileError::Io {
            action,
            what,
            path: path.to_path_buf(),
            cause,
        }
    }
}

/// Opens the `what` at `path` for reading without blocking on a FIFO, and without
/// following a link at its last component when `follow` is false; the file opened must be
/// regular. Returns it with its length.
pub fn open_regular(
    path: &Path,
    follow: bool,
    what: &'static str,
) -> Result<(File, u64), FileError> {
    let mut flags = libc::O_NONBLOCK | libc::O_CLOEXEC;
    if !follow {
        flags |= libc::O_NOFOLLOW;
    }
    let not_regular = |kind| FileError::NotRegular {
        what,
        path: path.to_path_buf(),
        kind,
    };
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(flags)
        .open(path)
        .map_err(|cause| {
            if cause.raw_os_error() == Some(libc::ELOOP) && !follow {
                not_regular(Kind::Symlink)
            } else {
                FileError::io("read", what, path, cause)
            }
        })?;
    let meta = file
        .metadata()
        .map_err(|cause| FileError::io("read", what, path, cause))?;
    match Kind::of(meta.file_type()) {
        Kind::Regular => Ok((file, meta.len())),
        kind => Err(not_regular(kind)),
    }
}

/// The bytes of the regular file at `path`, at most `max` of them (`what` names the kind
/// of file in the errors: "trajectory file"). Symbolic links are followed (a path the user
/// gave on the command line); the file they lead to must be regular.
pub fn read_bytes(path: &Path, max: u64, what: &'static str) -> Result<Vec<u8>, FileError> {
    let (file, len) = open_regular(path, true, what)?;
    let too_large = |bytes| FileError::TooLarge {
        path: path.to_path_buf(),
        bytes,
        max,
        what,
    };
    if len > max {
        return Err(too_large(len));
    }
    let mut buf = Vec::with_capacity(len as usize);
    file.take(max + 1)
        .read_to_end(&mut buf)
        .map_err(|cause| FileError::io("read", what, path, cause))?;
    if buf.len() as u64 > max {
        return Err(too_large(buf.len() as u64)); // it grew while read
    }
    Ok(buf)
}

/// The text of the regular file at `path`, at most `max` bytes of UTF-8 (see [`read_bytes`]).
pub fn read_text(path: &Path, max: u64, what: &'static str) -> Result<String, FileError> {
    let bytes = read_bytes(path, max, what)?;
    String::from_utf8(bytes).map_err(|e| {
        let why = format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to());
        FileError::io(
            "read",
            what,
            path,
            std::io::Error::new(std::io::ErrorKind::InvalidData, why),
        )
    })
}

/// Creates the `what` at `path`, which must not exist (`O_CREAT | O_EXCL`: a symbolic link
/// there, even a dangling one, counts as existing), for writing, mode 0644 before the umask.
pub fn create_new(path: &Path, what: &'static str) -> Result<File, FileError> {
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .custom_flags(libc::O_CLOEXEC)
        .mode(0o644)
        .open(path)
        .map_err(|cause| {
            if cause.kind() == std::io::ErrorKind::AlreadyExists {
                FileError::Exists {
                    what,
                    path: path.to_path_buf(),
                    why: "it is never overwritten, and a link there is never followed",
                }
            } else {
                FileError::io("create", what, path, cause)
            }
        })
}

/// Renames `from` to `to` only if `to` does not exist, atomically (`renameat2` with
/// `RENAME_NOREPLACE`; where the file system does not support it, a hard link and an
/// unlink, which is as exclusive).
pub fn rename_noreplace(from: &Path, to: &Path, what: &'static str) -> Result<(), FileError> {
    use std::os::unix::ffi::OsStrExt;
    let fail = |cause| FileError::io("rename", what, from, cause);
    let c = |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes());
    let (Ok(f), Ok(t)) = (c(from), c(to)) else {
        return Err(fail(std::io::Error::from(std::io::ErrorKind::InvalidInput)));
    };
    // SAFETY: both are valid NUL-terminated paths that outlive the call; AT_FDCWD makes them
    // relative to the working directory as rename(2) would.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            f.as_ptr(),
            libc::AT_FDCWD,
            t.as_ptr(),
            libc::RENAME_NOREPLACE,
        )
    };
    if rc == 0 {
        return Ok(());
    }
    let e = std::io::Error::last_os_error();
    let exists = || FileError::Exists {
        what,
        path: to.to_path_buf(),
        why: "a file took this name meanwhile and is not replaced",
    };
    match e.raw_os_error() {
        Some(libc::EEXIST) => Err(exists()),
        Some(libc::EINVAL) | Some(libc::ENOSYS) => {
            std::fs::hard_link(from, to).map_err(|cause| {
                if cause.kind() == std::io::ErrorKind::AlreadyExists {
                    exists()
                } else {
                    fail(cause)
                }
            })?;
            std::fs::remove_file(from).map_err(fail)
        }
        _ => Err(fail(e)),
    }
}

/// Writes `bytes` to `path`, replacing what is there atomically: written to a fresh file
/// beside it (exclusively created), synced, then renamed over the name. A symbolic link at
/// `path` is replaced by the file, its target left untouched.
pub fn replace(path: &Path, bytes: &[u8], what: &'static str) -> Result<(), FileError> {
    let tmp = sibling(path, &format!(".tmp.{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp); // a leftover of a dead process of the same pid
    let mut f = create_new(&tmp, what)?;
    let written = f.write_all(bytes).and_then(|()| f.sync_all());
    drop(f);
    if let Err(cause) = written.and_then(|()| std::fs::rename(&tmp, path)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(FileError::io("write", what, path, cause));
    }
    Ok(())
}

/// `path` with `suffix` appended to its file name ("run.mcap" → "run.mcap.partial").
pub fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// The kind of what is at `path`, the link itself if it is one (`lstat`); `None` when
/// nothing is there.
pub fn kind_at(path: &Path) -> Option<Kind> {
    std::fs::symlink_metadata(path)
        .ok()
        .map(|m| Kind::of(m.file_type()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        quartet_testkit::fresh_dir("files", name)
    }

    fn mkfifo(p: &Path) {
        use std::os::unix::ffi::OsStrExt;
        let c = std::ffi::CString::new(p.as_os_str().as_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    }

    #[test]
    fn a_fifo_a_device_and_a_directory_are_refused_by_kind_without_blocking() {
        let d = scratch("kinds");
        let fifo = d.join("motion.csv");
        mkfifo(&fifo);
        let t = std::time::Instant::now();
        let e = read_text(&fifo, 1024, "trajectory file").unwrap_err();
        assert!(t.elapsed() < std::time::Duration::from_secs(1));
        assert_eq!(
            e.to_string(),
            format!(
                "trajectory file {} is a FIFO (named pipe), not a regular file",
                fifo.display()
            )
        );
        let e = read_text(Path::new("/dev/zero"), 1024, "trajectory file").unwrap_err();
        assert_eq!(
            e.to_string(),
            "trajectory file /dev/zero is a character device, not a regular file"
        );
        let link = d.join("zero.csv");
        std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
        let e = read_bytes(&link, 1024, "recording").unwrap_err();
        assert!(
            matches!(
                e,
                FileError::NotRegular {
                    kind: Kind::CharDevice,
                    ..
                }
            ),
            "{e}"
        );
        let e = read_text(&d, 1024, "configuration").unwrap_err();
        assert!(
            matches!(
                e,
                FileError::NotRegular {
                    kind: Kind::Directory,
                    ..
                }
            ),
            "{e}"
        );
        // Not following a link: the link itself is refused.
        let e = open_regular(&link, false, "recording").unwrap_err();
        assert!(
            matches!(
                e,
                FileError::NotRegular {
                    kind: Kind::Symlink,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn a_file_longer_than_its_bound_is_refused_before_it_is_read() {
        let d = scratch("bound");
        let p = d.join("big.toml");
        std::fs::write(&p, vec![b'#'; 4097]).unwrap();
        let e = read_text(&p, 4096, "configuration").unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "configuration {}: 4097 bytes, more than the 4096 a configuration may have",
                p.display()
            )
        );
        std::fs::write(&p, vec![b'#'; 4096]).unwrap();
        assert_eq!(read_text(&p, 4096, "configuration").unwrap().len(), 4096);
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        let e = read_text(&p, 4096, "configuration").unwrap_err();
        assert!(e.to_string().ends_with("not UTF-8 text (byte 0)"), "{e}");
    }

    #[test]
    fn exclusive_creation_refuses_a_file_and_a_dangling_link_and_renames_without_replacing() {
        let d = scratch("excl");
        let p = d.join("run.mcap");
        create_new(&p, "recording")
            .unwrap()
            .write_all(b"first")
            .unwrap();
        let e = create_new(&p, "recording").unwrap_err();
        assert!(matches!(e, FileError::Exists { .. }), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), b"first");
        let link = d.join("dangling.mcap");
        let target = d.join("not-there");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        assert!(matches!(
            create_new(&link, "recording"),
            Err(FileError::Exists { .. })
        ));
        assert!(!target.exists(), "the link's target was created");
        let part = d.join("other.partial");
        std::fs::write(&part, b"second").unwrap();
        let e = rename_noreplace(&part, &p, "recording").unwrap_err();
        assert!(matches!(e, FileError::Exists { .. }), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), b"first");
        rename_noreplace(&part, &d.join("second.mcap"), "recording").unwrap();
        assert_eq!(std::fs::read(d.join("second.mcap")).unwrap(), b"second");
        assert!(!part.exists());
    }

    #[test]
    fn replacing_a_planted_link_writes_the_name_not_its_target() {
        let d = scratch("replace");
        let thesis = d.join("thesis.tex");
        std::fs::write(&thesis, b"years of work").unwrap();
        let report = d.join("report.md");
        std::os::unix::fs::symlink(&thesis, &report).unwrap();
        replace(&report, b"# report\n", "report").unwrap();
        assert_eq!(std::fs::read(&thesis).unwrap(), b"years of work");
        assert_eq!(kind_at(&report), Some(Kind::Regular));
        assert_eq!(std::fs::read(&report).unwrap(), b"# report\n");
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            2,
            "no temporary left"
        );
    }
}
