//! The frozen ViTs' features kept beside the dataset between runs: a run attaches each shared
//! cache of its policy to a file in the dataset's hidden `.stereopolicy-features/` folder (a
//! single-file dataset, as robomimic's, gets `.<name>.stereopolicy-features/` beside it; hidden
//! entries do not count in the dataset's fingerprint), starts with the features an earlier run
//! on the same images and weights computed, and writes what it added when it ends. The files are
//! derived data: one that cannot be read or written is reported and the run goes on without it.

use std::path::{Path, PathBuf};

use sp_policy::DiffusionPolicy;
use sp_policy::encoder::feature_cache::SharedFeatureCache;

/// Where the features of the dataset at `root` are kept.
fn folder(root: &Path) -> PathBuf {
    if root.is_file() {
        let name = root
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        root.with_file_name(format!(".{name}.stereopolicy-features"))
    } else {
        root.join(".stereopolicy-features")
    }
}

/// The policy's shared caches, each attached to its file for the dataset at `root` (what it
/// read said on stderr).
pub fn attach(policy: &DiffusionPolicy, root: &Path) -> Vec<SharedFeatureCache> {
    let caches = policy.shared_feature_caches();
    let dir = folder(root);
    for shared in &caches {
        let file = shared.file_in(&dir);
        let path = file.path.display().to_string();
        match shared.cache.attach(file) {
            Ok(0) => {}
            Ok(n) => eprintln!("feature cache {path}: {n} images' features from an earlier run"),
            Err(e) => eprintln!("warning: {e}; it is rebuilt"),
        }
    }
    caches
}

/// Writes what the caches gained to their files (stderr says what was written).
pub fn persist(caches: &[SharedFeatureCache]) {
    for shared in caches {
        match shared.cache.persist() {
            Ok(Some((path, n))) => eprintln!("feature cache {}: {n} images kept", path.display()),
            Ok(None) => {}
            Err(e) => eprintln!(
                "warning: the {} features were not kept: {:#}",
                shared.name,
                anyhow::Error::new(e)
            ),
        }
    }
}
