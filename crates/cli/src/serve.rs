//! `stereopolicy serve`: a trained policy behind the openpi websocket protocol.

use std::path::PathBuf;

use burn::prelude::*;
use sp_diffusion::SchedulerConfig;
use sp_policy::DiffusionPolicy;
use sp_serve::{ObservationMapping, ServerConfig};
use sp_sim::scene::{EXTERNAL_VIEW, WRIST_VIEW};

#[derive(clap::Args, Debug, Clone)]
pub struct ServeArgs {
    /// A checkpoint folder written by `train` (or `demo`: out/demo/stereo/checkpoint).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Interface to bind; the default accepts local clients only.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    #[arg(long, default_value_t = 8000)]
    pub port: u16,
    /// Require `Authorization: Api-Key <KEY>` from every client.
    #[arg(long)]
    pub api_key: Option<String>,
    /// Denoising: `ddim-N` (N steps) or `ddpm` (the 100 training steps).
    #[arg(long, default_value = "ddim-16", value_parser = crate::args::scheduler)]
    pub scheduler: SchedulerConfig,
    /// Camera view names in the policy's view order; requests send
    /// `observation.images.<name>_left` / `_right` (or a side-by-side `observation.images.<name>`).
    #[arg(long, value_delimiter = ',', default_values_t = [EXTERNAL_VIEW.to_string(), WRIST_VIEW.to_string()])]
    pub cameras: Vec<String>,
    /// Largest message accepted, in MiB.
    #[arg(long, default_value_t = 32)]
    pub max_message_mib: usize,
    /// Seeds the sampling noise of requests that carry no `seed`.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    let device = Device::flex();
    let policy = DiffusionPolicy::load(&args.checkpoint, &device)?.with_scheduler(args.scheduler.clone())?;
    let mapping = ObservationMapping::for_policy(&policy, &args.cameras)?;
    let config = ServerConfig {
        host: args.host.clone(),
        port: args.port,
        api_key: args.api_key.clone(),
        max_message_bytes: args.max_message_mib << 20,
        seed: args.seed,
    };
    let variant = policy.variant();
    let server = sp_serve::spawn(policy, mapping.clone(), config)?;
    println!(
        "serving the {variant:?} policy of {} ({}) on ws://{addr} (health: http://{addr}/healthz){}",
        args.checkpoint.display(),
        args.scheduler.label(),
        if args.api_key.is_some() {
            ", API key required"
        } else {
            ""
        },
        addr = server.addr,
    );
    println!("request keys: {}", mapping.expected_keys().join(", "));
    server.wait();
    Ok(())
}
