//! A dataset in memory, whatever its format on disk: what training, evaluation setup and the
//! study runner read. [`Dataset::open_mapped`] tells the formats apart by what `path` is: a
//! LeRobot v3 folder (`meta/info.json`) or a robomimic HDF5 file (`.hdf5` / `.h5`).

use std::path::{Path, PathBuf};

use crate::{DataError, DatasetSpec, Episode, LeRobotDataset, StereoMapping};

/// Where a [`Dataset`] was read from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DatasetFormat {
    /// A LeRobot dataset folder of this `codebase_version`.
    LeRobot { version: String },
    /// A robomimic HDF5 file.
    Robomimic,
}

impl std::fmt::Display for DatasetFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::LeRobot { version } => write!(f, "LeRobot {version}"),
            Self::Robomimic => write!(f, "robomimic HDF5"),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Dataset {
    /// The folder or file it was read from.
    pub root: PathBuf,
    pub format: DatasetFormat,
    pub spec: DatasetSpec,
    pub episodes: Vec<Episode>,
}

impl Dataset {
    /// Reads a dataset written in our key convention (as `collect` writes).
    pub fn open(path: &Path) -> Result<Self, DataError> {
        Self::open_mapped(path, &StereoMapping::default())
    }

    /// Reads the dataset at `path` with its stereo pairs named by `mapping`.
    pub fn open_mapped(path: &Path, mapping: &StereoMapping) -> Result<Self, DataError> {
        if path.join("meta/info.json").is_file() {
            return LeRobotDataset::open_mapped(path, mapping).map(Self::from);
        }
        let hdf5 = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("hdf5") || e.eq_ignore_ascii_case("h5"));
        if hdf5 && path.is_file() {
            #[cfg(feature = "robomimic")]
            return crate::robomimic::read(path, mapping);
            #[cfg(not(feature = "robomimic"))]
            return Err(DataError::format(
                path,
                "is an HDF5 file; this build has no robomimic support (build with the `robomimic` feature)",
            ));
        }
        if !path.exists() {
            return Err(DataError::format(path, "no such dataset folder or file"));
        }
        Err(DataError::format(
            path,
            "is neither a LeRobot dataset folder (no meta/info.json) nor a robomimic HDF5 file (.hdf5, .h5)",
        ))
    }

    /// The `<view>` of every stereo pair, in camera order.
    pub fn stereo_views(&self) -> Vec<String> {
        self.spec.stereo_views()
    }
}

impl From<LeRobotDataset> for Dataset {
    fn from(d: LeRobotDataset) -> Self {
        Self {
            root: d.root,
            format: DatasetFormat::LeRobot {
                version: d.info.codebase_version,
            },
            spec: d.spec,
            episodes: d.episodes,
        }
    }
}
