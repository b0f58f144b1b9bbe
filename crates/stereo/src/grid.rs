//! What a Stereo Transformer computes once per token grid, not on every forward: the RoPE
//! tables of both streams (the left one led by the CLS token at (0, 0)) and the sin-cos
//! absolute positions. An encoder sees one grid, so one entry is kept, for the last grid and
//! device asked for.

use std::sync::{Arc, Mutex, PoisonError};

use burn::prelude::*;

use crate::{Rope2d, RopeTables, grid_positions};

/// The per-grid inputs of one forward.
#[derive(Debug)]
pub(crate) struct GridTables {
    /// The left stream: the CLS token (when there is one) and then the h x w grid.
    pub left: RopeTables,
    pub right: RopeTables,
    /// (1, h*w, d), when the config adds absolute positions.
    pub absolute: Option<Tensor<3>>,
}

/// What the last grid's tables were built for.
#[derive(Debug, Clone, PartialEq)]
struct GridKey {
    grid: [usize; 2],
    device: Device,
    /// Device equality ignores autodiff; the tables' tensors do not.
    autodiff: bool,
}

/// The tables of one grid and what they were built for.
type Entry = (GridKey, Arc<GridTables>);

/// The tables of the last grid, shared by clones of the transformer (data-parallel replicas).
#[derive(Debug, Clone, Default)]
pub(crate) struct GridCache(Arc<Mutex<Option<Entry>>>);

/// What the tables depend on besides the grid.
pub(crate) struct GridSpec<'a> {
    pub rope: &'a Rope2d,
    pub cls: bool,
    /// d, when absolute positions are added.
    pub absolute_dim: Option<usize>,
}

impl GridCache {
    /// The tables of an h x w grid on `device`, built on the first call for them.
    pub fn get(&self, [h, w]: [usize; 2], device: &Device, spec: GridSpec<'_>) -> Arc<GridTables> {
        let key = GridKey {
            grid: [h, w],
            device: device.clone(),
            autodiff: device.is_autodiff(),
        };
        let mut entry = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some((cached, tables)) = entry.as_ref()
            && *cached == key
        {
            return tables.clone();
        }
        let grid = grid_positions(h, w);
        let mut left = grid.clone();
        if spec.cls {
            // A rotation by zero: the CLS token is not rotated.
            left.insert(0, [0, 0]);
        }
        let tables = Arc::new(GridTables {
            left: spec.rope.tables(&left, device),
            right: spec.rope.tables(&grid, device),
            absolute: spec
                .absolute_dim
                .map(|d| crate::sincos_2d(h, w, d, device).unsqueeze::<3>()),
        });
        *entry = Some((key, tables.clone()));
        tables
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_are_built_once_per_grid_and_device_kind() {
        let rope = Rope2d::new(8, 100.0);
        let spec = || GridSpec {
            rope: &rope,
            cls: true,
            absolute_dim: Some(16),
        };
        let cache = GridCache::default();
        let plain = Device::flex();
        let first = cache.get([2, 3], &plain, spec());
        assert!(
            Arc::ptr_eq(&first, &cache.get([2, 3], &plain, spec())),
            "same grid: cached"
        );
        assert_eq!(first.absolute.as_ref().map(|t| t.dims()), Some([1, 6, 16]));
        let other = cache.get([3, 3], &plain, spec());
        assert!(!Arc::ptr_eq(&first, &other), "another grid: rebuilt");
        let autodiff = plain.clone().autodiff();
        let on_autodiff = cache.get([3, 3], &autodiff, spec());
        assert!(
            !Arc::ptr_eq(&other, &on_autodiff),
            "the autodiff device gets its own tensors"
        );
        assert!(
            on_autodiff
                .absolute
                .as_ref()
                .is_some_and(|t| t.device().is_autodiff())
        );
        // The left stream leads with the CLS token, unrotated: its tables there are cos 1, sin 0.
        let fresh = rope.tables(&[[0, 0]], &plain);
        let x = Tensor::<4>::ones([1, 1, 1, 8], &plain);
        let rotated = first.left.slice(0..1).apply(x.clone());
        let error = (rotated - fresh.apply(x.clone()))
            .abs()
            .max()
            .into_scalar::<f32>();
        assert!(error < 1e-7, "{error}");
    }
}
