//! Reading columns of foreign parquet files whatever arrow type their writer chose
//! (`int64` or `int32`, `float32` or `float64`, fixed-size or variable lists).
use crate::error::{ImportError, Result};
use arrow::array::{
    Array, ArrayRef, AsArray, BinaryArray, FixedSizeListArray, LargeBinaryArray, ListArray,
    RecordBatch, StructArray,
};
use arrow::datatypes::{DataType, Float32Type, Float64Type, Int32Type, Int64Type};
use std::path::Path;

/// Every record batch of a parquet file.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>> {
    let file = std::fs::File::open(path).map_err(|e| ImportError::io(path, e))?;
    let unreadable = |e: &dyn std::fmt::Display| {
        ImportError::field(
            path,
            "parquet",
            format!("unreadable (truncated or corrupt?): {e}"),
        )
    };
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| unreadable(&e))?
        .build()
        .map_err(|e| unreadable(&e))?;
    reader
        .map(|batch| batch.map_err(|e| unreadable(&e)))
        .collect()
}

/// A named column of a batch, or an error listing what the file has.
pub fn column<'a>(batch: &'a RecordBatch, path: &Path, name: &str) -> Result<&'a ArrayRef> {
    batch.column_by_name(name).ok_or_else(|| {
        let names: Vec<String> = batch
            .schema()
            .fields()
            .iter()
            .map(|f| f.name().clone())
            .collect();
        ImportError::field(
            path,
            name,
            format!("no such column (the file has: {})", names.join(", ")),
        )
    })
}

/// A numeric column as `f64` (integers and floats of any width).
pub fn numbers(array: &ArrayRef, path: &Path, name: &str) -> Result<Vec<f64>> {
    let values: Vec<f64> = match array.data_type() {
        DataType::Int64 => array
            .as_primitive::<Int64Type>()
            .iter()
            .map(|v| v.map(|v| v as f64).unwrap_or(f64::NAN))
            .collect(),
        DataType::Int32 => array
            .as_primitive::<Int32Type>()
            .iter()
            .map(|v| v.map(f64::from).unwrap_or(f64::NAN))
            .collect(),
        DataType::Float64 => array
            .as_primitive::<Float64Type>()
            .iter()
            .map(|v| v.unwrap_or(f64::NAN))
            .collect(),
        DataType::Float32 => array
            .as_primitive::<Float32Type>()
            .iter()
            .map(|v| v.map(f64::from).unwrap_or(f64::NAN))
            .collect(),
        // A one-component list (LeRobot writes scalars of shape [1] this way sometimes).
        DataType::List(_) | DataType::FixedSizeList(_, _) => {
            return vectors(array, path, name)?
                .into_iter()
                .map(|v| first(v, path, name))
                .collect()
        }
        other => {
            return Err(ImportError::field(
                path,
                name,
                format!("holds {other}, not numbers"),
            ))
        }
    };
    Ok(values)
}

fn first(v: Vec<f64>, path: &Path, name: &str) -> Result<f64> {
    v.first()
        .copied()
        .ok_or_else(|| ImportError::field(path, name, "an empty list where a number belongs"))
}

/// A list column (fixed-size or not, `float32` or `float64` items) as one vector per row.
pub fn vectors(array: &ArrayRef, path: &Path, name: &str) -> Result<Vec<Vec<f64>>> {
    let rows: Vec<Option<ArrayRef>> = match array.data_type() {
        DataType::FixedSizeList(_, _) => {
            let list: &FixedSizeListArray = array.as_fixed_size_list();
            (0..list.len())
                .map(|i| list.is_valid(i).then(|| list.value(i)))
                .collect()
        }
        DataType::List(_) => {
            let list: &ListArray = array.as_list::<i32>();
            (0..list.len())
                .map(|i| list.is_valid(i).then(|| list.value(i)))
                .collect()
        }
        other => {
            return Err(ImportError::field(
                path,
                name,
                format!("holds {other}, not a list of numbers"),
            ))
        }
    };
    rows.into_iter()
        .map(|row| match row {
            Some(values) => numbers(&values, path, name),
            None => Err(ImportError::field(
                path,
                name,
                "a row holds no value (null)",
            )),
        })
        .collect()
}

/// An image column as LeRobot writes it (a struct of `bytes` and `path`) or plain binary:
/// the encoded bytes of each row.
pub fn image_bytes(array: &ArrayRef, path: &Path, name: &str) -> Result<Vec<Vec<u8>>> {
    let binary = match array.data_type() {
        DataType::Struct(_) => {
            let s: &StructArray = array.as_struct();
            s.column_by_name("bytes")
                .cloned()
                .ok_or_else(|| ImportError::field(path, name, "an image struct without `bytes`"))?
        }
        _ => array.clone(),
    };
    if let Some(b) = binary.as_any().downcast_ref::<BinaryArray>() {
        return Ok((0..b.len()).map(|i| b.value(i).to_vec()).collect());
    }
    if let Some(b) = binary.as_any().downcast_ref::<LargeBinaryArray>() {
        return Ok((0..b.len()).map(|i| b.value(i).to_vec()).collect());
    }
    Err(ImportError::field(
        path,
        name,
        format!("holds {}, not image bytes", binary.data_type()),
    ))
}

/// A string (or list-of-strings, first item) column.
pub fn strings(array: &ArrayRef, path: &Path, name: &str) -> Result<Vec<String>> {
    match array.data_type() {
        DataType::Utf8 => Ok(array
            .as_string::<i32>()
            .iter()
            .map(|s| s.unwrap_or("").to_string())
            .collect()),
        DataType::LargeUtf8 => Ok(array
            .as_string::<i64>()
            .iter()
            .map(|s| s.unwrap_or("").to_string())
            .collect()),
        DataType::List(_) => {
            let list: &ListArray = array.as_list::<i32>();
            (0..list.len())
                .map(|i| {
                    let items = strings(&list.value(i), path, name)?;
                    Ok(items.into_iter().next().unwrap_or_default())
                })
                .collect()
        }
        other => Err(ImportError::field(
            path,
            name,
            format!("holds {other}, not strings"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow::array::{Float32Array, Int32Array};
    use arrow::datatypes::Field;
    use std::sync::Arc;

    #[test]
    fn numbers_and_vectors_accept_the_types_writers_choose() {
        let ints: ArrayRef = Arc::new(Int32Array::from(vec![1, 2]));
        assert_eq!(numbers(&ints, Path::new("f"), "i").unwrap(), vec![1.0, 2.0]);
        let items = Arc::new(Float32Array::from(vec![0.5, 1.5, 2.5, 3.5]));
        let field = Arc::new(Field::new("item", DataType::Float32, true));
        let fixed: ArrayRef = Arc::new(FixedSizeListArray::new(field, 2, items, None));
        assert_eq!(
            vectors(&fixed, Path::new("f"), "a").unwrap(),
            vec![vec![0.5, 1.5], vec![2.5, 3.5]]
        );
        let err = vectors(&ints, Path::new("f.parquet"), "a")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("f.parquet") && err.contains("not a list"),
            "{err}"
        );
    }
}
