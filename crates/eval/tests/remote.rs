//! The deployment path in the benchmark loop: rollouts driven through `sp-serve` (our client,
//! the openpi wire format, the server's stacked-history requests) equal rollouts of the same
//! policy in-process, frame for frame.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::prelude::*;
use sp_diffusion::{SchedulerConfig, UnetArchitecture};
use sp_eval::{LocalActor, RemoteActor, evaluate};
use sp_policy::encoder::EncoderVariant;
use sp_policy::{DataShape, DiffusionPolicy, LinearNormalizer, PolicyConfig};
use sp_serve::{ObservationMapping, ServerConfig};
use sp_sim::{EnvConfig, TaskKind};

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
    let (local, local_frames) = evaluate(
        &mut LocalActor::new(&policy, seed),
        &env_config,
        episodes,
        seed,
        1,
        None,
    )
    .unwrap();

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
    let mut remote_actor = RemoteActor::connect(&format!("ws://{}", server.addr), None).unwrap();
    let (remote, remote_frames) = evaluate(&mut remote_actor, &env_config, episodes, seed, 1, None).unwrap();

    let summary = |r: &sp_eval::EvalReport| {
        r.episodes
            .iter()
            .map(|e| (e.seed, e.success, e.steps))
            .collect::<Vec<_>>()
    };
    assert_eq!(summary(&local), summary(&remote));
    assert_eq!(local_frames[0].1.len(), remote_frames[0].1.len());
    for (a, b) in local_frames[0].1.iter().zip(&remote_frames[0].1) {
        assert_eq!(a.rgb, b.rgb, "the rollouts diverged");
    }
    eprintln!("local and remote rollouts agree: {:?}", summary(&remote));
}
