//! JSON Lines files (metrics, periodic evaluations), written whole and atomically: a reader
//! never sees half a file.

use std::path::Path;

use serde::Serialize;

/// Writes one JSON object per row to `path`, atomically.
pub fn write_atomically<T: Serialize>(path: &Path, rows: impl IntoIterator<Item = T>) -> anyhow::Result<()> {
    sp_io::write_file_atomically(path, |file| {
        for row in rows {
            serde_json::to_writer(&mut *file, &row)?;
            file.write_all(b"\n")?;
        }
        Ok(())
    })?;
    Ok(())
}
