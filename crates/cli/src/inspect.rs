//! `stereopolicy inspect`: configurations as JSON, so users can check them against the paper
//! and the reference implementation.

use crate::args::kebab;
use anyhow::Context;
use burn::prelude::*;
use clap::{Args, Subcommand};
use serde_json::json;
use sp_diffusion::{SchedulerConfig, SchedulerKind};
use sp_policy::encoder::{EncoderVariant, ImageConfig, ObsEncoderModule};
use sp_policy::{PolicyPreset, count_params};

#[derive(Args)]
pub struct InspectArgs {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
enum What {
    /// Parameter count of each UNet component and the total.
    Unet {
        /// The policy preset whose UNet to count.
        #[arg(long, default_value = "cpu-small", value_parser = kebab::<PolicyPreset>)]
        preset: PolicyPreset,
        #[arg(long)]
        action_dim: usize,
        /// Global condition dimension (observation features of all To steps).
        #[arg(long)]
        cond_dim: usize,
        #[arg(long, default_value_t = 16)]
        horizon: usize,
    },
    /// Tokens per image, parameter counts (trainable, frozen) and output width of an encoder.
    Encoder {
        #[arg(long, default_value = "stereo", value_parser = kebab::<EncoderVariant>)]
        variant: EncoderVariant,
        /// The policy preset whose encoder to count.
        #[arg(long, default_value = "cpu-small", value_parser = kebab::<PolicyPreset>)]
        preset: PolicyPreset,
        /// Image height and width as recorded.
        #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [84, 84])]
        image_size: Vec<usize>,
        #[arg(long, default_value_t = 1)]
        views: usize,
    },
    /// A dataset's format, episodes, frames, fps, features, camera pairs with their calibration,
    /// and statistics, from its metadata alone (no frames are decoded unless `--sheet`).
    Dataset {
        /// The dataset: a LeRobot v3 folder or a robomimic HDF5 file.
        path: std::path::PathBuf,
        /// Also write a contact sheet to this PNG: a row per episode (the first
        /// `--sheet-episodes`), six frames from its first to its last, of `--sheet-camera`.
        #[arg(long)]
        sheet: Option<std::path::PathBuf>,
        #[arg(long, default_value_t = 3, requires = "sheet")]
        sheet_episodes: usize,
        /// The camera on the sheet (a feature key, `observation.images.top_left`) [default: the
        /// first].
        #[arg(long, requires = "sheet")]
        sheet_camera: Option<String>,
    },
    /// Betas, cumulative alphas and inference timesteps of a scheduler.
    Scheduler {
        #[arg(long, default_value = "ddpm", value_parser = kebab::<SchedulerKind>)]
        kind: SchedulerKind,
        #[arg(long, default_value_t = 100)]
        inference_steps: usize,
    },
}

/// A camera at the origin (identity pose) for view `view`, for counting parameters.
fn placeholder_camera(view: usize) -> sp_policy::encoder::ViewCamera {
    let identity = std::array::from_fn(|r| std::array::from_fn(|c| if r == c { 1.0 } else { 0.0 }));
    sp_policy::encoder::ViewCamera {
        view,
        camera: sp_data::point_cloud::PinholeCamera {
            intrinsics: [1.0, 1.0, 0.0, 0.0],
            world_from_camera: identity,
        },
    }
}

pub fn run(args: InspectArgs) -> anyhow::Result<()> {
    let value = match args.what {
        What::Unet {
            preset,
            action_dim,
            cond_dim,
            horizon,
        } => {
            let config = preset.unet().config(action_dim, cond_dim, horizon);
            let model = config.init(&Device::flex()).context("building the UNet")?;
            json!({ "config": config, "params": model.param_counts() })
        }
        What::Encoder {
            variant,
            preset,
            image_size,
            views,
        } => {
            let size = [image_size[0], image_size[1]];
            let mut config = preset.encoder(variant, ImageConfig::new(views, size));
            // Encoders that lift depth are counted with every view calibrated (a dataset's
            // calibration fills these when training).
            if let Some(cameras) = config.world_cameras_mut() {
                *cameras = (0..views).map(placeholder_camera).collect();
            }
            let device = Device::flex().autodiff();
            let encoder = ObsEncoderModule::new(&config, &device).context("building the encoder")?;
            let params = encoder.as_ref().map(count_params).unwrap_or_default();
            let grid = config.token_grid();
            json!({
                "config": config,
                "token_grid": grid,
                "tokens_per_image": grid.map(|[h, w]| h * w),
                "params": params,
                "feature_dim_per_step": config.feature_dim(),
            })
        }
        What::Dataset {
            path,
            sheet,
            sheet_episodes,
            sheet_camera,
        } => {
            if let Some(png) = &sheet {
                crate::inspect_dataset::write_sheet(&path, sheet_episodes, sheet_camera.as_deref(), png)?;
            }
            crate::inspect_dataset::describe(&path)?
        }
        What::Scheduler {
            kind,
            inference_steps,
        } => {
            let config = SchedulerConfig {
                kind,
                inference_steps,
                ..SchedulerConfig::ddpm()
            };
            let scheduler = config.build().context("building the scheduler")?;
            let schedule = scheduler.schedule();
            json!({
                "config": config,
                "betas": schedule.betas,
                "alphas_cumprod": schedule.alphas_cumprod,
                "timesteps": scheduler.timesteps(),
            })
        }
    };
    // A reader that stops early (`| head`) is not an error.
    use std::io::Write;
    match writeln!(std::io::stdout(), "{}", serde_json::to_string_pretty(&value)?) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}
