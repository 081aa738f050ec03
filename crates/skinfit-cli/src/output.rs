//! Output files are written whole or not at all: into a temporary file beside the target,
//! flushed, then renamed into place. An interrupt (Ctrl-C) removes the temporary file.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Temporary files being written now, removed by the interrupt handler.
static IN_FLIGHT: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Installs the Ctrl-C / SIGTERM handler: remove in-flight temporary files, exit 130.
pub fn install_interrupt_handler() {
    // Failing to install (e.g. a handler already set) only loses the clean-up.
    let _ = ctrlc::set_handler(|| {
        if let Ok(files) = IN_FLIGHT.lock() {
            for f in files.iter() {
                let _ = std::fs::remove_file(f);
            }
        }
        eprintln!("skinfit: interrupted, no output written");
        std::process::exit(130);
    });
}

/// Checks that `output` can be written for `input` before any work is done: not the input
/// itself, its directory exists, and it does not exist unless `force`.
pub fn check_output(input: &Path, output: &Path, force: bool) -> Result<()> {
    if let (Ok(a), Ok(b)) = (input.canonicalize(), output.canonicalize()) {
        if a == b {
            return Err(Error::Usage(format!(
                "output {} is the input: skinfit never writes over its input",
                output.display()
            )));
        }
    }
    let dir = parent_dir(output);
    if !dir.is_dir() {
        return Err(Error::Usage(format!(
            "output directory {} does not exist",
            dir.display()
        )));
    }
    if output.exists() && !force {
        return Err(Error::Usage(format!(
            "{} exists; pass --force to overwrite it",
            output.display()
        )));
    }
    Ok(())
}

/// A file being written: bytes go to a temporary file in the target's directory, which
/// becomes the target only on [`PendingFile::commit`]. Dropping it removes the temporary.
pub struct PendingFile {
    /// `None` once committed.
    temp: Option<tempfile::NamedTempFile>,
    target: PathBuf,
}

impl PendingFile {
    /// Writes `bytes` to a temporary beside `target` and syncs it to disk.
    pub fn write(target: &Path, bytes: &[u8]) -> Result<Self> {
        let dir = parent_dir(target);
        let mut builder = tempfile::Builder::new();
        builder.prefix(".skinfit-").suffix(".tmp");
        // a temporary is private (0600) by default; the output should get the usual
        // permissions of a new file (0666 less the umask), as any other tool's output does
        #[cfg(unix)]
        builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
        let mut temp = builder.tempfile_in(dir).map_err(|e| Error::io(target, e))?;
        IN_FLIGHT
            .lock()
            .map_err(|_| Error::Internal("poisoned lock".into()))?
            .push(temp.path().to_path_buf());
        temp.write_all(bytes)
            .and_then(|_| temp.as_file().sync_all())
            .map_err(|e| Error::io(target, e))?;
        Ok(Self {
            temp: Some(temp),
            target: target.to_path_buf(),
        })
    }

    /// The temporary file's path (complete, not yet in place).
    pub fn path(&self) -> &Path {
        self.temp.as_ref().map(|t| t.path()).unwrap_or(&self.target)
    }

    /// Renames the temporary into place; without `force`, fails if the target appeared.
    pub fn commit(mut self, force: bool) -> Result<()> {
        let Some(temp) = self.temp.take() else {
            return Ok(());
        };
        let tmp = temp.path().to_path_buf();
        let result = if force {
            temp.persist(&self.target).map(|_| ())
        } else {
            temp.persist_noclobber(&self.target).map(|_| ())
        };
        forget_in_flight(&tmp);
        result.map_err(|e| Error::io(&self.target, e.error))
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        if let Some(t) = &self.temp {
            forget_in_flight(t.path());
        }
    }
}

fn forget_in_flight(p: &Path) {
    if let Ok(mut files) = IN_FLIGHT.lock() {
        files.retain(|f| f != p);
    }
}

/// The directory a path lives in ("." for a bare file name).
fn parent_dir(p: &Path) -> &Path {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}
