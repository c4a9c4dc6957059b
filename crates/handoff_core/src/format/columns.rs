//! Arrow column builders and typed column readers for the parquet files.
use crate::error::{CoreError, Result};
use arrow::array::{
    Array, ArrayRef, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Int64Array,
    ListBuilder, RecordBatch, StringArray, StringBuilder, StructArray,
};
use arrow::datatypes::{DataType, Field, Fields, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// The struct fields of a Hugging Face `Image` value.
pub fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

/// An image column: `struct<bytes: binary, path: string>` with null paths.
pub fn image_column(pngs: &[&[u8]]) -> ArrayRef {
    let bytes: ArrayRef = Arc::new(BinaryArray::from_vec(pngs.to_vec()));
    let paths: ArrayRef = Arc::new(StringArray::from(vec![None::<&str>; pngs.len()]));
    Arc::new(StructArray::new(image_fields(), vec![bytes, paths], None))
}

/// A fixed-size list column of `dim` floats per row.
pub fn f32_list_column(values: Vec<f32>, dim: usize) -> Result<ArrayRef> {
    let item = Arc::new(Field::new("item", DataType::Float32, true));
    let values: ArrayRef = Arc::new(Float32Array::from(values));
    FixedSizeListArray::try_new(item, dim as i32, values, None)
        .map(|a| Arc::new(a) as ArrayRef)
        .map_err(|source| CoreError::Arrow {
            path: "<in memory>".into(),
            source,
        })
}

/// An int64 column.
pub fn i64_column(values: Vec<i64>) -> ArrayRef {
    Arc::new(Int64Array::from(values))
}

/// A float32 column.
pub fn f32_column(values: Vec<f32>) -> ArrayRef {
    Arc::new(Float32Array::from(values))
}

/// A string column.
pub fn string_column(values: Vec<String>) -> ArrayRef {
    Arc::new(StringArray::from(values))
}

/// A nullable boolean column.
pub fn bool_column(values: Vec<Option<bool>>) -> ArrayRef {
    Arc::new(BooleanArray::from(values))
}

/// A `list<string>` column with one list per row.
pub fn string_list_column(rows: Vec<Vec<String>>) -> ArrayRef {
    let mut builder = ListBuilder::new(StringBuilder::new());
    for row in rows {
        for s in row {
            builder.values().append_value(s);
        }
        builder.append(true);
    }
    Arc::new(builder.finish())
}

/// Writes named columns to a parquet file, with optional schema metadata.
pub fn write_parquet(
    path: &Path,
    columns: Vec<(&str, ArrayRef)>,
    metadata: HashMap<String, String>,
) -> Result<()> {
    let fields: Vec<Field> = columns
        .iter()
        .map(|(n, a)| Field::new(*n, a.data_type().clone(), true))
        .collect();
    let schema = Arc::new(Schema::new_with_metadata(fields, metadata));
    let arrays = columns.into_iter().map(|(_, a)| a).collect();
    let arrow_err = |source| CoreError::Arrow {
        path: path.into(),
        source,
    };
    let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(arrow_err)?;
    let file = std::fs::File::create(path).map_err(|e| CoreError::io(path, e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build();
    let pq_err = |source| CoreError::Parquet {
        path: path.into(),
        source,
    };
    let mut writer = ArrowWriter::try_new(file, schema, Some(props)).map_err(pq_err)?;
    writer.write(&batch).map_err(pq_err)?;
    writer.close().map_err(pq_err)?;
    Ok(())
}

/// Reads a whole parquet file into record batches.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>> {
    let file = std::fs::File::open(path).map_err(|e| CoreError::io(path, e))?;
    let pq_err = |source| CoreError::Parquet {
        path: path.into(),
        source,
    };
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(pq_err)?
        .build()
        .map_err(pq_err)?;
    reader
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| CoreError::Parquet {
            path: path.into(),
            source: parquet::errors::ParquetError::ArrowError(e.to_string()),
        })
}

/// A typed view of one record batch that names its file in every error.
pub struct Columns<'a> {
    batch: &'a RecordBatch,
    path: &'a Path,
}

impl<'a> Columns<'a> {
    /// Wraps a batch read from `path`.
    pub fn new(batch: &'a RecordBatch, path: &'a Path) -> Self {
        Columns { batch, path }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.batch.num_rows()
    }

    /// Whether the column exists.
    pub fn has(&self, name: &str) -> bool {
        self.batch.column_by_name(name).is_some()
    }

    fn column(&self, name: &str) -> Result<&'a ArrayRef> {
        self.batch
            .column_by_name(name)
            .ok_or_else(|| CoreError::field(self.path, name, "column is missing"))
    }

    fn typed<T: Array + 'static>(&self, name: &str, expected: &str) -> Result<&'a T> {
        let col = self.column(name)?;
        if col.null_count() > 0 && expected != "struct" && expected != "bool" {
            return Err(CoreError::field(self.path, name, "column has null values"));
        }
        col.as_any().downcast_ref::<T>().ok_or_else(|| {
            CoreError::field(
                self.path,
                name,
                format!("expected {expected}, found {}", col.data_type()),
            )
        })
    }

    /// An int64 column.
    pub fn i64s(&self, name: &str) -> Result<&'a Int64Array> {
        self.typed(name, "int64")
    }

    /// A float32 column.
    pub fn f32s(&self, name: &str) -> Result<&'a Float32Array> {
        self.typed(name, "float32")
    }

    /// A string column.
    pub fn strings(&self, name: &str) -> Result<&'a StringArray> {
        self.typed(name, "string")
    }

    /// A nullable boolean column.
    pub fn bools(&self, name: &str) -> Result<&'a BooleanArray> {
        self.typed(name, "bool")
    }

    /// A fixed-size float list column, checked to have `dim` values a row; returns the flat values.
    pub fn f32_lists(&self, name: &str, dim: usize) -> Result<&'a Float32Array> {
        let list: &FixedSizeListArray = self.typed(name, "fixed_size_list<float32>")?;
        if list.value_length() as usize != dim {
            let reason = format!("expected {dim} values a row, found {}", list.value_length());
            return Err(CoreError::field(self.path, name, reason));
        }
        list.values()
            .as_any()
            .downcast_ref::<Float32Array>()
            .ok_or_else(|| {
                CoreError::field(
                    self.path,
                    name,
                    format!("expected float32 items, found {}", list.value_type()),
                )
            })
    }

    /// The first string of each row of a `list<string>` column.
    pub fn first_strings(&self, name: &str) -> Result<Vec<String>> {
        let list: &arrow::array::ListArray = self.typed(name, "list<string>")?;
        (0..list.len())
            .map(|i| {
                let row = list.value(i);
                let strings = row.as_any().downcast_ref::<StringArray>();
                match strings {
                    Some(s) if !s.is_empty() => Ok(s.value(0).to_string()),
                    _ => Err(CoreError::field(
                        self.path,
                        name,
                        format!("row {i} has no task string"),
                    )),
                }
            })
            .collect()
    }

    /// The PNG bytes of an image column.
    pub fn image_bytes(&self, name: &str) -> Result<&'a BinaryArray> {
        let s: &StructArray = self.typed(name, "struct")?;
        let bytes = s
            .column_by_name("bytes")
            .ok_or_else(|| CoreError::field(self.path, name, "image struct has no `bytes`"))?;
        if bytes.null_count() > 0 {
            return Err(CoreError::field(
                self.path,
                name,
                "image without bytes (external image paths are not supported)",
            ));
        }
        bytes
            .as_any()
            .downcast_ref::<BinaryArray>()
            .ok_or_else(|| CoreError::field(self.path, name, "image `bytes` is not binary"))
    }

    /// The path this batch was read from.
    pub fn path(&self) -> &'a Path {
        self.path
    }
}
