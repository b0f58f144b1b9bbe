//! A dataset's fingerprint: SHA-256 over every file of its folder (relative path and contents,
//! in path order; hidden entries such as staging folders are skipped), so a recipe can tell
//! whether the data it was written for is the data it is given.

use std::io::Read;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::DataError;

/// The fingerprint of the dataset folder (or single file, as robomimic's) `root`, as 64 hex
/// digits.
pub fn fingerprint(root: &Path) -> Result<String, DataError> {
    let mut files = Vec::new();
    if root.is_file() {
        // One file: its contents under an empty relative name.
        files.push(PathBuf::new());
    } else {
        collect_files(root, root, &mut files)?;
    }
    files.sort();
    let mut hasher = Sha256::new();
    let mut buffer = vec![0u8; 1 << 20];
    for relative in files {
        let path = if relative.as_os_str().is_empty() {
            root.to_path_buf()
        } else {
            root.join(&relative)
        };
        hasher.update(relative.to_string_lossy().as_bytes());
        hasher.update([0]);
        let mut file = std::fs::File::open(&path).map_err(DataError::io(&path))?;
        loop {
            let n = file.read(&mut buffer).map_err(DataError::io(&path))?;
            if n == 0 {
                break;
            }
            hasher.update(&buffer[..n]);
        }
        hasher.update([0]);
    }
    Ok(hasher.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

fn collect_files(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), DataError> {
    for entry in std::fs::read_dir(dir).map_err(DataError::io(dir))? {
        let path = entry.map_err(DataError::io(dir))?.path();
        if path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        {
            continue;
        }
        if path.is_dir() {
            collect_files(root, &path, out)?;
        } else if let Ok(relative) = path.strip_prefix(root) {
            out.push(relative.to_path_buf());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn any_changed_byte_or_name_changes_the_fingerprint() {
        let root = std::env::temp_dir().join(format!("sp-fingerprint-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(root.join("meta")).unwrap();
        std::fs::write(root.join("meta/info.json"), b"{}").unwrap();
        std::fs::write(root.join("data.parquet"), b"abc").unwrap();
        let first = fingerprint(&root).unwrap();
        assert_eq!(first.len(), 64);
        std::fs::create_dir_all(root.join(".staging")).unwrap();
        std::fs::write(root.join(".staging/x"), b"ignored").unwrap();
        assert_eq!(fingerprint(&root).unwrap(), first, "hidden entries do not count");
        std::fs::write(root.join("data.parquet"), b"abd").unwrap();
        let changed = fingerprint(&root).unwrap();
        assert_ne!(changed, first);
        std::fs::rename(root.join("data.parquet"), root.join("data2.parquet")).unwrap();
        assert_ne!(fingerprint(&root).unwrap(), changed);
        let file = root.join("data2.parquet");
        let of_file = fingerprint(&file).unwrap();
        std::fs::write(&file, b"abe").unwrap();
        assert_ne!(
            fingerprint(&file).unwrap(),
            of_file,
            "a single file's contents count"
        );
        std::fs::remove_dir_all(&root).unwrap();
    }
}
