//! `stereopolicy import`: a policy trained elsewhere into our checkpoint format, so that `eval`
//! and `serve` run it: LeRobot's `DiffusionPolicy` (what `save_pretrained` writes) or a Diffusion
//! Policy checkpoint exported by tools/export_diffusion_policy.py (see sp_import for what is
//! translated and what is refused).

use std::path::{Path, PathBuf};

use anyhow::Context;
use burn::prelude::*;
use sp_import::{Provenance, import_policy};

#[derive(clap::Args, Debug, Clone)]
pub struct ImportArgs {
    /// A LeRobot policy folder (config.json, model.safetensors, policy_preprocessor.json, ...),
    /// a LeRobot training checkpoint folder holding `pretrained_model/`, or the folder
    /// tools/export_diffusion_policy.py wrote from a Diffusion Policy `.ckpt`.
    #[arg(long)]
    pub from: PathBuf,
    /// The checkpoint folder to write (replaced atomically).
    #[arg(long)]
    pub out: PathBuf,
}

/// Refuses an output folder whose replacement would lose something: `save` replaces its folder
/// whole, so `--out` must be new, or a checkpoint of ours (a re-import), and must not hold the
/// source. Paths are compared after resolving `..` and links (the parent is created first).
fn check_out(from: &Path, out: &Path) -> anyhow::Result<()> {
    let Some(name) = out.file_name() else {
        anyhow::bail!("--out {} names no folder", out.display());
    };
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    let out = parent.canonicalize()?.join(name);
    if out.exists() && !out.join("policy.json").is_file() {
        anyhow::bail!(
            "--out {} exists and is not one of our checkpoints (no policy.json); writing the checkpoint there would replace it: choose a new folder",
            out.display()
        );
    }
    if let Ok(from) = from.canonicalize()
        && from.starts_with(&out)
    {
        anyhow::bail!(
            "--out {} holds the policy being imported ({}); writing the checkpoint there would replace it: choose another folder",
            out.display(),
            from.display()
        );
    }
    Ok(())
}

pub fn run(args: ImportArgs) -> anyhow::Result<()> {
    check_out(&args.from, &args.out)?;
    let imported = import_policy(&args.from, &Device::flex())?;
    let policy = &imported.policy;
    policy.save(&args.out)?;
    let config = policy.config();
    let sampler = config.scheduler.label();
    let serve = format!("stereopolicy serve --checkpoint {}", args.out.display());
    Provenance {
        source: imported.source.display().to_string(),
        format: imported.format.into(),
        cameras: imported.cameras.clone(),
        state_key: imported.state_key.clone(),
        sampler: sampler.clone(),
    }
    .write(&args.out)?;
    let params = sp_policy::count_params(policy);
    let images = config.encoder.images().map_or_else(String::new, |i| {
        format!(
            "{}x{} images, centre crop {}x{}",
            i.image_size[0], i.image_size[1], i.crop_size[0], i.crop_size[1]
        )
    });
    let what = match imported.format {
        sp_import::diffusion_policy::FORMAT => "Diffusion Policy DiffusionUnetHybridImagePolicy",
        _ => "LeRobot DiffusionPolicy",
    };
    println!(
        "imported {what} {} -> {}",
        imported.source.display(),
        args.out.display()
    );
    println!(
        "  cameras: {} (images, crop: {images:?})",
        imported.cameras.join(", ")
    );
    println!(
        "  state {} ({}), action {}; To {}, horizon {}, Ta {}; UNet {:?}; {} parameters",
        config.state_dim,
        imported.state_key,
        config.action_dim,
        config.obs_steps,
        config.horizon,
        config.action_steps,
        config.unet.down_dims,
        params.trainable + params.frozen
    );
    println!(
        "  sampler: {sampler} (serve and eval use it, and these cameras in this order, unless --scheduler / --cameras say otherwise)"
    );
    let state = match imported.state_key.as_str() {
        sp_serve::mapping::STATE_KEY => imported.state_key.clone(),
        parts => format!("{} (= {parts}, concatenated)", sp_serve::mapping::STATE_KEY),
    };
    println!(
        "serve it: {serve}   # requests send {} and {state}",
        imported.cameras.join(", ")
    );
    Ok(())
}
