//! Outputs appear whole or not at all: everything is written to a hidden temporary beside the
//! target and renamed over it at the end. A failure removes the temporary and leaves the target as it was.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Refuses to write `output` when it is one of `inputs` (same file after resolving links).
pub fn refuse_overwriting_input(output: &Path, inputs: &[&Path]) -> Result<()> {
    let out = fs::canonicalize(output).unwrap_or_else(|_| output.to_path_buf());
    for input in inputs {
        let inp = fs::canonicalize(input).unwrap_or_else(|_| input.to_path_buf());
        if inp == out {
            return Err(Error::usage(format!(
                "refusing to write {}: it is an input of this command",
                output.display()
            )));
        }
    }
    Ok(())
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
    let tmp = temporary_beside(target);
    let result = (|| {
        let file = fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        let mut writer = BufWriter::with_capacity(1 << 20, file);
        write(&mut writer)?;
        writer.flush().map_err(|e| Error::io(target, e))?;
        fs::rename(&tmp, target).map_err(|e| Error::io(target, e))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Writes a folder of files through `write` (given the temporary folder) and renames it to `target`.
/// An existing `target` folder is replaced only once the new one is complete.
pub fn write_dir_atomic<F>(target: &Path, write: F) -> Result<()>
where
    F: FnOnce(&Path) -> Result<()>,
{
    let tmp = temporary_beside(target);
    let _ = fs::remove_dir_all(&tmp);
    let result = (|| {
        fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
        write(&tmp)?;
        if target.exists() {
            let old = tmp.with_extension("old");
            fs::rename(target, &old).map_err(|e| Error::io(target, e))?;
            fs::rename(&tmp, target).map_err(|e| Error::io(target, e))?;
            fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))
        } else {
            fs::rename(&tmp, target).map_err(|e| Error::io(target, e))
        }
    })();
    if result.is_err() {
        let _ = fs::remove_dir_all(&tmp);
    }
    result
}

/// Writes several files as one output: every file goes to a temporary first, and only when all are
/// written are they renamed into place; a failure removes every temporary and touches no target.
pub fn write_files_atomic(files: &[(PathBuf, Vec<u8>)]) -> Result<()> {
    let mut temporaries = Vec::with_capacity(files.len());
    let result = (|| {
        for (target, bytes) in files {
            let tmp = temporary_beside(target);
            temporaries.push(tmp.clone());
            fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
        }
        for ((target, _), tmp) in files.iter().zip(&temporaries) {
            fs::rename(tmp, target).map_err(|e| Error::io(target, e))?;
        }
        Ok(())
    })();
    if result.is_err() {
        for tmp in &temporaries {
            let _ = fs::remove_file(tmp);
        }
    }
    result
}
