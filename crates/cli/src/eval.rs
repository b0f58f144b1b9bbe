//! `stereopolicy eval`: closed-loop success rate of a checkpoint on held-out seeds.

use std::path::PathBuf;

use burn::prelude::*;
use sp_diffusion::SchedulerConfig;
use sp_eval::{Actor, EvalReport, LocalActor, RemoteActor, evaluate, rollout_sheet};
use sp_policy::DiffusionPolicy;

use crate::args::SceneArgs;

/// The sampler policies trained here are evaluated and served with unless told otherwise
/// (they train with DDPM-100).
pub fn eval_sampler() -> SchedulerConfig {
    SchedulerConfig::ddim(16)
}

/// A checkpoint ready to act: with `sampler` when given; else an imported policy with its own
/// sampler (it says so in imported.json); else a policy trained here with [`eval_sampler`].
/// Prepared to act ([`DiffusionPolicy::for_inference`]: frozen BatchNorms folded, no feature
/// caches).
pub fn load_for_inference(
    dir: &std::path::Path,
    sampler: Option<&SchedulerConfig>,
) -> anyhow::Result<DiffusionPolicy> {
    let policy = DiffusionPolicy::load(dir, &Device::flex())?.for_inference();
    Ok(match (sampler, sp_import::Provenance::read(dir)?) {
        (Some(sampler), _) => policy.with_scheduler(sampler.clone())?,
        (None, Some(_)) => policy,
        (None, None) => policy.with_scheduler(eval_sampler())?,
    })
}

#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// A checkpoint folder to evaluate in this process.
    #[arg(long, required_unless_present = "server", conflicts_with = "server")]
    pub checkpoint: Option<PathBuf>,
    /// Or a policy server to drive through the openpi protocol (`ws://127.0.0.1:8000`).
    #[arg(long)]
    pub server: Option<String>,
    /// The server's API key.
    #[arg(long, requires = "server")]
    pub api_key: Option<String>,
    /// The scene [default: the one the checkpoint's training data was recorded in (its
    /// scene.json), else the flags' defaults].
    #[command(flatten)]
    pub scene: SceneArgs,
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Offset of the held-out seeds (from sp_eval::EVAL_SEED_BASE): 0, the development seeds, by
    /// default; `demo` reports on 500000, which no recipe may be tuned on.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sampler at inference, `ddim-N` or `ddpm`; by default ddim-16 (policies trained here train
    /// with DDPM-100), or an imported policy's own.
    #[arg(long, value_parser = crate::args::scheduler)]
    pub scheduler: Option<SchedulerConfig>,
    /// Output folder: results.json, rollouts.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Evaluate on one of LeRobot's ALOHA tasks (`transfer-cube`, `insertion`) in place of
    /// `--task`: the stereo pair on `top` at the size the policy was trained on (a server's
    /// policy: `--image-size`), 14-D joint state and actions, 400 steps as LeRobot evaluates them.
    #[arg(long, value_parser = crate::args::kebab::<sp_sim::aloha::AlohaTask>)]
    pub aloha: Option<sp_sim::aloha::AlohaTask>,
    /// Also write a rerun recording (.rrd) of each rollout on the contact sheet into this folder:
    /// frames, states, actions and each chunk the policy returned (builds with `--features
    /// rerun`).
    #[arg(long)]
    pub rrd: Option<PathBuf>,
}

impl EvalArgs {
    /// A checkpoint evaluated in this process with the default sampler: `episodes` on the seeds
    /// from `seed`, results into `out`.
    pub fn local(
        checkpoint: &std::path::Path,
        scene: &SceneArgs,
        episodes: usize,
        seed: u64,
        out: PathBuf,
    ) -> Self {
        Self {
            checkpoint: Some(checkpoint.to_path_buf()),
            server: None,
            api_key: None,
            scene: scene.clone(),
            episodes,
            seed,
            scheduler: None,
            out,
            aloha: None,
            rrd: None,
        }
    }
}

pub fn eval(args: &EvalArgs, label: &str) -> anyhow::Result<EvalReport> {
    #[cfg(not(feature = "rerun"))]
    if args.rrd.is_some() {
        anyhow::bail!("--rrd: {}", crate::view::NO_RERUN);
    }
    let env_config = args.scene.env_config();
    let bar = crate::progress::progress_bar(args.episodes as u64, &format!("eval {label}"));
    let policy = match &args.checkpoint {
        Some(dir) => Some(load_for_inference(dir, args.scheduler.as_ref())?),
        None => None,
    };
    // The cameras the policy's views were trained on, how many views it reads and their image
    // size: the checkpoint's, or what its server says (no cameras: the dataset's own pairs).
    let (mut actor, training_cameras, views, image_size): (Box<dyn Actor>, _, _, _) =
        match (&policy, &args.server, &args.checkpoint) {
            (Some(policy), _, Some(dir)) => {
                let shape = policy.config().data_shape();
                (
                    Box::new(LocalActor::new(policy, args.seed)),
                    crate::camera_record::read(dir)?,
                    shape.views,
                    shape.image_size,
                )
            }
            (None, Some(url), _) => {
                let remote = RemoteActor::connect(url, args.api_key.as_deref())?;
                let mapping = remote.mapping().clone();
                let views = mapping.cameras.len();
                (
                    Box::new(remote),
                    mapping.training_cameras,
                    views,
                    mapping.image_size,
                )
            }
            _ => anyhow::bail!("give --checkpoint or --server"),
        };
    let (report, kept) = match args.aloha {
        Some(task) => {
            let views = sp_eval::aloha::AlohaViews::of_mapping(&training_cameras, views)?;
            sp_eval::aloha::evaluate_aloha(
                actor.as_mut(),
                task,
                image_size,
                views,
                args.scene.depth_model,
                args.episodes,
                args.seed,
                4,
                Some(&bar),
            )?
        }
        None => evaluate(
            actor.as_mut(),
            &env_config,
            args.episodes,
            args.seed,
            4,
            Some(&bar),
        )?,
    };
    bar.finish();
    std::fs::create_dir_all(&args.out)?;
    sp_io::write_bytes_atomically(
        &args.out.join("results.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    let rows: Vec<(String, sp_data::Image)> = kept
        .iter()
        .map(|episode| {
            let result = &episode.result;
            let outcome = if result.success { "success" } else { "failure" };
            let label = format!("seed {}: {outcome} after {} steps", result.seed, result.steps);
            (label, rollout_sheet(std::slice::from_ref(episode)))
        })
        .collect();
    crate::figure::labelled_rows(&rows)?.write_png(&args.out.join("rollouts.png"))?;
    #[cfg(feature = "rerun")]
    if let Some(dir) = &args.rrd {
        record_rollouts(dir, &kept, args, &env_config)?;
    }
    Ok(report)
}

/// One rerun recording per kept rollout, `<dir>/seed_<seed>.rrd`.
#[cfg(feature = "rerun")]
fn record_rollouts(
    dir: &std::path::Path,
    kept: &[sp_eval::RecordedRollout],
    args: &EvalArgs,
    env_config: &sp_sim::EnvConfig,
) -> anyhow::Result<()> {
    let (names, fps) = match args.aloha {
        Some(_) => {
            let motors = sp_sim::aloha::record::MOTOR_NAMES.map(String::from).to_vec();
            ((motors.clone(), motors), 1.0 / sp_sim::aloha::CONTROL_DT)
        }
        None => {
            let spec = sp_sim::record::dataset_spec(env_config);
            ((spec.state_names, spec.action_names), env_config.control_hz)
        }
    };
    std::fs::create_dir_all(dir)?;
    for rollout in kept {
        let seed = rollout.result.seed;
        let path = dir.join(format!("seed_{seed}.rrd"));
        crate::rrd::write_rollout(
            &path,
            &format!("eval_seed_{seed}"),
            rollout,
            (&names.0, &names.1),
            fps,
        )?;
    }
    println!(
        "{}: rerun recordings of {} rollouts (rerun {}/seed_<n>.rrd)",
        dir.display(),
        kept.len(),
        dir.display()
    );
    Ok(())
}

pub fn run(mut args: EvalArgs, given: &crate::recipe::Given) -> anyhow::Result<()> {
    if let Some(dir) = &args.checkpoint {
        let record = dir.join(crate::scene_record::CHECKPOINT_FILE);
        args.scene = crate::scene_record::evaluation_scene(&args.scene, given, Some(&record))?;
    }
    let report = eval(&args, "policy")?;
    println!(
        "success {:.1}% +- {:.1} over {} episodes ({:.1} s); results in {}",
        100.0 * report.success_rate,
        100.0 * report.stderr,
        report.episodes.len(),
        report.wall_secs,
        args.out.display()
    );
    if let Some(stages) = report.stages_reached() {
        println!("stages reached: {stages}");
    }
    Ok(())
}
