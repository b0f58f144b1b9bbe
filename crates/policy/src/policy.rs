//! `DiffusionPolicy`: observation encoder + ConditionalUnet1D + scheduler + normalizers, one
//! code path for every encoder variant.
//!
//! views -> encoder -> (B, To, F); state (B, To, Ds) -> normalise; concat -> (B, To, F + Ds) ->
//! flatten time-major to the global condition (B, To*(F + Ds)) -> UNet + scheduler ->
//! action chunk (B, T, Da) -> unnormalise.

use std::sync::Arc;

use burn::prelude::*;
use rand::RngCore;
use sp_diffusion::{
    ConditionalUnet1D, GivenNoise, NoiseScheduler, SchedulerConfig, denoising_loss, sample_chunk,
    sample_chunk_with_noise, sample_chunks_apart,
};

use crate::encoder::feature_cache::SharedFeatureCache;
use crate::encoder::{Crop, EncoderVariant, ObsEncoder, ObsEncoderModule};
use crate::{LinearNormalizer, ObsBatch, ObsHistory, PolicyConfig, PolicyError};

/// Encoder and UNet weights plus the normalizers fitted on the training data.
#[derive(Module, Debug)]
pub struct DiffusionPolicy {
    /// None for a state-only policy.
    pub encoder: Option<ObsEncoderModule>,
    pub unet: ConditionalUnet1D,
    #[module(skip)]
    pub state_normalizer: LinearNormalizer,
    #[module(skip)]
    pub action_normalizer: LinearNormalizer,
    #[module(skip)]
    config: PolicyConfig,
    #[module(skip)]
    scheduler: Arc<dyn NoiseScheduler>,
}

impl DiffusionPolicy {
    /// A fresh policy; the normalizers must match Ds and Da.
    pub fn new(
        config: PolicyConfig,
        state_normalizer: LinearNormalizer,
        action_normalizer: LinearNormalizer,
        device: &Device,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        for (name, n, dim) in [
            ("state_normalizer", &state_normalizer, config.state_dim),
            ("action_normalizer", &action_normalizer, config.action_dim),
        ] {
            let shift = if n.shift.is_empty() { dim } else { n.shift.len() };
            if [n.dim(), n.offset.len(), shift] != [dim; 3] {
                return Err(PolicyError::Shape {
                    name: format!("{name} scale, offset, shift (or none)"),
                    expected: vec![dim; 3],
                    found: vec![n.dim(), n.offset.len(), n.shift.len()],
                });
            }
        }
        Ok(Self {
            encoder: ObsEncoderModule::new(&config.encoder, device)?,
            unet: config.unet_config().init(device)?,
            scheduler: Arc::from(config.scheduler.build()?),
            state_normalizer,
            action_normalizer,
            config,
        })
    }

    /// The policy with the pretrained backbone files its config names loaded (what a run does
    /// before its first step; a checkpoint already holds the trained weights).
    pub fn load_pretrained(mut self) -> Result<Self, PolicyError> {
        self.encoder = self.encoder.map(ObsEncoderModule::load_pretrained).transpose()?;
        Ok(self)
    }

    /// Ready to act (evaluation, serving): frozen BatchNorms folded ([`Self::fold_batch_norm`])
    /// and no feature caches ([`Self::without_feature_caches`]). Not to be trained or saved.
    pub fn for_inference(self) -> Self {
        self.without_feature_caches().fold_batch_norm()
    }

    /// Without the frozen networks' per-image feature caches: while acting every frame is new,
    /// so a cache would only hash images and fill its memory budget with features never read.
    pub fn without_feature_caches(mut self) -> Self {
        self.encoder = self.encoder.map(ObsEncoderModule::without_feature_caches);
        self
    }

    /// For inference (evaluation, serving): every frozen BatchNorm of the encoder's CNNs folded
    /// into the convolution before it, the same function up to float rounding with one
    /// elementwise pass fewer per norm; GroupNorm networks are unchanged. A folded policy is
    /// not trained or saved: its checkpoint keeps the norms.
    pub fn fold_batch_norm(mut self) -> Self {
        self.encoder = self.encoder.map(ObsEncoderModule::fold_batch_norm);
        self
    }

    /// The frozen networks' feature caches a later run can share (see
    /// [`crate::encoder::feature_cache`]).
    pub fn shared_feature_caches(&self) -> Vec<SharedFeatureCache> {
        (self.encoder.as_ref())
            .map(ObsEncoderModule::shared_feature_caches)
            .unwrap_or_default()
    }

    pub fn config(&self) -> &PolicyConfig {
        &self.config
    }

    /// The same weights sampled by another sampler (e.g. DDIM with fewer steps): `sampler`
    /// gives the kind, the inference steps and eta; the training schedule (timesteps, betas,
    /// prediction type, clipping) stays the model's, so a label such as `ddim-16` fits any
    /// checkpoint.
    pub fn with_scheduler(mut self, sampler: SchedulerConfig) -> Result<Self, PolicyError> {
        let scheduler = SchedulerConfig {
            kind: sampler.kind,
            inference_steps: sampler.inference_steps,
            eta: sampler.eta,
            ..self.config.scheduler.clone()
        };
        self.scheduler = Arc::from(scheduler.build()?);
        self.config.scheduler = scheduler;
        Ok(self)
    }

    /// The noise scheduler the config names.
    pub fn scheduler(&self) -> &dyn NoiseScheduler {
        self.scheduler.as_ref()
    }

    fn check(&self, name: &str, found: &[usize], expected: &[usize]) -> Result<(), PolicyError> {
        if found == expected {
            Ok(())
        } else {
            Err(PolicyError::Shape {
                name: name.into(),
                expected: expected.to_vec(),
                found: found.to_vec(),
            })
        }
    }

    /// Every view of `obs` against the encoder's views, image size, sides and depth.
    fn check_images(&self, obs: &ObsBatch) -> Result<(), PolicyError> {
        let encoder = &self.config.encoder;
        match encoder.images() {
            Some(images) => obs.check_views(
                images.views,
                images.image_size,
                encoder.sides(),
                encoder.reads_depth(),
            ),
            None => Ok(()),
        }
    }

    /// Observations in data units -> global condition (B, To*(F + Ds)) in normalised units,
    /// with train-time random crops or the center crop of evaluation.
    fn condition(&self, obs: &ObsBatch, crop: &mut Crop<'_>) -> Result<Tensor<2>, PolicyError> {
        let c = &self.config;
        let [b, to, ds] = obs.state.dims();
        self.check("state (B, To, Ds)", &[b, to, ds], &[b, c.obs_steps, c.state_dim])?;
        self.check_images(obs)?;
        let features = self.encoder.as_ref().map(|e| e.encode(&obs.views, crop));
        Ok(self.join_state(features, obs.state.clone()))
    }

    /// Per-step features (B, To, F) (none without an encoder) and the state (B, To, Ds) in data
    /// units -> the global condition (B, To*(F + Ds)): per step [features, normalised state],
    /// flattened time-major.
    fn join_state(&self, features: Option<Tensor<3>>, state: Tensor<3>) -> Tensor<2> {
        let [b, to, _] = state.dims();
        let state = self.state_normalizer.normalize(state);
        let per_step = match features {
            Some(features) => Tensor::cat(vec![features, state], 2),
            None => state,
        };
        let width = per_step.dims()[2];
        per_step.reshape([b, to * width])
    }

    /// The UNet's global condition for observations in data units, as sampling computes it
    /// (center crops): obs (B, To, ...) -> (B, To*(F + Ds)). Benchmarks time encoding with it.
    pub fn global_condition(&self, obs: &ObsBatch) -> Result<Tensor<2>, PolicyError> {
        self.condition(obs, &mut Crop::Center)
    }

    /// The encoder variant of this policy.
    pub fn variant(&self) -> EncoderVariant {
        self.config.variant()
    }

    /// Denoising loss on a batch in data units.
    ///
    /// obs (B, To, ...), actions (B, T, Da) -> scalar (1)
    pub fn loss(
        &self,
        obs: &ObsBatch,
        actions: Tensor<3>,
        rng: &mut dyn RngCore,
    ) -> Result<Tensor<1>, PolicyError> {
        let [b, t, a] = actions.dims();
        self.check(
            "actions (B, T, Da)",
            &[b, t, a],
            &[obs.batch_size(), self.config.horizon, self.config.action_dim],
        )?;
        let cond = self.condition(obs, &mut Crop::Random(&mut *rng))?;
        let actions = self.action_normalizer.normalize(actions);
        Ok(denoising_loss(&self.unet, self.scheduler(), actions, cond, rng))
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.unet.final_conv.weight.val().device()
    }

    /// What to do now in one episode: samples a chunk for the history (To steps) and returns its
    /// Ta executable actions, steps To-1 .. To-1+Ta, as (Ta, Da) rows in data units. The encoder
    /// features of the history's frames are kept in it, so a frame is encoded once however many
    /// requests see it (the same condition as encoding every frame, to float rounding).
    pub fn act(&self, history: &mut ObsHistory, rng: &mut dyn RngCore) -> Result<Vec<Vec<f32>>, PolicyError> {
        match self.act_batch(&mut [history], &mut [rng]).pop() {
            Some(actions) => actions,
            None => unreachable!("act_batch answers every history"),
        }
    }

    /// [`Self::act`] for several episodes at once (a server's queued requests): the new frames of
    /// every history go through one encoder call and all chunks through one batched reverse
    /// process, each history drawing its noise from its own RNG, so each gets the actions it
    /// would get alone (to float rounding). A history that cannot be conditioned fails alone.
    /// One answer per history, in order.
    pub fn act_batch(
        &self,
        histories: &mut [&mut ObsHistory],
        rngs: &mut [&mut dyn RngCore],
    ) -> Vec<Result<Vec<Vec<f32>>, PolicyError>> {
        assert_eq!(histories.len(), rngs.len(), "one RNG per history");
        let conditions = self.history_conditions(histories);
        let ready: Vec<Tensor<2>> = conditions
            .iter()
            .filter_map(|c| c.as_ref().ok().cloned())
            .collect();
        let mut chunks = if ready.is_empty() {
            Vec::new().into_iter()
        } else {
            let mut ready_rngs: Vec<&mut dyn RngCore> = rngs
                .iter_mut()
                .zip(&conditions)
                .filter(|(_, c)| c.is_ok())
                .map(|(rng, _)| &mut **rng as &mut dyn RngCore)
                .collect();
            let chunk = sample_chunks_apart(
                &self.unet,
                self.scheduler(),
                Tensor::cat(ready, 0),
                &mut ready_rngs,
            );
            self.executable_actions(self.action_normalizer.unnormalize(chunk))
                .into_iter()
        };
        conditions
            .into_iter()
            .map(|condition| {
                condition.and_then(|_| match chunks.next() {
                    Some(actions) => actions,
                    None => unreachable!("one chunk per conditioned history"),
                })
            })
            .collect()
    }

    /// Chunks (B, T, Da) in data units -> per chunk its Ta executable actions (steps To-1 ..
    /// To-1+Ta) as rows.
    fn executable_actions(&self, chunks: Tensor<3>) -> Vec<Result<Vec<Vec<f32>>, PolicyError>> {
        let [b, t, da] = chunks.dims();
        let values = match chunks.into_data().try_to_vec::<f32>() {
            Ok(values) => values,
            Err(e) => {
                let failed = || PolicyError::Data {
                    field: "sampled actions".into(),
                    reason: format!("{e:?}"),
                };
                return (0..b).map(|_| Err(failed())).collect();
            }
        };
        let first = self.config.obs_steps - 1;
        let steps = first..(first + self.config.action_steps).min(t);
        values
            .chunks(t * da)
            .map(|chunk| {
                Ok(steps
                    .clone()
                    .map(|k| chunk[k * da..(k + 1) * da].to_vec())
                    .collect())
            })
            .collect()
    }

    /// The global condition (1, To*(F + Ds)) of each history, encoding only the frames whose
    /// features it does not hold yet (those of all histories in one encoder call) and storing
    /// theirs. A history whose state or images do not fit the policy fails alone.
    fn history_conditions(&self, histories: &mut [&mut ObsHistory]) -> Vec<Result<Tensor<2>, PolicyError>> {
        let image_size = self.config.encoder.images().map_or([0, 0], |i| i.image_size);
        let device = self.device();
        let Some(encoder) = &self.encoder else {
            return histories
                .iter()
                .map(|history| self.condition(&history.batch(image_size, &device), &mut Crop::Center))
                .collect();
        };
        let c = &self.config;
        // Per history: its state, its frame ids and the positions of those it has no features of.
        let mut plans = Vec::new();
        let mut new_frames = Vec::new();
        for history in histories.iter() {
            let ids = history.frame_ids();
            let mut missing: Vec<usize> = Vec::new();
            for (position, id) in ids.iter().enumerate() {
                if history.features(*id).is_none() && !missing.iter().any(|&p| ids[p] == *id) {
                    missing.push(position);
                }
            }
            let state = history.state(&device);
            let [b, to, ds] = state.dims();
            let plan = self
                .check("state (B, To, Ds)", &[b, to, ds], &[1, c.obs_steps, c.state_dim])
                .and_then(|()| {
                    if missing.is_empty() {
                        return Ok(());
                    }
                    let frames = history.batch_of(&missing, image_size, &device);
                    self.check_images(&frames)?;
                    new_frames.push(frames);
                    Ok(())
                })
                .map(|()| (state, ids, missing));
            plans.push(plan);
        }
        if !new_frames.is_empty() {
            // (1, k, F): the new frames of every history, each encoded as in a full history
            // (center crops).
            let features = encoder.encode(&ObsBatch::cat_steps(new_frames).views, &mut Crop::Center);
            let f = features.dims()[2];
            let mut next = 0;
            for (history, plan) in histories.iter_mut().zip(&plans) {
                let Ok((_, ids, missing)) = plan else { continue };
                for &position in missing {
                    let one = features
                        .clone()
                        .slice([0..1, next..next + 1, 0..f])
                        .reshape([1, f]);
                    history.store_features(ids[position], one);
                    next += 1;
                }
            }
        }
        histories
            .iter()
            .zip(plans)
            .map(|(history, plan)| {
                let (state, ids, _) = plan?;
                let per_frame = ids
                    .iter()
                    .map(|id| {
                        history.features(*id).ok_or_else(|| PolicyError::Data {
                            field: "observation history".into(),
                            reason: format!("frame {id} has no encoder features"),
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                // To of (1, F) -> (1, To, F)
                let features = Tensor::stack::<3>(per_frame, 1);
                Ok(self.join_state(Some(features), state))
            })
            .collect()
    }

    /// Samples a chunk of T actions in data units. obs (B, To, ...) -> (B, T, Da)
    pub fn sample(&self, obs: &ObsBatch, rng: &mut dyn RngCore) -> Result<Tensor<3>, PolicyError> {
        let cond = self.condition(obs, &mut Crop::Center)?;
        let chunk = sample_chunk(&self.unet, self.scheduler(), cond, rng);
        Ok(self.action_normalizer.unnormalize(chunk))
    }

    /// [`Self::sample`] with the sampling noise given (x_T and each step's), as a reference run
    /// recorded it: parity checks against other implementations. obs (B, To, ...) -> (B, T, Da)
    pub fn sample_with_noise(&self, obs: &ObsBatch, noise: &GivenNoise) -> Result<Tensor<3>, PolicyError> {
        let cond = self.condition(obs, &mut Crop::Center)?;
        let chunk = sample_chunk_with_noise(&self.unet, self.scheduler(), cond, noise)?;
        Ok(self.action_normalizer.unnormalize(chunk))
    }
}
