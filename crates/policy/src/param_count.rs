//! Parameter counts split into trainable and frozen (for `inspect`).

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use serde::Serialize;

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ParamCount {
    pub trainable: usize,
    pub frozen: usize,
}

struct Counter(ParamCount);

impl ModuleVisitor for Counter {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let tensor = param.val();
        let n = tensor.shape().num_elements();
        if tensor.is_require_grad() {
            self.0.trainable += n;
        } else {
            self.0.frozen += n;
        }
    }
}

/// Trainable and frozen parameters of `module`, which must live on an autodiff device (where
/// frozen parameters are the ones that do not require gradients).
pub fn count_params<M: Module>(module: &M) -> ParamCount {
    let mut counter = Counter(ParamCount::default());
    module.visit(&mut counter);
    counter.0
}
