//! `stereopolicy bench`: the arguments of each benchmark in `sp-bench`, which measures and
//! prints the tables (medians over repeats, beside the PyTorch peer with `--pytorch`).

use std::path::PathBuf;

use clap::{Args, Subcommand};
use sp_bench::{DeviceChoice, Peer};
use sp_diffusion::SchedulerConfig;
use sp_policy::PolicyPreset;
use sp_policy::encoder::EncoderVariant;

use crate::args::kebab;

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
    /// Python interpreter with torch: also run the PyTorch peer in the same run and print the
    /// ratio (benches that have one: unet, train-step, train-parts, latency).
    #[arg(long, global = true)]
    pytorch: Option<PathBuf>,
    /// The folder of the peer's scripts (`bench/` of the repository) [default: found from the
    /// binary or the current folder].
    #[arg(long, global = true, requires = "pytorch")]
    peer_dir: Option<PathBuf>,
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Batch-1 UNet forward, cached denoising step, and full DDPM/DDIM sampling.
    Unet {
        #[arg(long, default_value = "cpu-small", value_parser = kebab::<PolicyPreset>)]
        preset: PolicyPreset,
        #[arg(long, default_value_t = 10)]
        action_dim: usize,
        #[arg(long, default_value_t = 274)]
        cond_dim: usize,
        /// Rounds after one warm-up; each times the forward and the step 5 times and each
        /// sampling loop once, ours and the PyTorch peer's alternating.
        #[arg(long, alias = "repeats", default_value_t = 5)]
        rounds: usize,
    },
    /// One training step (loss, backward, AdamW) of the whole policy, per encoder variant.
    TrainStep {
        #[arg(long, default_value = "cpu-small", value_parser = kebab::<PolicyPreset>)]
        preset: PolicyPreset,
        #[arg(long, default_value_t = 64)]
        batch_size: usize,
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [64, 64])]
        image_size: Vec<usize>,
        #[arg(long, default_value_t = 1)]
        views: usize,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Encoder variants to time (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "stereo,rgb,multi-view", value_parser = kebab::<EncoderVariant>)]
        variants: Vec<EncoderVariant>,
        /// Data-parallel workers sharing the batch, as `train --workers` (1: one thread).
        #[arg(long, default_value_t = 1)]
        workers: usize,
        /// Also write the rows (and the PyTorch peer's) as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Compute device: cpu (burn Flex), or wgpu / cuda in builds with that feature.
        #[arg(long, value_enum, default_value = "cpu")]
        device: DeviceChoice,
    },
    /// Where a StereoPolicy-DP training step spends its time: the backbone, FPN, Stereo
    /// Transformer and UNet + loss each alone, forward and backward.
    TrainParts {
        #[arg(long, default_value = "cpu-small", value_parser = kebab::<PolicyPreset>)]
        preset: PolicyPreset,
        #[arg(long, default_value_t = 32)]
        batch_size: usize,
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [64, 64])]
        image_size: Vec<usize>,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Compute threads on both sides.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Also write the rows (and the PyTorch peer's) as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Compute device: cpu (burn Flex), or wgpu / cuda in builds with that feature.
        #[arg(long, value_enum, default_value = "cpu")]
        device: DeviceChoice,
    },
    /// Inference latency in the paper's setup (2 stereo views of 84x84, batch 1, Da 7):
    /// encoding, one denoising step, end to end with DDPM-100 / DDIM-16 / DDIM-8.
    Latency {
        #[arg(long, value_delimiter = ',', default_value = "rgb,stereo", value_parser = kebab::<EncoderVariant>)]
        variants: Vec<EncoderVariant>,
        #[arg(long, default_value = "paper", value_parser = kebab::<PolicyPreset>)]
        preset: PolicyPreset,
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [84, 84])]
        image_size: Vec<usize>,
        /// Rounds; each times every row once (the denoising step 5 times), ours and the PyTorch
        /// peer's alternating.
        #[arg(long, alias = "repeats", default_value_t = 5)]
        rounds: usize,
        /// End-to-end samplers to time.
        #[arg(long, value_delimiter = ',', default_value = "ddpm-100,ddim-16,ddim-8", value_parser = crate::args::scheduler)]
        samplers: Vec<SchedulerConfig>,
        /// Compute device: cpu (burn Flex), or wgpu / cuda in builds with that feature.
        #[arg(long, value_enum, default_value = "cpu")]
        device: DeviceChoice,
        /// Also write the rows as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Benchmark simulation speed per task: env steps/s and rendered stereo pairs/s, one worker.
    Sim {
        #[arg(long, value_delimiter = ',', default_value = "reach,pick-place,insert,hang", value_parser = kebab::<sp_sim::TaskKind>)]
        tasks: Vec<sp_sim::TaskKind>,
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [64, 64])]
        image_size: Vec<usize>,
        /// Add the wrist stereo camera as a second view.
        #[arg(long)]
        wrist: bool,
        /// Seconds per measurement.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
    },
    /// Round-trip latency of `serve` on loopback with 1 and more concurrent clients.
    Serve {
        /// A checkpoint to serve; without one, an untrained StereoPolicy-DP of --preset.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Serve the checkpoint with its frozen BatchNorms as they are, not folded into the
        /// convolutions as `serve` does (what folding saves, measured).
        #[arg(long, requires = "checkpoint")]
        keep_batch_norm: bool,
        /// The untrained policy's preset (without --checkpoint).
        #[arg(long, default_value = "cpu-small", value_parser = kebab::<PolicyPreset>)]
        preset: PolicyPreset,
        /// The untrained policy's image size (one stereo view).
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [64, 64])]
        image_size: Vec<usize>,
        #[arg(long, value_delimiter = ',', default_value = "ddim-8,ddpm-100", value_parser = crate::args::scheduler)]
        schedulers: Vec<SchedulerConfig>,
        #[arg(long, value_delimiter = ',', default_value = "1,8")]
        clients: Vec<usize>,
        /// The server's `--max-batch` values to compare (1: one request at a time).
        #[arg(long, value_delimiter = ',', default_value = "1,8")]
        max_batch: Vec<usize>,
        /// The server's `--inference-workers` values to compare.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        inference_workers: Vec<usize>,
        /// Timed requests per client.
        #[arg(long, default_value_t = 30)]
        requests: usize,
        /// Also write the rows and the machine as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Video decode and encode speed (AV1, H.264) of rendered frames, bytes against PNG, and
    /// the round-trip error: what reading a LeRobot video dataset costs here.
    #[cfg(feature = "video")]
    Decode {
        /// Square frame sizes, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "84,224")]
        sizes: Vec<usize>,
        /// Frames per clip.
        #[arg(long, default_value_t = 300)]
        frames: usize,
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    sp_bench::setup::set_commit(crate::recipe::COMMIT);
    let peer = args
        .pytorch
        .map(|python| Peer::new(python, args.peer_dir))
        .transpose()?;
    let peer = peer.as_ref();
    let size = |s: &[usize]| [s[0], s[1]];
    match args.what {
        BenchWhat::Latency {
            variants,
            preset,
            image_size,
            rounds,
            samplers,
            device,
            json,
        } => {
            let setup = sp_bench::latency::LatencySetup {
                variants,
                preset,
                size: size(&image_size),
                rounds,
                samplers,
                device,
            };
            sp_bench::latency::run(&setup, peer, json)
        }
        BenchWhat::Sim {
            tasks,
            image_size,
            wrist,
            seconds,
        } => sp_bench::sim::run(&tasks, size(&image_size), wrist, seconds),
        BenchWhat::Serve {
            checkpoint,
            keep_batch_norm,
            preset,
            image_size,
            schedulers,
            clients,
            max_batch,
            inference_workers,
            requests,
            json,
        } => sp_bench::serve::run(
            match checkpoint {
                Some(dir) => sp_bench::serve::PolicySource::Checkpoint { dir, keep_batch_norm },
                None => sp_bench::serve::PolicySource::Untrained {
                    preset,
                    size: [image_size[0], image_size[1]],
                },
            },
            &sp_bench::serve::Grid {
                schedulers,
                clients,
                max_batch,
                workers: inference_workers,
            },
            requests,
            json,
        ),
        #[cfg(feature = "video")]
        BenchWhat::Decode {
            sizes,
            frames,
            repeats,
        } => sp_bench::decode::run(&sizes, frames, repeats),
        BenchWhat::Unet {
            preset,
            action_dim,
            cond_dim,
            rounds,
        } => sp_bench::unet::run(
            sp_bench::unet::UnetSetup {
                preset,
                action_dim,
                cond_dim,
                rounds,
            },
            peer,
        ),
        BenchWhat::TrainParts {
            preset,
            batch_size,
            image_size,
            repeats,
            threads,
            device,
            json,
        } => sp_bench::train_parts::run(
            sp_bench::train_parts::PartsSetup {
                preset,
                batch: batch_size,
                size: size(&image_size),
                repeats,
                threads,
                device,
            },
            peer,
            json,
        ),
        BenchWhat::TrainStep {
            preset,
            batch_size,
            image_size,
            views,
            repeats,
            variants,
            workers,
            device,
            json,
        } => sp_bench::train_step::run(
            sp_bench::train_step::TrainStepSetup {
                preset,
                batch: batch_size,
                size: size(&image_size),
                views,
                repeats,
                workers,
                device,
            },
            &variants,
            peer,
            json,
        ),
    }
}
