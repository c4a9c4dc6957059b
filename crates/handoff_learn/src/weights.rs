//! Final weights as safetensors with PyTorch names and layouts, written byte for byte the same
//! for the same weights.
use crate::error::{LearnError, Result};
use burn::module::Module;
use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use std::path::Path;

/// Writes the final weights with PyTorch names and layouts (atomically).
///
/// burn keeps the file's `__metadata__` in a hash map, so its order in the header changed from
/// run to run; the header is rewritten with every key in sorted order (same length, same data).
pub fn save_weights<M: Module>(model: &M, path: &Path) -> Result<()> {
    let mut store = SafetensorsStore::from_bytes(None).with_to_adapter(BurnToPyTorchAdapter);
    model
        .save_into(&mut store)
        .map_err(|e| LearnError::weights(path, e))?;
    let bytes = store
        .get_bytes()
        .map_err(|e| LearnError::weights(path, e))?;
    let bytes = with_sorted_header(bytes).map_err(|reason| LearnError::weights(path, reason))?;
    handoff_core::media::write_atomic(path, &bytes)?;
    Ok(())
}

/// Loads weights written by [`save_weights`] into `model` (every tensor must be present).
pub fn load_weights<M: Module>(mut model: M, path: &Path) -> Result<M> {
    if !path.exists() {
        return Err(LearnError::weights(path, "file not found"));
    }
    let mut store = SafetensorsStore::from_file(path).with_from_adapter(PyTorchToBurnAdapter);
    let result = model
        .load_from(&mut store)
        .map_err(|e| LearnError::weights(path, e))?;
    match result.missing.is_empty() && result.errors.is_empty() {
        true => Ok(model),
        false => Err(LearnError::weights(
            path,
            format!("missing {:?}, errors {:?}", result.missing, result.errors),
        )),
    }
}

/// A safetensors file (`u64` header length, JSON header padded with spaces, data) with its
/// header's keys sorted; offsets and data are unchanged.
fn with_sorted_header(mut bytes: Vec<u8>) -> std::result::Result<Vec<u8>, String> {
    let len_bytes: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or("shorter than a safetensors header")?;
    let len = usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|e| e.to_string())?;
    let header = bytes.get(8..8 + len).ok_or("header longer than the file")?;
    // serde_json's map is ordered by key (no `preserve_order`), so this sorts every level.
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|e| e.to_string())?;
    let mut sorted = serde_json::to_vec(&value).map_err(|e| e.to_string())?;
    if sorted.len() > len {
        return Err(format!(
            "sorted header is {} bytes, the original {len}",
            sorted.len()
        ));
    }
    sorted.resize(len, b' ');
    bytes[8..8 + len].copy_from_slice(&sorted);
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(header: &str, data: &[u8]) -> Vec<u8> {
        let mut out = (header.len() as u64).to_le_bytes().to_vec();
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(data);
        out
    }

    #[test]
    fn headers_in_any_key_order_become_the_same_bytes() {
        let a = r#"{"__metadata__":{"producer":"burn","format":"safetensors"},"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}}  "#;
        let b = r#"{"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"__metadata__":{"format":"safetensors","producer":"burn"}}  "#;
        let data = [1, 2, 3, 4];
        let (a, b) = (
            with_sorted_header(file(a, &data)).unwrap(),
            with_sorted_header(file(b, &data)).unwrap(),
        );
        assert_eq!(a, b);
        assert_eq!(&a[a.len() - 4..], &data);
        assert!(with_sorted_header(vec![1, 2]).is_err());
    }
}
