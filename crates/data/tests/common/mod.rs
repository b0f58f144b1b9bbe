//! Helpers shared by the dataset tests: scratch folders and parquet rewrites.
#![allow(clippy::unwrap_used, dead_code)] // a failing unwrap is a failing test

use std::path::Path;

use arrow_array::{Array, ArrayRef, RecordBatch};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

/// A fresh folder under the system temp dir, removed with its contents when the test ends
/// (passing or failing).
pub struct Scratch(std::path::PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn tmp(name: &str) -> Scratch {
    let dir = std::env::temp_dir().join(format!("sp-data-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    Scratch(dir)
}

/// Rewrites parquet file `relative` of a dataset with arrow (not our writer): `edit` gets each
/// column by name and returns its replacement (or the column itself).
pub fn rewrite_parquet(root: &Path, relative: &str, edit: &ColumnEdit) {
    let path = root.join(relative);
    let batch = read_parquet(&path);
    let schema = batch.schema();
    let columns: Vec<ArrayRef> = schema
        .fields()
        .iter()
        .zip(batch.columns())
        .map(|(field, column)| edit(field.name(), column))
        .collect();
    let batch = RecordBatch::try_new(schema.clone(), columns).unwrap();
    let mut writer = ArrowWriter::try_new(std::fs::File::create(&path).unwrap(), schema, None).unwrap();
    writer.write(&batch).unwrap();
    writer.close().unwrap();
}

/// All rows of a parquet file as one batch.
pub fn read_parquet(path: &Path) -> RecordBatch {
    let file = std::fs::File::open(path).unwrap();
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .build()
        .unwrap();
    let batches: Vec<RecordBatch> = reader.map(Result::unwrap).collect();
    arrow_select_concat(&batches[0].schema(), &batches)
}

/// One batch of all `batches` (the reader hands out batches of 1024 rows).
fn arrow_select_concat(
    schema: &std::sync::Arc<arrow_schema::Schema>,
    batches: &[RecordBatch],
) -> RecordBatch {
    let columns = (0..schema.fields().len())
        .map(|c| {
            let parts: Vec<&dyn Array> = batches.iter().map(|b| b.column(c).as_ref()).collect();
            arrow_select::concat::concat(&parts).unwrap()
        })
        .collect();
    RecordBatch::try_new(schema.clone(), columns).unwrap()
}

/// What `rewrite_parquet` does to each column: (name, column) -> the column to write.
pub type ColumnEdit = dyn Fn(&str, &ArrayRef) -> ArrayRef;
