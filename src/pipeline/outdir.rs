//! The output directory: results are written into a staging directory beside it and moved
//! into place in one rename once the run has succeeded, so a failed run never leaves files that
//! look like results. An existing output directory must be empty or an earlier pipeline result
//! (it holds `report.json` written by the pipeline); anything else is refused untouched.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// What an earlier result's report.json starts its generator field with.
pub(crate) const GENERATOR: &str = "layermesh pipeline";

pub(crate) struct Staging {
    target: PathBuf,
    staging: PathBuf,
    committed: bool,
}

fn io(path: &Path, what: &str, e: std::io::Error) -> Error {
    Error::Io { path: path.display().to_string(), message: format!("{what}: {e}") }
}

/// True when `dir` holds a report.json the pipeline wrote.
fn is_pipeline_result(dir: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join("report.json")) else { return false };
    serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("generator").and_then(|g| g.as_str()).map(|g| g.starts_with(GENERATOR)))
        .unwrap_or(false)
}

impl Staging {
    pub(crate) fn new(target: &Path) -> Result<Staging> {
        if target.as_os_str().is_empty() {
            return Err(Error::InvalidArgument("the output directory name is empty".into()));
        }
        if target.exists() {
            if !target.is_dir() {
                return Err(Error::InvalidArgument(format!(
                    "{} exists and is not a directory",
                    target.display()
                )));
            }
            let empty = std::fs::read_dir(target)
                .map_err(|e| io(target, "cannot read directory", e))?
                .next()
                .is_none();
            if !empty && !is_pipeline_result(target) {
                return Err(Error::InvalidArgument(format!(
                    "{} exists, is not empty and is not an earlier pipeline result (no report.json of \
                     the pipeline); choose another output directory or empty it",
                    target.display()
                )));
            }
        }
        let name = target
            .file_name()
            .ok_or_else(|| Error::InvalidArgument(format!("{}: not a directory name", target.display())))?
            .to_string_lossy()
            .into_owned();
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent).map_err(|e| io(&parent, "cannot create directory", e))?;
        let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(|e| io(&staging, "cannot remove old staging", e))?;
        }
        std::fs::create_dir(&staging).map_err(|e| io(&staging, "cannot create directory", e))?;
        Ok(Staging { target: target.to_path_buf(), staging, committed: false })
    }

    pub(crate) fn path(&self) -> &Path {
        &self.staging
    }

    /// Moves the staged results into place (replacing an earlier result).
    pub(crate) fn commit(mut self) -> Result<()> {
        let old = self.staging.with_file_name(format!(
            "{}.old",
            self.staging.file_name().unwrap_or_default().to_string_lossy()
        ));
        let had_old = self.target.exists();
        if had_old {
            std::fs::rename(&self.target, &old).map_err(|e| io(&self.target, "cannot move aside", e))?;
        }
        if let Err(e) = std::fs::rename(&self.staging, &self.target) {
            if had_old {
                let _ = std::fs::rename(&old, &self.target);
            }
            return Err(io(&self.target, "cannot move the results into place", e));
        }
        self.committed = true;
        if had_old {
            let _ = std::fs::remove_dir_all(&old);
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}
