//! The deployment path in the benchmark loop: rollouts driven through `sp-serve` (our client,
//! the openpi wire format, the server's stacked-history requests) equal rollouts of the same
//! policy in-process: every action chunk bit for bit, so every frame too.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::prelude::*;
use sp_diffusion::{SchedulerConfig, UnetArchitecture};
use sp_eval::{Actor, EvalError, LocalActor, RemoteActor, evaluate};
use sp_policy::encoder::EncoderVariant;
use sp_policy::{DataShape, DiffusionPolicy, LinearNormalizer, ObsHistory, PolicyConfig};
use sp_serve::{ObservationMapping, ServerConfig};
use sp_sim::{EnvConfig, TaskKind};

/// An actor that keeps every chunk it returns.
struct Recording<A> {
    actor: A,
    chunks: Vec<Vec<Vec<f32>>>,
}

impl<A: Actor> Actor for Recording<A> {
    fn obs_steps(&self) -> usize {
        self.actor.obs_steps()
    }

    fn reads_depth(&self) -> bool {
        self.actor.reads_depth()
    }

    fn act(&mut self, history: &mut ObsHistory) -> Result<Vec<Vec<f32>>, EvalError> {
        let chunk = self.actor.act(history)?;
        self.chunks.push(chunk.clone());
        Ok(chunk)
    }
}

fn recording<A>(actor: A) -> Recording<A> {
    Recording {
        actor,
        chunks: Vec::new(),
    }
}

#[test]
fn rollouts_through_the_server_equal_local_rollouts() {
    let env_config = EnvConfig::new(TaskKind::Reach);
    if !sp_sim::test_support::renders_or_skip(&sp_sim::Env::new(&env_config, 0).unwrap()) {
        return;
    }
    let device = Device::flex();
    device.seed(3);
    let size = env_config.rig.image_size;
    let shape = DataShape {
        views: 1,
        image_size: size,
        state_dim: 10,
        action_dim: 10,
    };
    let config = PolicyConfig {
        unet: UnetArchitecture::with_down_dims(vec![16, 32]),
        ..PolicyConfig::cpu_small(EncoderVariant::Stereo, shape)
    };
    // Untrained, but with the task's action ranges so rollouts move sensibly.
    let ranges = LinearNormalizer::identity(10);
    let policy = DiffusionPolicy::new(config, ranges.clone(), ranges, &device)
        .unwrap()
        .with_scheduler(SchedulerConfig::ddim(2))
        .unwrap();

    let episodes = 2;
    let seed = 5;
    let mut local_actor = recording(LocalActor::new(&policy, seed));
    let (local, local_frames) = evaluate(&mut local_actor, &env_config, episodes, seed, 1, None).unwrap();
    let local_chunks = local_actor.chunks;

    let mapping = ObservationMapping::for_policy(&policy, &["front".to_string()]).unwrap();
    // The first connection's noise stream equals LocalActor's: ChaCha8 seeded alike, stream 0.
    let server = sp_serve::spawn(
        policy,
        mapping,
        ServerConfig {
            port: 0,
            seed,
            ..ServerConfig::default()
        },
    )
    .unwrap();
    let mut remote_actor = recording(RemoteActor::connect(&format!("ws://{}", server.addr), None).unwrap());
    let (remote, remote_frames) = evaluate(&mut remote_actor, &env_config, episodes, seed, 1, None).unwrap();

    // Bit for bit: a difference of one ulp in a chunk would leave the frames equal on most rigs
    // (the server once encoded the first, client-padded frame twice and differed by 1e-6; the
    // frames agreed on the 6 cm rig and parted on the 9 cm one).
    assert_eq!(local_chunks.len(), remote_actor.chunks.len());
    for (i, (a, b)) in local_chunks.iter().zip(&remote_actor.chunks).enumerate() {
        assert!(a == b, "chunk {i} differs: local {a:?}, served {b:?}");
    }

    let summary = |r: &sp_eval::EvalReport| {
        r.episodes
            .iter()
            .map(|e| (e.seed, e.success, e.steps))
            .collect::<Vec<_>>()
    };
    assert_eq!(summary(&local), summary(&remote));
    assert_eq!(local_frames[0].frames.len(), remote_frames[0].frames.len());
    assert_eq!(local_frames[0].states, remote_frames[0].states);
    // A recorded rollout holds one frame and state per observation and the actions taken.
    let kept = &local_frames[0];
    assert_eq!(kept.states.len(), kept.frames.len());
    assert_eq!(kept.frames.len(), kept.result.steps + 1);
    let taken: usize = kept.chunks.iter().map(|c| c.actions.len()).sum();
    assert_eq!(taken, kept.result.steps);
    assert_eq!(kept.chunks[0].step, 0);
    for (i, (a, b)) in local_frames[0]
        .frames
        .iter()
        .zip(&remote_frames[0].frames)
        .enumerate()
    {
        assert!(a.rgb == b.rgb, "frame {i} of the rollouts differs");
    }
    eprintln!("local and remote rollouts agree: {:?}", summary(&remote));
}
