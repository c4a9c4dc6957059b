//! Stage caching: each stage's folder holds `stage.json` with a key computed from the stage's
//! inputs (its config and its upstream stages' keys). A stage whose record matches is skipped;
//! one whose inputs changed, or whose folder was deleted, is run again, and so is everything
//! downstream of it, because downstream keys include its key.
use crate::error::{ExperimentError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A stage's identity: where it writes and what its inputs hash to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stage {
    /// The stage's output folder.
    pub dir: PathBuf,
    /// Hex digest of the stage's inputs.
    pub key: String,
}

/// The record a finished stage leaves in its folder.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Record {
    key: String,
    inputs: serde_json::Value,
    seconds: f64,
}

impl Stage {
    /// A stage in `dir` whose inputs are `inputs` (any serializable description, upstream keys included).
    pub fn new(dir: PathBuf, inputs: &impl Serialize) -> Result<(Stage, serde_json::Value)> {
        let value = serde_json::to_value(inputs).map_err(|e| ExperimentError::Record {
            path: dir.clone(),
            reason: e.to_string(),
        })?;
        let key = format!("{:016x}", fnv1a(value.to_string().as_bytes()));
        Ok((Stage { dir, key }, value))
    }

    fn record_path(&self) -> PathBuf {
        self.dir.join("stage.json")
    }

    /// Whether the stage already finished with these inputs.
    pub fn is_done(&self) -> bool {
        let Ok(text) = std::fs::read_to_string(self.record_path()) else {
            return false;
        };
        serde_json::from_str::<Record>(&text).is_ok_and(|r| r.key == self.key)
    }

    /// Records the stage as finished (atomically).
    pub fn mark_done(&self, inputs: serde_json::Value, seconds: f64) -> Result<()> {
        let record = Record {
            key: self.key.clone(),
            inputs,
            seconds,
        };
        let path = self.record_path();
        let text = serde_json::to_string_pretty(&record).map_err(|e| ExperimentError::Record {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        handoff_core::media::write_atomic(&path, text.as_bytes())?;
        Ok(())
    }

    fn pending_path(&self) -> PathBuf {
        let name = self
            .dir
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        self.dir.with_file_name(format!(".{name}.pending"))
    }

    /// Notes that the stage has started with these inputs, so an interrupted run can resume it.
    pub fn mark_started(&self) -> Result<()> {
        handoff_core::media::write_atomic(&self.pending_path(), self.key.as_bytes())?;
        Ok(())
    }

    /// Whether an earlier, unfinished run of this stage started with the same inputs.
    pub fn was_started(&self) -> bool {
        std::fs::read_to_string(self.pending_path()).is_ok_and(|k| k == self.key)
            && self.dir.exists()
    }

    /// Clears a stale output folder before the stage runs again.
    pub fn clear(&self) -> Result<()> {
        if self.dir.exists() {
            std::fs::remove_dir_all(&self.dir).map_err(|source| ExperimentError::Io {
                path: self.dir.clone(),
                source,
            })?;
        }
        Ok(())
    }

    /// A path inside the stage folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

/// 64-bit FNV-1a: stable across platforms and Rust versions (unlike `DefaultHasher`).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A short hash of a file's bytes, so editing a config file invalidates the stages that used it.
pub fn file_digest(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|source| ExperimentError::Io {
        path: path.into(),
        source,
    })?;
    Ok(format!("{:016x}", fnv1a(&bytes)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_is_done_only_with_the_same_inputs() {
        let dir = tempfile::tempdir().unwrap();
        let (a, inputs) = Stage::new(dir.path().join("s"), &("collect", 1)).unwrap();
        assert!(!a.is_done());
        a.mark_done(inputs, 0.5).unwrap();
        assert!(a.is_done());
        let (b, _) = Stage::new(dir.path().join("s"), &("collect", 2)).unwrap();
        assert!(!b.is_done());
        a.clear().unwrap();
        assert!(!a.is_done());
        assert!(!a.was_started());
        a.mark_started().unwrap();
        std::fs::create_dir_all(&a.dir).unwrap();
        assert!(a.was_started());
        assert!(!b.was_started());
    }

    #[test]
    fn fnv_is_stable() {
        assert_eq!(fnv1a(b"handoff"), fnv1a(b"handoff"));
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
    }
}
