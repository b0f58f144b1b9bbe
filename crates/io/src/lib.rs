//! Atomic writes: a reader, or a run resumed after a kill, never sees half a file or half a
//! folder. Files are written to a `.partial` sibling, synced and renamed over the target (one
//! rename). Folders are filled in a hidden staging sibling; replacing an existing target takes
//! two renames (the old one aside to `.<name>.old-<pid>`, the staged one in), so a kill between
//! them leaves the complete old folder aside, which [`recover_dir`] puts back. An interrupted
//! write never leaves something at the target that looks complete but is not.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// A file or folder that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}")]
pub struct WriteError {
    pub path: PathBuf,
    #[source]
    pub source: io::Error,
}

fn at(path: &Path) -> impl FnOnce(io::Error) -> WriteError + '_ {
    move |source| WriteError {
        path: path.to_path_buf(),
        source,
    }
}

/// `path`'s folder and name, refusing a path without a name.
fn split(path: &Path) -> Result<(PathBuf, String), WriteError> {
    let name = path.file_name().ok_or_else(|| WriteError {
        path: path.to_path_buf(),
        source: io::Error::new(io::ErrorKind::InvalidInput, "has no file name"),
    })?;
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    Ok((parent, name.to_string_lossy().into_owned()))
}

/// Writes the file `path` whole: `fill` writes into `.<name>.partial`, which is synced and
/// renamed over `path`. The parent folder is created if needed.
pub fn write_file_atomically(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<(), WriteError> {
    let (parent, name) = split(path)?;
    fs::create_dir_all(&parent).map_err(at(&parent))?;
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let write = || -> io::Result<()> {
        let mut file = io::BufWriter::new(fs::File::create(&tmp)?);
        fill(&mut file)?;
        file.into_inner()
            .map_err(io::IntoInnerError::into_error)?
            .sync_all()
    };
    if let Err(source) = write() {
        let _ = fs::remove_file(&tmp);
        return Err(WriteError { path: tmp, source });
    }
    if let Err(source) = fs::rename(&tmp, path) {
        let _ = fs::remove_file(&tmp);
        return Err(WriteError {
            path: path.to_path_buf(),
            source,
        });
    }
    sync_dir(&parent)
}

/// Makes a rename in `dir` durable.
fn sync_dir(dir: &Path) -> Result<(), WriteError> {
    fs::File::open(dir).and_then(|d| d.sync_all()).map_err(at(dir))
}

/// Puts back a folder that a killed replacement left aside: when `target` is missing and a
/// complete `.<name>.old-<pid>` sibling exists (the newest, if several), it is renamed to
/// `target` and its old path returned. When `target` exists, folders set aside are stale and
/// removed, as are leftover staging folders of dead writers.
pub fn recover_dir(target: &Path) -> Result<Option<PathBuf>, WriteError> {
    let (parent, name) = split(target)?;
    let Ok(entries) = fs::read_dir(&parent) else {
        return Ok(None);
    };
    let mut aside = Vec::new();
    for entry in entries.flatten() {
        let file = entry.file_name().to_string_lossy().into_owned();
        if file.starts_with(&format!(".{name}.old-")) {
            let modified = entry.metadata().and_then(|m| m.modified()).ok();
            aside.push((modified, entry.path()));
        } else if file.starts_with(&format!(".{name}.partial-"))
            && !file.ends_with(&std::process::id().to_string())
        {
            let _ = fs::remove_dir_all(entry.path()).or_else(|_| fs::remove_file(entry.path()));
        }
    }
    if target.exists() {
        // The replacement finished; what it set aside is stale.
        for (_, old) in aside {
            let _ = fs::remove_dir_all(old);
        }
        return Ok(None);
    }
    aside.sort();
    let Some((_, newest)) = aside.pop() else {
        return Ok(None);
    };
    fs::rename(&newest, target).map_err(at(target))?;
    sync_dir(&parent)?;
    Ok(Some(newest))
}

/// Writes `bytes` as the file `path`, atomically.
pub fn write_bytes_atomically(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    write_file_atomically(path, |w| w.write_all(bytes))
}

/// A folder being filled in a hidden staging sibling of its target, put in place by
/// [`StagedDir::commit`]. Dropped without a commit, the staging folder stays for inspection (it
/// is removed by the next staging of the same target by this process id).
#[derive(Debug)]
pub struct StagedDir {
    staging: PathBuf,
    target: PathBuf,
}

impl StagedDir {
    /// A fresh, empty staging folder `.<name>.partial-<pid>` beside `target`.
    pub fn new(target: &Path) -> Result<Self, WriteError> {
        let (parent, name) = split(target)?;
        fs::create_dir_all(&parent).map_err(at(&parent))?;
        let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if staging.exists() {
            fs::remove_dir_all(&staging).map_err(at(&staging))?;
        }
        fs::create_dir(&staging).map_err(at(&staging))?;
        Ok(Self {
            staging,
            target: target.to_path_buf(),
        })
    }

    /// Where to write the folder's contents.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Syncs every file and replaces the target with the staged folder; returns the target.
    pub fn commit(self) -> Result<PathBuf, WriteError> {
        sync_tree(&self.staging)?;
        let (parent, name) = split(&self.target)?;
        let old = parent.join(format!(".{name}.old-{}", std::process::id()));
        if self.target.exists() {
            let _ = fs::remove_dir_all(&old);
            fs::rename(&self.target, &old).map_err(at(&self.target))?;
        }
        if let Err(source) = fs::rename(&self.staging, &self.target) {
            // Put the old folder back rather than leave none.
            let _ = fs::rename(&old, &self.target);
            return Err(WriteError {
                path: self.target.clone(),
                source,
            });
        }
        sync_dir(&parent)?;
        let _ = fs::remove_dir_all(&old);
        Ok(self.target)
    }

    /// As [`Self::commit`], for a target that must not exist: refuses (and keeps the staged
    /// folder) if something appeared there meanwhile, instead of replacing it.
    pub fn commit_new(self) -> Result<PathBuf, WriteError> {
        if self.target.exists() {
            return Err(WriteError {
                path: self.target.clone(),
                source: io::Error::new(
                    io::ErrorKind::AlreadyExists,
                    "appeared while it was being written",
                ),
            });
        }
        self.commit()
    }

    /// Removes the staging folder.
    pub fn discard(self) {
        let _ = fs::remove_dir_all(&self.staging);
    }
}

/// Writes the folder `dir` atomically: `fill` writes into a fresh staging sibling, which then
/// replaces `dir`. On an error from `fill` nothing changes and the staging folder is removed.
pub fn write_dir_atomically<E: From<WriteError>>(
    dir: &Path,
    fill: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    let staged = StagedDir::new(dir)?;
    if let Err(e) = fill(staged.path()) {
        staged.discard();
        return Err(e);
    }
    staged.commit()?;
    Ok(())
}

/// Syncs every file below `dir` to disk.
fn sync_tree(dir: &Path) -> Result<(), WriteError> {
    for entry in fs::read_dir(dir).map_err(at(dir))? {
        let path = entry.map_err(at(dir))?.path();
        if path.is_dir() {
            sync_tree(&path)?;
        } else {
            fs::File::open(&path)
                .and_then(|f| f.sync_all())
                .map_err(at(&path))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("sp-io-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_failed_file_write_leaves_the_old_file_and_no_partial() {
        let dir = scratch("file");
        let path = dir.join("rows.jsonl");
        write_bytes_atomically(&path, b"old").unwrap();
        let err = write_file_atomically(&path, |w| {
            w.write_all(b"half")?;
            Err(io::Error::other("killed"))
        })
        .unwrap_err();
        assert!(err.to_string().contains(".rows.jsonl.partial-"), "{err}");
        assert_eq!(fs::read(&path).unwrap(), b"old");
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 1);
        write_bytes_atomically(&path, b"new").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"new");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_folder_is_replaced_whole_or_not_at_all() {
        let dir = scratch("dir");
        let target = dir.join("state");
        let fill = |text: &'static str| {
            move |tmp: &Path| -> Result<(), WriteError> {
                fs::create_dir(tmp.join("policy")).map_err(at(tmp))?;
                write_bytes_atomically(&tmp.join("policy/weights"), text.as_bytes())
            }
        };
        write_dir_atomically(&target, fill("first")).unwrap();
        let failed: Result<(), WriteError> = write_dir_atomically(&target, |tmp| {
            fill("second")(tmp)?;
            Err(WriteError {
                path: tmp.to_path_buf(),
                source: io::Error::other("killed"),
            })
        });
        assert!(failed.is_err());
        assert_eq!(fs::read(target.join("policy/weights")).unwrap(), b"first");
        write_dir_atomically(&target, fill("second")).unwrap();
        assert_eq!(fs::read(target.join("policy/weights")).unwrap(), b"second");
        let names: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["state"], "no staging or old folder is left");
        fs::remove_dir_all(&dir).unwrap();
    }

    /// A kill between the two renames of a replacement leaves the old folder aside: recovery
    /// puts it back, removes a dead writer's staging, and, once the target exists, treats
    /// folders set aside as stale.
    #[test]
    fn a_folder_left_aside_by_a_kill_is_recovered() {
        let dir = scratch("recover");
        let target = dir.join("state");
        let aside = dir.join(".state.old-4242");
        fs::create_dir_all(&aside).unwrap();
        write_bytes_atomically(&aside.join("step"), b"10").unwrap();
        fs::create_dir_all(dir.join(".state.partial-4242")).unwrap();
        assert_eq!(recover_dir(&target).unwrap(), Some(aside));
        assert_eq!(fs::read(target.join("step")).unwrap(), b"10");
        assert!(
            !dir.join(".state.partial-4242").exists(),
            "a dead writer's staging is removed"
        );
        fs::create_dir_all(dir.join(".state.old-4243")).unwrap();
        assert_eq!(recover_dir(&target).unwrap(), None);
        assert!(
            !dir.join(".state.old-4243").exists(),
            "stale once the target exists"
        );
        // A target that appears meanwhile is not replaced by a new folder.
        let staged = StagedDir::new(&target).unwrap();
        assert!(staged.commit_new().is_err());
        assert_eq!(fs::read(target.join("step")).unwrap(), b"10");
        fs::remove_dir_all(&dir).unwrap();
    }
}
