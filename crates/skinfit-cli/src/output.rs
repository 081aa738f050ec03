//! Output files are written whole or not at all: into a temporary file beside the target,
//! flushed, then renamed into place. An interrupt (Ctrl-C) removes the temporary file and
//! says which outputs, if any, were already complete.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// What the interrupt handler needs; held while a file is put in place, so that the handler
/// sees each output either absent or complete.
struct Files {
    /// Named temporary files now on disk, removed by the handler.
    temps: Vec<PathBuf>,
    /// Outputs put in place by this process.
    written: Vec<PathBuf>,
}

static FILES: Mutex<Files> = Mutex::new(Files {
    temps: Vec::new(),
    written: Vec::new(),
});

fn files() -> std::sync::MutexGuard<'static, Files> {
    FILES.lock().unwrap_or_else(|e| e.into_inner())
}

/// Installs the Ctrl-C / SIGTERM handler: remove temporary files, say what was written,
/// exit 130.
pub fn install_interrupt_handler() {
    // Failing to install (e.g. a handler already set) only loses the clean-up.
    let _ = ctrlc::set_handler(|| {
        let f = files();
        for t in &f.temps {
            let _ = std::fs::remove_file(t);
        }
        if f.written.is_empty() {
            eprintln!("skinfit: interrupted, no output written");
        } else {
            let names: Vec<String> = f.written.iter().map(|p| p.display().to_string()).collect();
            eprintln!("skinfit: interrupted after writing {}", names.join(", "));
        }
        std::process::exit(130);
    });
}

/// Checks that `output` can be written for `input` before any work is done: not the input
/// itself, its directory takes new files, and it does not exist unless `force`.
pub fn check_output(input: &Path, output: &Path, force: bool) -> Result<()> {
    if let (Ok(a), Ok(b)) = (input.canonicalize(), output.canonicalize()) {
        if a == b {
            return Err(Error::Usage(format!(
                "output {} is the input: skinfit never writes over its input",
                output.display()
            )));
        }
    }
    check_writable(output)?;
    if output.exists() && !force {
        return Err(Error::Usage(format!(
            "{} exists; pass --force to overwrite it",
            output.display()
        )));
    }
    Ok(())
}

/// Checks that a file can be created where `path` goes: its directory exists and takes a
/// temporary file (written empty and removed again).
pub fn check_writable(path: &Path) -> Result<()> {
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(Error::Usage(format!(
            "output directory {} does not exist",
            dir.display()
        )));
    }
    match PendingFile::write(path, &[]) {
        Ok(_) => Ok(()),
        Err(Error::Io { source, .. }) => Err(Error::Usage(format!(
            "output directory {} cannot be written: {source}",
            dir.display()
        ))),
        Err(e) => Err(e),
    }
}

/// A file being written: bytes go to a temporary file in the target's directory, which
/// becomes the target only on [`PendingFile::commit`]. On Linux the temporary is unnamed
/// (`O_TMPFILE`), so that not even SIGKILL can leave it behind; elsewhere it is a named
/// `.skinfit-*.tmp`, removed on drop and on interrupt.
pub struct PendingFile {
    /// `None` once committed.
    temp: Option<Temp>,
    target: PathBuf,
}

enum Temp {
    #[cfg(target_os = "linux")]
    Unnamed(std::fs::File),
    Named(tempfile::NamedTempFile),
}

impl Temp {
    fn file(&mut self) -> &mut std::fs::File {
        match self {
            #[cfg(target_os = "linux")]
            Temp::Unnamed(f) => f,
            Temp::Named(t) => t.as_file_mut(),
        }
    }
}

/// A `.skinfit-*.tmp` name in `dir`, made by `make` (which fails if the name is taken).
fn temp_name<R>(
    dir: &Path,
    make: impl FnMut(&Path) -> std::io::Result<R>,
) -> std::io::Result<tempfile::NamedTempFile<R>> {
    tempfile::Builder::new()
        .prefix(".skinfit-")
        .suffix(".tmp")
        .make_in(dir, make)
}

fn named_temp(dir: &Path) -> std::io::Result<Temp> {
    let t = temp_name(dir, |p| {
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(p)
    })?;
    files().temps.push(t.path().to_path_buf());
    Ok(Temp::Named(t))
}

#[cfg(target_os = "linux")]
mod unnamed {
    use rustix::fs::{linkat, openat, AtFlags, Mode, OFlags, CWD};
    use std::fs::File;
    use std::os::fd::AsRawFd;
    use std::path::{Path, PathBuf};

    /// An unnamed file in `dir` (mode 0666 less the umask, like a plain create), if the
    /// file system supports `O_TMPFILE` and /proc is there to link it by.
    pub fn create(dir: &Path) -> Option<File> {
        let flags = OFlags::WRONLY | OFlags::TMPFILE | OFlags::CLOEXEC;
        let file = File::from(openat(CWD, dir, flags, Mode::from_bits_truncate(0o666)).ok()?);
        proc_path(&file).exists().then_some(file)
    }

    fn proc_path(file: &File) -> PathBuf {
        PathBuf::from(format!("/proc/self/fd/{}", file.as_raw_fd()))
    }

    /// Gives the unnamed `file` the name `path`; fails if `path` exists.
    pub fn link(file: &File, path: &Path) -> std::io::Result<()> {
        linkat(CWD, proc_path(file), CWD, path, AtFlags::SYMLINK_FOLLOW).map_err(Into::into)
    }
}

impl PendingFile {
    /// Writes `bytes` to a temporary beside `target` and syncs it to disk.
    pub fn write(target: &Path, bytes: &[u8]) -> Result<Self> {
        let dir = parent_dir(target);
        #[cfg(target_os = "linux")]
        let temp = match unnamed::create(dir) {
            Some(f) => Ok(Temp::Unnamed(f)),
            None => named_temp(dir),
        };
        #[cfg(not(target_os = "linux"))]
        let temp = named_temp(dir);
        let mut pending = Self {
            temp: Some(temp.map_err(|e| Error::io(target, e))?),
            target: target.to_path_buf(),
        };
        if let Some(t) = pending.temp.as_mut() {
            let f = t.file();
            f.write_all(bytes)
                .and_then(|_| f.sync_all())
                .map_err(|e| Error::io(target, e))?;
        }
        Ok(pending)
    }

    /// Puts the temporary in place; without `force`, fails if the target appeared.
    pub fn commit(mut self, force: bool) -> Result<()> {
        let Some(temp) = self.temp.take() else {
            return Ok(());
        };
        let target = &self.target;
        let mut state = files();
        let named = match temp {
            #[cfg(target_os = "linux")]
            Temp::Unnamed(f) if !force => {
                unnamed::link(&f, target).map_err(|e| Error::io(target, e))?;
                state.written.push(target.clone());
                return Ok(());
            }
            // Linked under a temporary name, then renamed over the target.
            #[cfg(target_os = "linux")]
            Temp::Unnamed(f) => {
                let t = temp_name(parent_dir(target), |p| unnamed::link(&f, p))
                    .map_err(|e| Error::io(target, e))?;
                state.temps.push(t.path().to_path_buf());
                t.into_temp_path()
            }
            Temp::Named(t) => t.into_temp_path(),
        };
        let tmp = named.to_path_buf();
        let result = if force {
            named.persist(target).map(|_| ())
        } else {
            named.persist_noclobber(target).map(|_| ())
        };
        state.temps.retain(|f| *f != tmp);
        result.map_err(|e| Error::io(target, e.error))?;
        state.written.push(target.clone());
        drop(state);
        // The rename is durable once the directory is synced (best effort).
        if let Ok(d) = std::fs::File::open(parent_dir(target)) {
            let _ = d.sync_all();
        }
        Ok(())
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        if let Some(Temp::Named(t)) = &self.temp {
            forget_in_flight(t.path());
        }
    }
}

fn forget_in_flight(p: &Path) {
    files().temps.retain(|f| f != p);
}

/// The directory a path lives in ("." for a bare file name).
fn parent_dir(p: &Path) -> &Path {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}
