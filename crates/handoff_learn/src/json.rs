//! Reading and writing the JSON files of run folders and label reports.
use crate::error::{LearnError, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::Path;

/// Writes pretty JSON.
pub fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| LearnError::Json {
        path: path.to_path_buf(),
        source: e,
    })?;
    std::fs::write(path, text).map_err(|e| LearnError::io(path, e))
}

/// Reads JSON.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| LearnError::Json {
        path: path.to_path_buf(),
        source: e,
    })
}
