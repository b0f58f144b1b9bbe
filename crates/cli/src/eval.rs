//! `stereopolicy eval`: closed-loop success rate of a checkpoint on held-out seeds.

use std::path::PathBuf;

use burn::prelude::*;
use sp_diffusion::SchedulerConfig;
use sp_eval::{EvalReport, evaluate, rollout_sheet};
use sp_policy::DiffusionPolicy;

use crate::args::SceneArgs;

#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    #[arg(long)]
    pub checkpoint: PathBuf,
    #[command(flatten)]
    pub scene: SceneArgs,
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Offset of the held-out seeds (from sp_eval::EVAL_SEED_BASE).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// DDIM steps at inference (the policy is trained with DDPM-100).
    #[arg(long, default_value_t = 16)]
    pub ddim_steps: usize,
    /// Output folder: results.json, rollouts.png.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn eval(args: &EvalArgs, label: &str) -> anyhow::Result<EvalReport> {
    let device = Device::flex();
    let policy = DiffusionPolicy::load(&args.checkpoint, &device)?
        .with_scheduler(SchedulerConfig::ddim(args.ddim_steps))?;
    let env_config = args.scene.env_config(false);
    let bar = crate::collect::progress_bar(args.episodes as u64, &format!("eval {label}"));
    let (report, kept) = evaluate(&policy, &env_config, args.episodes, args.seed, 4, Some(&bar))?;
    bar.finish();
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(
        args.out.join("results.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    sp_sim::sheet::write_png(&rollout_sheet(&kept), &args.out.join("rollouts.png"))?;
    Ok(report)
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let report = eval(&args, "policy")?;
    println!(
        "success {:.1}% +- {:.1} over {} episodes ({:.1} s); results in {}",
        100.0 * report.success_rate,
        100.0 * report.stderr,
        report.episodes.len(),
        report.wall_secs,
        args.out.display()
    );
    Ok(())
}
