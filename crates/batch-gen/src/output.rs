//! Files the user names on the command line (`env rollout --out`, `batch
//! export --npz`, `toy --out`): written so that a failure never leaves half a
//! file behind, and so that what the path names is never replaced by
//! something else.
//!
//! What [`Output::create`] does with a path, by what it names:
//! - nothing yet, or a regular file: the data goes to a temporary file beside
//!   it, which is flushed, synced and renamed over the path only when all of
//!   it is written (an existing file keeps its permission bits);
//! - a symbolic link: the link stays and its target gets the data, by the
//!   rule above for what the target is (a dangling link creates its target,
//!   as the shell's `>` does); links into `/proc` (`/dev/stdout`,
//!   `/dev/fd/N`) name open descriptors and are written through;
//! - a character device, FIFO or socket (`/dev/null`, a pipe): opened and
//!   written through, never replaced;
//! - a directory: refused ([`OutputError::Directory`]).
//!
//! Errors separate the path ([`OutputError::Open`], [`OutputError::Directory`]:
//! bad input) from the writing ([`OutputError::Write`]: a full disk, an I/O
//! error), so the CLI can tell them apart by exit code.

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Cursor, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Errors of writing a user-named output; each names the path as given.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The path cannot be opened or created (no such directory, no permission, ...).
    #[error("{path}: {source}")]
    Open {
        /// The output path.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// The path is a directory.
    #[error("{path}: is a directory; name a file to write")]
    Directory {
        /// The output path.
        path: PathBuf,
    },
    /// Writing failed part way (the disk is full, an I/O error, ...).
    #[error("{path}: writing failed: {source}")]
    Write {
        /// The output path.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
}

impl OutputError {
    /// True when the path itself is at fault (the user named something that
    /// cannot be written), false when the writing failed.
    pub fn is_bad_path(&self) -> bool {
        !matches!(self, OutputError::Write { .. })
    }
}

/// Where the bytes go.
enum Sink {
    /// A temporary file renamed over `target` on commit.
    Atomic {
        file: BufWriter<File>,
        tmp: PathBuf,
        target: PathBuf,
        permissions: Option<std::fs::Permissions>,
    },
    /// The opened path itself.
    Through(BufWriter<File>),
    /// Memory, copied to the opened path on commit: for writers that seek
    /// (an archive) onto a path that cannot seek (a FIFO, a device).
    Spool { buffer: Cursor<Vec<u8>>, file: File },
    /// Committed or given up.
    Done,
}

/// A user-named output file being written (see the module docs for what it
/// does with each kind of path). Write to it, then [`Output::commit`]; an
/// output dropped without commit leaves the path as it was (a device or FIFO
/// may have received part of the data).
pub struct Output {
    path: PathBuf,
    sink: Sink,
}

/// What a path names, its links followed.
enum Kind {
    /// A regular file or a new one, at this path (links resolved).
    File(PathBuf, Option<std::fs::Permissions>),
    /// Something to open and write through.
    Stream,
}

const MAX_LINKS: usize = 40;

fn under_proc(path: &Path) -> bool {
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty());
    let parent = parent.map_or_else(|| Path::new(".").canonicalize(), Path::canonicalize);
    parent.is_ok_and(|p| p.starts_with("/proc"))
}

fn classify(path: &Path) -> Result<Kind, OutputError> {
    let open_err = |source| OutputError::Open {
        path: path.to_owned(),
        source,
    };
    let mut p = path.to_owned();
    for _ in 0..MAX_LINKS {
        let meta = match std::fs::symlink_metadata(&p) {
            Ok(meta) => meta,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Kind::File(p, None)),
            Err(e) => return Err(open_err(e)),
        };
        let kind = meta.file_type();
        if kind.is_symlink() {
            if under_proc(&p) {
                return Ok(Kind::Stream);
            }
            let link = std::fs::read_link(&p).map_err(open_err)?;
            p = match p.parent() {
                Some(dir) if link.is_relative() => dir.join(link),
                _ => link,
            };
        } else if kind.is_file() {
            return Ok(Kind::File(p, Some(meta.permissions())));
        } else if kind.is_dir() {
            return Err(OutputError::Directory {
                path: path.to_owned(),
            });
        } else {
            return Ok(Kind::Stream);
        }
    }
    Err(open_err(io::Error::other(
        "too many levels of symbolic links",
    )))
}

impl Output {
    /// Opens `path` for writing a stream of bytes.
    ///
    /// # Errors
    /// If the path is a directory or cannot be opened or created.
    pub fn create(path: &Path) -> Result<Self, OutputError> {
        Self::open(path, false)
    }

    /// Opens `path` for a writer that seeks (an archive): where the path
    /// cannot seek (a device, a FIFO), the bytes are gathered in memory and
    /// written through on commit.
    ///
    /// # Errors
    /// If the path is a directory or cannot be opened or created.
    pub fn create_seekable(path: &Path) -> Result<Self, OutputError> {
        Self::open(path, true)
    }

    fn open(path: &Path, seekable: bool) -> Result<Self, OutputError> {
        let open_err = |source| OutputError::Open {
            path: path.to_owned(),
            source,
        };
        let sink = match classify(path)? {
            Kind::File(target, permissions) => {
                let name = target
                    .file_name()
                    .ok_or_else(|| open_err(io::Error::other("names no file")))?;
                let tmp = target.with_file_name(format!(
                    ".{}.{}.tmp",
                    name.to_string_lossy(),
                    std::process::id()
                ));
                let file = OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(&tmp)
                    .map_err(open_err)?;
                Sink::Atomic {
                    file: BufWriter::new(file),
                    tmp,
                    target,
                    permissions,
                }
            }
            Kind::Stream => {
                // Like `cp`: an existing node is opened and truncated (a no-op on devices).
                let file = OpenOptions::new()
                    .write(true)
                    .truncate(true)
                    .open(path)
                    .map_err(open_err)?;
                if seekable {
                    Sink::Spool {
                        buffer: Cursor::new(Vec::new()),
                        file,
                    }
                } else {
                    Sink::Through(BufWriter::new(file))
                }
            }
        };
        Ok(Self {
            path: path.to_owned(),
            sink,
        })
    }

    /// The path as given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The error of a failed write to this output (to map what a writer
    /// over it returns).
    pub fn write_error(&self, source: io::Error) -> OutputError {
        OutputError::Write {
            path: self.path.clone(),
            source,
        }
    }

    /// Flushes everything to the path: renames the temporary file into place
    /// (synced first), or writes the gathered bytes through.
    ///
    /// # Errors
    /// If flushing, syncing or renaming fails.
    pub fn commit(mut self) -> Result<(), OutputError> {
        let write_err = |source| OutputError::Write {
            path: self.path.clone(),
            source,
        };
        match std::mem::replace(&mut self.sink, Sink::Done) {
            Sink::Atomic {
                file,
                tmp,
                target,
                permissions,
            } => {
                let result = (|| {
                    let file = file.into_inner().map_err(io::IntoInnerError::into_error)?;
                    if let Some(permissions) = permissions {
                        file.set_permissions(permissions)?;
                    }
                    file.sync_all()?;
                    drop(file);
                    std::fs::rename(&tmp, &target)
                })();
                if result.is_err() {
                    let _ = std::fs::remove_file(&tmp);
                }
                result.map_err(write_err)
            }
            Sink::Through(mut file) => file.flush().map_err(write_err),
            Sink::Spool { buffer, mut file } => file
                .write_all(&buffer.into_inner())
                .and_then(|()| file.flush())
                .map_err(write_err),
            Sink::Done => Ok(()),
        }
    }
}

impl Drop for Output {
    /// An uncommitted output leaves no temporary file behind.
    fn drop(&mut self) {
        if let Sink::Atomic { tmp, .. } = &self.sink {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

impl Write for Output {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        match &mut self.sink {
            Sink::Atomic { file, .. } | Sink::Through(file) => file.write(buf),
            Sink::Spool { buffer, .. } => buffer.write(buf),
            Sink::Done => Err(io::Error::other("output already committed")),
        }
    }

    fn flush(&mut self) -> io::Result<()> {
        match &mut self.sink {
            Sink::Atomic { file, .. } | Sink::Through(file) => file.flush(),
            Sink::Spool { .. } | Sink::Done => Ok(()),
        }
    }
}

impl Seek for Output {
    /// Seeks the temporary file or the in-memory copy; an output opened with
    /// [`Output::create`] onto a device or FIFO seeks the node itself.
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        match &mut self.sink {
            Sink::Atomic { file, .. } | Sink::Through(file) => file.seek(pos),
            Sink::Spool { buffer, .. } => buffer.seek(pos),
            Sink::Done => Err(io::Error::other("output already committed")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::{FileTypeExt, PermissionsExt, symlink};

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("batchrl-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn write(path: &Path, data: &[u8]) -> Result<(), OutputError> {
        let mut out = Output::create(path)?;
        out.write_all(data).map_err(|e| out.write_error(e))?;
        out.commit()
    }

    fn entries(d: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_new_file_and_a_regular_file_are_replaced_whole_keeping_its_mode() {
        let d = dir("regular");
        let f = d.join("a.csv");
        write(&f, b"one").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"one");
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600)).unwrap();
        write(&f, b"two").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"two");
        assert_eq!(
            std::fs::metadata(&f).unwrap().permissions().mode() & 0o777,
            0o600
        );
        assert_eq!(entries(&d), ["a.csv"]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_uncommitted_output_leaves_the_file_as_it_was() {
        let d = dir("uncommitted");
        let f = d.join("a.csv");
        std::fs::write(&f, b"old").unwrap();
        let mut out = Output::create(&f).unwrap();
        out.write_all(b"half").unwrap();
        drop(out);
        assert_eq!(std::fs::read(&f).unwrap(), b"old");
        assert_eq!(entries(&d), ["a.csv"]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_symlink_stays_and_its_target_gets_the_data() {
        let d = dir("symlink");
        std::fs::create_dir(d.join("real")).unwrap();
        let target = d.join("real").join("t.csv");
        std::fs::write(&target, b"old").unwrap();
        let link = d.join("link.csv");
        symlink("real/t.csv", &link).unwrap();
        write(&link, b"new").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        assert_eq!(entries(&d.join("real")), ["t.csv"]);
        // A dangling link creates its target.
        let dangling = d.join("dangling.csv");
        symlink(d.join("real").join("new.csv"), &dangling).unwrap();
        write(&dangling, b"created").unwrap();
        assert!(
            std::fs::symlink_metadata(&dangling)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(
            std::fs::read(d.join("real").join("new.csv")).unwrap(),
            b"created"
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_device_is_written_through_and_stays_a_device() {
        write(Path::new("/dev/null"), b"gone").unwrap();
        let mut out = Output::create_seekable(Path::new("/dev/null")).unwrap();
        out.write_all(b"archive").unwrap();
        out.seek(SeekFrom::Start(0)).unwrap();
        out.commit().unwrap();
        let meta = std::fs::symlink_metadata("/dev/null").unwrap();
        assert!(meta.file_type().is_char_device());
    }

    #[test]
    fn a_full_device_fails_as_a_write_naming_the_path() {
        let e = write(Path::new("/dev/full"), &[0; 1 << 16]).unwrap_err();
        assert!(!e.is_bad_path(), "{e}");
        let msg = e.to_string();
        assert!(msg.starts_with("/dev/full: "), "{msg}");
        assert!(
            msg.to_lowercase().contains("no space left on device"),
            "{msg}"
        );
        assert!(
            std::fs::symlink_metadata("/dev/full")
                .unwrap()
                .file_type()
                .is_char_device()
        );
    }

    #[test]
    fn a_directory_is_refused_and_a_missing_directory_is_a_bad_path() {
        let d = dir("directory");
        let e = write(&d, b"x").unwrap_err();
        assert!(matches!(e, OutputError::Directory { .. }), "{e}");
        let e = write(&d.join("no").join("such.csv"), b"x").unwrap_err();
        assert!(matches!(e, OutputError::Open { .. }), "{e}");
        assert!(e.is_bad_path());
        assert!(d.is_dir());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_fifo_is_written_through() {
        let d = dir("fifo");
        let fifo = d.join("pipe");
        let status = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .expect("mkfifo runs");
        assert!(status.success());
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read(fifo).unwrap())
        };
        let mut out = Output::create_seekable(&fifo).unwrap();
        out.write_all(b"through the pipe").unwrap();
        out.commit().unwrap();
        assert_eq!(reader.join().unwrap(), b"through the pipe");
        assert!(
            std::fs::symlink_metadata(&fifo)
                .unwrap()
                .file_type()
                .is_fifo()
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}
