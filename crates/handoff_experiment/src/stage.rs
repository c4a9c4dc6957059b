//! Stage caching: each stage's folder holds `stage.json` with a key computed from the stage's
//! typed inputs (its resolved config and its upstream stages' keys). A stage whose record
//! matches, and whose folder still holds every file later stages read, is skipped; one whose
//! inputs changed, or whose output was deleted, is run again, and so is everything downstream
//! of it, because downstream keys include its key.
use crate::error::{ExperimentError, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The record file of a finished stage, in its folder.
pub const RECORD_FILE: &str = "stage.json";

/// A stage's identity: where it writes, what its inputs hash to, and what it must leave there.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stage {
    /// The stage's output folder.
    pub dir: PathBuf,
    /// Hex digest of the stage's inputs.
    pub key: String,
    /// Files (relative to `dir`) that later stages or the report read.
    outputs: &'static [&'static str],
}

/// The record a finished stage leaves in its folder.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Record {
    key: String,
    inputs: serde_json::Value,
    seconds: f64,
}

/// The key of serializable stage inputs: FNV-1a of their compact JSON, as 16 hex digits.
pub fn key_of(inputs: &impl Serialize) -> std::result::Result<String, serde_json::Error> {
    let text = serde_json::to_string(inputs)?;
    Ok(format!("{:016x}", fnv1a(text.as_bytes())))
}

impl Stage {
    /// A stage in `dir` whose inputs are `inputs` (typed, upstream keys included) and that
    /// leaves `outputs`; also returns the inputs as JSON for its record.
    pub fn new(
        dir: PathBuf,
        inputs: &impl Serialize,
        outputs: &'static [&'static str],
    ) -> Result<(Stage, serde_json::Value)> {
        let record = |e: serde_json::Error| ExperimentError::Record {
            path: dir.join(RECORD_FILE),
            reason: format!("stage inputs: {e}"),
        };
        let value = serde_json::to_value(inputs).map_err(record)?;
        let key = key_of(inputs).map_err(record)?;
        let stage = Stage { dir, key, outputs };
        Ok((stage, value))
    }

    fn record_path(&self) -> PathBuf {
        self.dir.join(RECORD_FILE)
    }

    /// The record of the stage finished with these inputs, if its folder holds one.
    fn current_record(&self) -> Option<Record> {
        let text = std::fs::read_to_string(self.record_path()).ok()?;
        serde_json::from_str::<Record>(&text)
            .ok()
            .filter(|r| r.key == self.key)
    }

    /// Whether the stage already finished with these inputs and its outputs are all there.
    pub fn is_done(&self) -> bool {
        self.current_record().is_some() && self.missing_outputs().is_empty()
    }

    /// The seconds the stage took when it ran with these inputs, from its record (`None`
    /// without one).
    pub fn recorded_seconds(&self) -> Option<f64> {
        self.current_record().map(|r| r.seconds)
    }

    /// The outputs the folder lacks.
    pub fn missing_outputs(&self) -> Vec<&'static str> {
        self.outputs
            .iter()
            .copied()
            .filter(|f| !self.dir.join(f).exists())
            .collect()
    }

    /// Records the stage as finished (atomically) and clears its started note; every output
    /// must be there.
    pub fn mark_done(&self, inputs: serde_json::Value, seconds: f64) -> Result<()> {
        let path = self.record_path();
        let missing = self.missing_outputs();
        if !missing.is_empty() {
            return Err(ExperimentError::Record {
                path,
                reason: format!("the stage finished without writing {}", missing.join(", ")),
            });
        }
        let record = Record {
            key: self.key.clone(),
            inputs,
            seconds,
        };
        let text = serde_json::to_string_pretty(&record).map_err(|e| ExperimentError::Record {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        handoff_core::media::write_atomic(&path, text.as_bytes())?;
        let pending = self.pending_path()?;
        match std::fs::remove_file(&pending) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(source) => Err(ExperimentError::Io {
                path: pending,
                source,
            }),
        }
    }

    fn pending_path(&self) -> Result<PathBuf> {
        Ok(handoff_core::output::sibling(&self.dir, "pending")?)
    }

    /// Notes that the stage has started with these inputs, so an interrupted run can resume it.
    pub fn mark_started(&self) -> Result<()> {
        handoff_core::media::write_atomic(&self.pending_path()?, self.key.as_bytes())?;
        Ok(())
    }

    /// Whether an earlier, unfinished run of this stage started with the same inputs.
    pub fn was_started(&self) -> Result<bool> {
        let pending = self.pending_path()?;
        Ok(std::fs::read_to_string(pending).is_ok_and(|k| k == self.key) && self.dir.exists())
    }

    /// A path inside the stage folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

/// 64-bit FNV-1a, which stage keys hash with (handoff_core's).
pub use handoff_core::hash::fnv1a;

/// Reads a JSON record written by an earlier stage.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Io {
        path: path.into(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| ExperimentError::Record {
        path: path.into(),
        reason: e.to_string(),
    })
}

/// Writes a JSON record atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| ExperimentError::Record {
        path: path.into(),
        reason: e.to_string(),
    })?;
    handoff_core::media::write_atomic(path, text.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Inputs {
        stage: &'static str,
        seed: u64,
    }

    const OUTPUTS: &[&str] = &["out.txt"];

    fn stage(dir: &Path, seed: u64) -> (Stage, serde_json::Value) {
        Stage::new(
            dir.join("s"),
            &Inputs {
                stage: "collect",
                seed,
            },
            OUTPUTS,
        )
        .unwrap()
    }

    #[test]
    fn stage_is_done_only_with_the_same_inputs_and_its_outputs() {
        let dir = tempfile::tempdir().unwrap();
        let (a, inputs) = stage(dir.path(), 1);
        assert!(!a.is_done());
        std::fs::create_dir_all(&a.dir).unwrap();
        let err = a.mark_done(inputs.clone(), 0.5).unwrap_err().to_string();
        assert!(err.contains("out.txt"), "{err}");
        std::fs::write(a.path("out.txt"), "x").unwrap();
        a.mark_done(inputs, 0.5).unwrap();
        assert!(a.is_done());
        let (b, _) = stage(dir.path(), 2);
        assert!(!b.is_done());
        std::fs::remove_file(a.path("out.txt")).unwrap();
        assert!(
            !a.is_done(),
            "a deleted output is not reported from the cache"
        );
        assert!(!a.was_started().unwrap());
        a.mark_started().unwrap();
        assert!(a.was_started().unwrap());
        assert!(!b.was_started().unwrap());
        std::fs::write(a.path("out.txt"), "x").unwrap();
        a.mark_done(serde_json::Value::Null, 0.5).unwrap();
        assert!(!a.was_started().unwrap(), "a finished stage is not resumed");
    }

    #[test]
    fn stage_keys_hash_the_compact_json_of_the_inputs() {
        let inputs = Inputs {
            stage: "collect",
            seed: 1,
        };
        let json = r#"{"stage":"collect","seed":1}"#;
        assert_eq!(serde_json::to_string(&inputs).unwrap(), json);
        assert_eq!(
            key_of(&inputs).unwrap(),
            format!("{:016x}", fnv1a(json.as_bytes()))
        );
        assert_ne!(
            key_of(&inputs).unwrap(),
            key_of(&Inputs { seed: 2, ..inputs }).unwrap()
        );
    }
}
