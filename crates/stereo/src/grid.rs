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
