//! Outputs appear whole or not at all: everything is written to a hidden temporary beside the
//! target and renamed over it at the end. A failure removes the temporary and leaves the target as it was.
//!
//! Every temporary is tracked while it exists (`Temporary`), so that a process stopped by a signal
//! removes them all (`remove_temporaries`, from `cli::signals`); renames into place run under the
//! same lock (`commit`), so a stop lands either before an output is in place or after it is whole.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// The temporaries alive in this process (path, is a folder).
static TEMPORARIES: Mutex<Vec<(PathBuf, bool)>> = Mutex::new(Vec::new());

fn temporaries() -> MutexGuard<'static, Vec<(PathBuf, bool)>> {
    TEMPORARIES.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A temporary path, tracked until dropped.
pub struct Temporary {
    pub path: PathBuf,
}

impl Temporary {
    pub fn track(path: PathBuf, is_folder: bool) -> Self {
        track(path.clone(), is_folder);
        Temporary { path }
    }
}

impl Drop for Temporary {
    fn drop(&mut self) {
        untrack(&self.path);
    }
}

/// Tracks a temporary written elsewhere (the Python writers), until `untrack`.
pub fn track(path: PathBuf, is_folder: bool) {
    temporaries().push((path, is_folder));
}

pub fn untrack(path: &Path) {
    temporaries().retain(|(p, _)| p != path);
}

/// Runs `renames` (temporaries into place) so that `remove_temporaries` cannot interleave.
pub fn commit<R>(renames: impl FnOnce() -> R) -> R {
    let _held = temporaries();
    renames()
}

/// Removes every tracked temporary, and the files a writer made beside one under its name (pxr
/// saves through a temporary of its own named after the target). Then nothing can be committed:
/// the lock stays held until the process ends.
pub fn remove_temporaries() -> MutexGuard<'static, Vec<(PathBuf, bool)>> {
    let held = temporaries();
    for (path, is_folder) in held.iter() {
        // The writer keeps writing until the process ends: a folder can gain a file while it is
        // being removed, so removal is retried until the folder is gone.
        for _ in 0..100 {
            let _ = if *is_folder { fs::remove_dir_all(path) } else { fs::remove_file(path) };
            if fs::symlink_metadata(path).is_err() {
                break;
            }
        }
        let (Some(dir), Some(name)) = (path.parent(), path.file_name().and_then(|n| n.to_str())) else { continue };
        let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
        // pxr names its own temporary after the stem: `.weights.tmp-PID.usda` saves through
        // `.weights.tmp-PID.XXXXXX`. Only a stem that ends in our `tmp-PID` says whose it is.
        let stem = Path::new(name)
            .file_stem()
            .and_then(|s| s.to_str())
            .filter(|s| s.rsplit_once(".tmp-").is_some_and(|(_, pid)| !pid.is_empty() && pid.chars().all(|c| c.is_ascii_digit())))
            .map(|s| format!("{s}."));
        for entry in fs::read_dir(dir).into_iter().flatten().flatten() {
            // `name` then a non-digit: another process's `...tmp-PID` whose PID starts with ours is not ours.
            let beside = |n: &str| {
                n.strip_prefix(name).and_then(|rest| rest.chars().next()).is_some_and(|c| !c.is_ascii_digit())
                    || stem.as_deref().is_some_and(|s| n.starts_with(s))
            };
            if entry.file_name().to_str().is_some_and(beside) {
                let _ = fs::remove_file(entry.path()).or_else(|_| fs::remove_dir_all(entry.path()));
            }
        }
    }
    held
}

use crate::error::{Error, Result};

/// Refuses to write `output` when it is one of `inputs`: the same file after resolving links, or
/// the same inode (a hard link).
pub fn refuse_overwriting_input<P: AsRef<Path>>(output: &Path, inputs: &[P]) -> Result<()> {
    let out = fs::canonicalize(output).unwrap_or_else(|_| output.to_path_buf());
    let out_inode = inode(output);
    for input in inputs {
        let input = input.as_ref();
        let inp = fs::canonicalize(input).unwrap_or_else(|_| input.to_path_buf());
        if inp == out || (out_inode.is_some() && inode(input) == out_inode) {
            let through = if inp == out || input == output { String::new() } else { format!(" (the stage reads it as {})", input.display()) };
            return Err(Error::usage(format!("refusing to write {}: it is an input of this command{through}", output.display())));
        }
    }
    Ok(())
}

#[cfg(unix)]
fn inode(path: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

#[cfg(not(unix))]
fn inode(_path: &Path) -> Option<(u64, u64)> {
    None
}

/// An output that cannot be started names the output (not its temporary) and, for a missing
/// folder, says so.
fn create_error(target: &Path, tmp: &Path, e: std::io::Error) -> Error {
    let dir = tmp.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Error::usage(format!("cannot write {}: the folder {} does not exist", target.display(), dir.display()));
    }
    Error::io(target, e)
}

fn temporary_beside(target: &Path) -> PathBuf {
    let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let dir = target.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    dir.join(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes one file through `write` into a temporary and renames it to `target`.
pub fn write_file_atomic<F>(target: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<fs::File>) -> Result<()>,
{
    let tracked = Temporary::track(temporary_beside(target), false);
    let tmp = &tracked.path;
    let result = (|| {
        let file = fs::File::create(tmp).map_err(|e| create_error(target, tmp, e))?;
        let mut writer = BufWriter::with_capacity(1 << 20, file);
        write(&mut writer)?;
        writer.flush().map_err(|e| Error::io(target, e))?;
        commit(|| fs::rename(tmp, target)).map_err(|e| Error::io(target, e))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Writes a folder of files through `write` (given the temporary folder) and renames it to `target`.
/// An existing `target` folder is replaced only once the new one is complete, and only when every
/// entry in it is one `replaceable` allows (the files an earlier run of the writer made): the
/// check is made again once the old folder is moved aside, so a file that arrived meanwhile puts
/// the old folder back and fails the write, and the old folder's entries are then removed one by
/// one, never a whole tree.
pub fn write_dir_atomic<F>(target: &Path, replaceable: &dyn Fn(&Path) -> bool, write: F) -> Result<()>
where
    F: FnOnce(&Path) -> Result<()>,
{
    refuse_replacing(target, target, replaceable)?;
    let tracked = Temporary::track(temporary_beside(target), true);
    let tmp = tracked.path.as_path();
    let _ = fs::remove_dir_all(tmp);
    let result = (|| {
        fs::create_dir_all(tmp).map_err(|e| create_error(target, tmp, e))?;
        // A file that cannot be written is named as the output's, not the temporary folder's.
        write(tmp).map_err(|e| match e {
            Error::Io { path, source } => match path.strip_prefix(tmp) {
                Ok(inside) => Error::io(&target.join(inside), source),
                Err(_) => Error::Io { path, source },
            },
            other => other,
        })?;
        // The old folder and the new one swap under the lock: a stop sees the old or the new.
        commit(|| {
            if fs::symlink_metadata(target).is_ok() {
                let old = tmp.with_extension("old");
                fs::rename(target, &old).map_err(|e| Error::io(target, e))?;
                if let Err(e) = refuse_replacing(&old, target, replaceable) {
                    let _ = fs::rename(&old, target);
                    return Err(e);
                }
                fs::rename(tmp, target).map_err(|e| Error::io(target, e))?;
                for entry in fs::read_dir(&old).map_err(|e| Error::io(&old, e))? {
                    let entry = entry.map_err(|e| Error::io(&old, e))?;
                    fs::remove_file(entry.path()).map_err(|e| Error::io(&entry.path(), e))?;
                }
                fs::remove_dir(&old).map_err(|e| Error::io(&old, e))
            } else {
                fs::rename(tmp, target).map_err(|e| Error::io(target, e))
            }
        })
    })();
    if result.is_err() {
        let _ = fs::remove_dir_all(tmp);
    }
    result
}

/// Refuses to replace the folder `dir` (the output `target`, or it moved aside) unless every entry
/// in it is a file (not a link, not a folder) that `replaceable` allows; nothing there is fine.
fn refuse_replacing(dir: &Path, target: &Path, replaceable: &dyn Fn(&Path) -> bool) -> Result<()> {
    let Ok(meta) = fs::symlink_metadata(dir) else { return Ok(()) };
    if !meta.is_dir() {
        return Err(Error::usage(format!("{}: exists and is not a folder", target.display())));
    }
    for entry in fs::read_dir(dir).map_err(|e| Error::io(target, e))? {
        let entry = entry.map_err(|e| Error::io(target, e))?;
        let is_file = entry.file_type().map(|t| t.is_file()).unwrap_or(false);
        if !(is_file && replaceable(&entry.path())) {
            let shown = target.join(entry.file_name());
            return Err(Error::usage(format!(
                "{}: refusing to replace this folder: it holds {}, which this command did not write",
                target.display(),
                shown.display()
            )));
        }
    }
    Ok(())
}

/// Writes several files as one output: every file goes to a temporary first, and only when all are
/// written are they renamed into place; a failure removes every temporary and touches no target.
pub fn write_files_atomic(files: &[(PathBuf, Vec<u8>)]) -> Result<()> {
    let mut temporaries = Vec::with_capacity(files.len());
    let result = (|| {
        for (target, bytes) in files {
            // Kept before the write, so that one failing part-way (a full disk) is removed too.
            temporaries.push(Temporary::track(temporary_beside(target), false));
            let tmp = &temporaries[temporaries.len() - 1].path;
            fs::write(tmp, bytes).map_err(|e| create_error(target, tmp, e))?;
        }
        commit(|| {
            for ((target, _), tmp) in files.iter().zip(&temporaries) {
                fs::rename(&tmp.path, target).map_err(|e| Error::io(target, e))?;
            }
            Ok(())
        })
    })();
    if result.is_err() {
        for tmp in &temporaries {
            let _ = fs::remove_file(&tmp.path);
        }
    }
    result
}
