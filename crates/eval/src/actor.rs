//! What acts in a rollout: a policy in this process, or one behind a policy server (the same
//! loop then exercises the deployment path: our openpi client, the wire format, the server).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sp_policy::{DiffusionPolicy, ObsHistory};
use sp_serve::metadata::client_mapping;
use sp_serve::{ObservationMapping, PolicyClient};

use crate::EvalError;

/// Turns an episode's observation history into the actions to execute next, (n, Da) rows.
pub trait Actor {
    /// To: how many observations the history keeps.
    fn obs_steps(&self) -> usize;
    /// Whether the observations must carry depth (the rig then renders it).
    fn reads_depth(&self) -> bool {
        false
    }
    /// `history` may keep what the actor computed of its frames (a local policy's encoder
    /// features), for the next call.
    fn act(&mut self, history: &mut ObsHistory) -> Result<Vec<Vec<f32>>, EvalError>;
}

/// A policy sampled in this process with its own noise stream.
pub struct LocalActor<'a> {
    policy: &'a DiffusionPolicy,
    rng: ChaCha8Rng,
}

impl<'a> LocalActor<'a> {
    pub fn new(policy: &'a DiffusionPolicy, seed: u64) -> Self {
        Self {
            policy,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Actor for LocalActor<'_> {
    fn obs_steps(&self) -> usize {
        self.policy.config().obs_steps
    }

    fn reads_depth(&self) -> bool {
        self.policy.config().encoder.reads_depth()
    }

    fn act(&mut self, history: &mut ObsHistory) -> Result<Vec<Vec<f32>>, EvalError> {
        Ok(self.policy.act(history, &mut self.rng)?)
    }
}

/// A policy behind `stereopolicy serve` (or any server of the same protocol): each chunk request
/// carries the whole history stacked, so the server needs no per-step messages.
pub struct RemoteActor {
    client: PolicyClient,
    mapping: ObservationMapping,
    obs_steps: usize,
}

impl RemoteActor {
    /// Connects and reads the camera names, image size and To from the server's metadata.
    pub fn connect(url: &str, api_key: Option<&str>) -> Result<Self, EvalError> {
        let client = PolicyClient::connect(url, api_key)?;
        let (mapping, obs_steps) = client_mapping(&client.metadata).map_err(sp_serve::ServeError::from)?;
        Ok(Self {
            client,
            mapping,
            obs_steps,
        })
    }

    /// What the server's metadata said the policy reads.
    pub fn mapping(&self) -> &ObservationMapping {
        &self.mapping
    }
}

impl Actor for RemoteActor {
    fn obs_steps(&self) -> usize {
        self.obs_steps
    }

    fn reads_depth(&self) -> bool {
        self.mapping.depth
    }

    fn act(&mut self, history: &mut ObsHistory) -> Result<Vec<Vec<f32>>, EvalError> {
        let steps: Vec<_> = history.steps().cloned().collect();
        Ok(self.client.infer(&self.mapping.message(&steps, None))?.actions)
    }
}
