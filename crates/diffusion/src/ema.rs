//! Exponential moving average of model weights, with the decay schedule of Diffusion Policy's
//! `EMAModel`: decay = 1 - (1 + s / inv_gamma)^(-power), clamped to [min_value, max_value],
//! where s = optimization_step - update_after_step - 1, and 0 while s <= 0.

use std::collections::HashMap;

use burn::module::{ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Decay schedule of the EMA.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EmaConfig {
    pub power: f64,
    pub max_value: f64,
    pub min_value: f64,
    pub inv_gamma: f64,
    pub update_after_step: usize,
}

impl Default for EmaConfig {
    fn default() -> Self {
        Self {
            power: 0.75,
            max_value: 0.9999,
            min_value: 0.0,
            inv_gamma: 1.0,
            update_after_step: 0,
        }
    }
}

impl EmaConfig {
    /// The decay used by the update at `optimization_step` (0 for the first update).
    pub fn decay(&self, optimization_step: usize) -> f64 {
        let step = optimization_step as i64 - self.update_after_step as i64 - 1;
        if step <= 0 {
            return 0.0;
        }
        let value = 1.0 - (1.0 + step as f64 / self.inv_gamma).powf(-self.power);
        value.clamp(self.min_value, self.max_value)
    }
}

/// EMA weights of a module. The averaged copy lives on a device without autodiff.
#[derive(Debug, Clone)]
pub struct EmaModel<M: Module> {
    model: M,
    config: EmaConfig,
    optimization_step: usize,
}

impl<M: Module> EmaModel<M> {
    /// Starts from a copy of `model` (its parameters keep their ids, which pair them up).
    pub fn new(model: &M, config: EmaConfig) -> Self {
        Self {
            model: model.valid(),
            config,
            optimization_step: 0,
        }
    }

    /// Resumes with a saved average and step count.
    pub fn from_parts(model: M, config: EmaConfig, optimization_step: usize) -> Self {
        Self {
            model,
            config,
            optimization_step,
        }
    }

    /// ema = decay * ema + (1 - decay) * current, for every float parameter that trains; a
    /// frozen one (a pretrained ViT) is copied as it is, as Diffusion Policy's `EMAModel` does,
    /// so the average keeps its exact values (a blend of equal values can move them by an ulp).
    pub fn update(&mut self, current: &M) {
        let decay = self.config.decay(self.optimization_step);
        let mut frozen = FrozenParams::default();
        current.visit(&mut frozen);
        let mut collector = ParamCollector::default();
        current.valid().visit(&mut collector);
        let mut blender = ParamBlender {
            current: collector.params,
            frozen: frozen.ids,
            decay,
        };
        self.model = self.model.clone().map(&mut blender);
        self.optimization_step += 1;
    }

    /// The averaged weights.
    pub fn model(&self) -> &M {
        &self.model
    }

    pub fn optimization_step(&self) -> usize {
        self.optimization_step
    }

    /// The decay the next update will use.
    pub fn next_decay(&self) -> f64 {
        self.config.decay(self.optimization_step)
    }
}

/// Collects every float parameter, flattened, by id.
#[derive(Default)]
struct ParamCollector {
    params: HashMap<ParamId, Tensor<1>>,
}

impl ModuleVisitor for ParamCollector {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.params.insert(param.id, param.val().flatten::<1>(0, D - 1));
    }
}

/// The ids of the parameters that do not train.
#[derive(Default)]
struct FrozenParams {
    ids: std::collections::HashSet<ParamId>,
}

impl ModuleVisitor for FrozenParams {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        // without autodiff no parameter tracks gradients: none counts as frozen
        let value = param.val();
        if value.is_autodiff() && !value.is_require_grad() {
            self.ids.insert(param.id);
        }
    }
}

/// Blends each parameter with the collected one of the same id (copies the frozen ones).
struct ParamBlender {
    current: HashMap<ParamId, Tensor<1>>,
    frozen: std::collections::HashSet<ParamId>,
    decay: f64,
}

impl ModuleMapper for ParamBlender {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(current) = self.current.remove(&param.id) else {
            return param;
        };
        let decay = if self.frozen.contains(&param.id) {
            0.0
        } else {
            self.decay
        };
        param.map(|ema| {
            let current = current.reshape(ema.shape());
            if decay == 0.0 {
                current
            } else {
                ema * decay + current * (1.0 - decay)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decay_schedule_matches_reference() {
        let c = EmaConfig::default();
        assert_eq!(c.decay(0), 0.0);
        assert_eq!(c.decay(1), 0.0);
        assert!((c.decay(2) - (1.0 - 2f64.powf(-0.75))).abs() < 1e-12);
        assert!((c.decay(101) - (1.0 - 101f64.powf(-0.75))).abs() < 1e-12);
        assert_eq!(c.decay(10_000_000), 0.9999);
    }

    #[test]
    fn update_blends_parameters() {
        use burn::nn::{Linear, LinearConfig};
        let device = Device::flex();
        let model: Linear = LinearConfig::new(2, 3).init(&device);
        let mut ema = EmaModel::new(&model, EmaConfig::default());
        let doubled = model.clone().map(&mut Scale(2.0));
        ema.update(&doubled); // decay 0: copies
        ema.update(&model); // decay 0: copies
        ema.update(&doubled); // decay 1 - 2^-0.75
        let d = EmaConfig::default().decay(2) as f32;
        let w = model
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        let e = ema
            .model()
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        for (w, e) in w.iter().zip(&e) {
            let expected = d * w + (1.0 - d) * 2.0 * w;
            assert!((e - expected).abs() < 1e-6, "{e} vs {expected}");
        }
        assert_eq!(ema.optimization_step(), 3);
    }

    /// A parameter that does not train (a frozen backbone's) is copied from the model, not
    /// averaged: the average keeps its exact values while the others blend.
    #[test]
    fn frozen_parameters_are_copied_not_blended() {
        use burn::nn::{Linear, LinearConfig};
        let device = Device::flex().autodiff();
        let mut model: Linear = LinearConfig::new(2, 3).init(&device);
        model.weight = model.weight.set_require_grad(false);
        let mut ema = EmaModel::new(&model, EmaConfig::default());
        // new leaves, as an optimizer step leaves them (the frozen weight still frozen)
        let doubled = model.clone().map(&mut ScaleLeaves(2.0));
        assert!(doubled.bias.as_ref().is_some_and(|b| b.val().is_require_grad()));
        ema.update(&model); // decay 0: copies
        ema.update(&model); // decay 0: copies
        ema.update(&doubled); // decay 1 - 2^-0.75 for what trains
        let values = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().unwrap_or_default();
        let flat = |t: Tensor<2>| values(t.flatten::<1>(0, 1));
        assert_eq!(
            flat(ema.model().weight.val()),
            flat(doubled.weight.val()),
            "frozen: copied exactly"
        );
        let d = EmaConfig::default().decay(2) as f32;
        let bias = values(
            model
                .bias
                .as_ref()
                .map(|b| b.val())
                .unwrap_or_else(|| unreachable!()),
        );
        let averaged = values(
            ema.model()
                .bias
                .as_ref()
                .map(|b| b.val())
                .unwrap_or_else(|| unreachable!()),
        );
        for (b, e) in bias.iter().zip(&averaged) {
            let expected = d * b + (1.0 - d) * 2.0 * b;
            assert!((e - expected).abs() < 1e-6, "trains: blended, {e} vs {expected}");
        }
    }

    /// Scales every parameter into a new leaf that trains as the old one did.
    struct ScaleLeaves(f32);
    impl ModuleMapper for ScaleLeaves {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let (s, trains) = (self.0, param.val().is_require_grad());
            param.map(|t| (t * s).detach().set_require_grad(trains))
        }
    }

    struct Scale(f32);
    impl ModuleMapper for Scale {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let s = self.0;
            param.map(|t| t * s)
        }
    }
}
