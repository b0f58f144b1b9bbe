//! `stereopolicy collect`: expert demonstrations on a benchmark task, written as a LeRobot v3
//! dataset (atomically: an interrupted run leaves no dataset folder).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

use anyhow::Context;
use sp_data::{DatasetSpec, Episode, ImageStorage, LeRobotWriter};
use sp_sim::EnvConfig;
use sp_sim::aloha::cameras::AlohaCameras;
use sp_sim::aloha::{AlohaEnv, AlohaTask};
use sp_sim::depth_sensor::DepthModel;
use sp_sim::record::{dataset_spec, expert_episode};

use crate::args::SceneArgs;

#[derive(clap::Args, Debug)]
pub struct CollectArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Successful demonstrations to keep.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// First seed; episodes use seeds seed, seed + 1, ... (failed expert runs are skipped).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The dataset folder to create (must not exist).
    #[arg(long)]
    pub out: PathBuf,
    /// Parallel simulation workers (each renders on its own EGL context).
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Also record the left camera's depth of each view (`observation.depth.<view>_left`,
    /// 16-bit PNG millimetres), for depth and point-cloud baselines.
    #[arg(long)]
    pub depth: bool,
    /// Record one of LeRobot's ALOHA tasks (gym-aloha's models; `transfer-cube`, `insertion`)
    /// with its scripted expert instead of `--task`, at `--image-size` (LeRobot's aloha
    /// datasets are 480 640): `observation.images.top` as gym-aloha renders it, the stereo pair
    /// on it (`top_left`, `top_right`), 14-D state and action at 50 fps; with `--depth`, the
    /// pair's left depth (`observation.depth.top_left`) as `--depth-model` reads it; with
    /// `--wrist`, a stereo pair on each gripper (`left_wrist_left`, ..., 3 cm, centred on
    /// gym-aloha's wrist cameras).
    #[arg(long, value_parser = crate::args::kebab::<AlohaTask>)]
    pub aloha: Option<AlohaTask>,
    /// Store the camera images as video, as LeRobot does by default (AV1 through libsvtav1,
    /// yuv420p, GOP 2, CRF 30: lossy, about a tenth of the PNG size); depth stays 16-bit PNG.
    #[arg(long)]
    pub video: bool,
}

/// What a collection produced.
#[derive(Debug)]
pub struct Collected {
    pub path: PathBuf,
    pub episodes: usize,
    pub frames: usize,
    /// Seeds tried (successes + expert failures).
    pub tried: usize,
    pub seconds: f64,
}

/// Records `episodes` successful expert episodes from seeds `first_seed..`, in seed order, with
/// the camera images stored as `storage`.
pub fn collect(
    config: &EnvConfig,
    episodes: usize,
    first_seed: u64,
    workers: usize,
    storage: ImageStorage,
    out: &Path,
) -> anyhow::Result<Collected> {
    let scene = serde_json::to_string_pretty(&crate::args::SceneArgs::of_env(config))?;
    record(
        dataset_spec(config).with_image_storage(storage),
        Some((Path::new(crate::scene_record::DATASET_FILE), scene.as_bytes())),
        episodes,
        first_seed,
        workers,
        out,
        |env: &mut Option<sp_sim::Env>, seed| {
            let mut e = sp_sim::Env::next(env.take(), config, seed)?;
            let episode = expert_episode(&mut e);
            *env = Some(e);
            episode
        },
    )
}

/// The demonstrations and image size the ALOHA demo and studies record unless told otherwise:
/// 50 as LeRobot's aloha_sim datasets, a fifth of gym-aloha's 480x640 with the aspect kept.
pub const ALOHA_EPISODES: usize = 50;
pub const ALOHA_IMAGE_SIZE: [usize; 2] = [96, 128];

/// What an ALOHA dataset records: the task, images of `size` [H, W] from `top` and the pair on
/// it, with `wrist` the pair on each gripper too, and each pair's left depth through `depth`
/// when Some.
#[derive(Debug, Clone, Copy)]
pub struct AlohaRecording {
    pub task: AlohaTask,
    pub size: [usize; 2],
    pub wrist: bool,
    pub depth: Option<DepthModel>,
}

/// Records `episodes` successful scripted demonstrations of `recording` from seeds
/// `first_seed..`.
pub fn collect_aloha(
    recording: AlohaRecording,
    episodes: usize,
    first_seed: u64,
    workers: usize,
    storage: ImageStorage,
    out: &Path,
) -> anyhow::Result<Collected> {
    let AlohaRecording {
        task,
        size,
        wrist,
        depth,
    } = recording;
    let spec = sp_sim::aloha::record::dataset_spec(&AlohaEnv::new(task, 0)?, size, wrist, depth.is_some())?;
    record(
        spec.with_image_storage(storage),
        None,
        episodes,
        first_seed,
        workers,
        out,
        |state: &mut Option<(AlohaEnv, AlohaCameras)>, seed| {
            if state.is_none() {
                let env = AlohaEnv::new(task, 0)?;
                let cameras = AlohaCameras::new(env.data().model(), size, wrist, depth)?;
                *state = Some((env, cameras));
            }
            let (env, cameras) = state.as_mut().unwrap_or_else(|| unreachable!("made above"));
            let seed = sp_sim::aloha::gym_seed(seed)?;
            sp_sim::aloha::record::expert_episode(env, cameras, seed)
        },
    )
}

/// Seeds tried at most for `episodes` demonstrations: an expert below 10% success is refused
/// rather than searched for seeds forever.
fn max_tries(episodes: usize) -> usize {
    10 * episodes + 20
}

/// Writes `episodes` successful episodes from seeds `first_seed..` in seed order as a LeRobot
/// dataset in `out` (with the file `extra`, placed with it): `episode(state, seed)` runs on
/// `workers` threads, each keeping its own state (a simulation and its renderer) from seed to
/// seed; seeds are dealt round-robin and their results written in seed order.
fn record<S>(
    spec: DatasetSpec,
    extra: Option<(&Path, &[u8])>,
    episodes: usize,
    first_seed: u64,
    workers: usize,
    out: &Path,
    episode: impl Fn(&mut Option<S>, u64) -> Result<Option<Episode>, sp_sim::SimError> + Sync,
) -> anyhow::Result<Collected> {
    let started = std::time::Instant::now();
    let mut writer = LeRobotWriter::create(out, spec)?;
    let bar = crate::progress::progress_bar(episodes as u64, "collect");
    let workers = workers.max(1);
    let (tx, rx) = mpsc::channel::<(u64, Result<Option<Episode>, sp_sim::SimError>)>();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut kept = 0;
    let mut frames = 0;
    let mut tried = 0;
    std::thread::scope(|scope| -> anyhow::Result<()> {
        for w in 0..workers {
            let tx = tx.clone();
            let (stop, episode) = (&stop, &episode);
            scope.spawn(move || {
                let mut seed = first_seed + w as u64;
                let mut state: Option<S> = None;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    if tx.send((seed, episode(&mut state, seed))).is_err() {
                        break;
                    }
                    seed += workers as u64;
                }
            });
        }
        drop(tx);
        let mut pending = BTreeMap::new();
        let mut next = first_seed;
        let result = (|| -> anyhow::Result<()> {
            while kept < episodes {
                let (seed, episode) = rx.recv().context("simulation workers stopped")?;
                pending.insert(seed, episode.with_context(|| format!("seed {seed}"))?);
                // in seed order, and never past the limit (seeds arrive in bursts)
                while kept < episodes && tried < max_tries(episodes) {
                    let Some(episode) = pending.remove(&next) else {
                        break;
                    };
                    next += 1;
                    tried += 1;
                    if let Some(episode) = episode {
                        frames += episode.frames.len();
                        writer.add_episode(&episode)?;
                        kept += 1;
                        bar.inc(1);
                    }
                }
                bar.set_message(format!("{frames} frames, expert {kept}/{tried}"));
                if tried >= max_tries(episodes) && kept < episodes {
                    anyhow::bail!(
                        "the expert succeeded on {kept} of {tried} seeds from {first_seed}; stopped before \
                         recording {episodes} (no dataset written)"
                    );
                }
            }
            Ok(())
        })();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        // Drain so that workers blocked on send finish.
        while rx.try_recv().is_ok() {}
        drop(rx);
        result
    })?;
    bar.finish();
    if let Some((path, bytes)) = extra {
        writer.add_file(path, bytes)?;
    }
    Ok(Collected {
        path: writer.finish()?,
        episodes: kept,
        frames,
        tried,
        seconds: started.elapsed().as_secs_f64(),
    })
}

pub fn run(args: CollectArgs) -> anyhow::Result<()> {
    let storage = ImageStorage::video_if(args.video);
    let (c, task) = match args.aloha {
        Some(task) => {
            let size = [args.scene.image_size[0], args.scene.image_size[1]];
            let recording = AlohaRecording {
                task,
                size,
                wrist: args.scene.wrist,
                depth: args.depth.then_some(args.scene.depth_model),
            };
            let c = collect_aloha(
                recording,
                args.episodes,
                args.seed,
                args.workers,
                storage,
                &args.out,
            )?;
            (c, task.name())
        }
        None => {
            let config = EnvConfig {
                depth: args.depth,
                ..args.scene.env_config()
            };
            let c = collect(
                &config,
                args.episodes,
                args.seed,
                args.workers,
                storage,
                &args.out,
            )?;
            (c, args.scene.task.name())
        }
    };
    println!(
        "{}: {} episodes, {} frames of task {task} ({} seeds tried: expert success {:.0}%), {:.1} s ({:.0} frames/s)",
        c.path.display(),
        c.episodes,
        c.frames,
        c.tried,
        100.0 * c.episodes as f64 / c.tried.max(1) as f64,
        c.seconds,
        c.frames as f64 / c.seconds
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    /// An expert that rarely succeeds is refused after a bounded number of seeds, naming its
    /// rate, and leaves no dataset.
    #[test]
    fn a_failing_expert_is_refused_instead_of_searched_forever() {
        let out = std::env::temp_dir().join(format!("sp-failing-expert-{}", std::process::id()));
        let spec = sp_sim::record::dataset_spec(&crate::args::SceneArgs::default().env_config());
        let err = super::record(spec, None, 1, 0, 2, &out, |_: &mut Option<()>, _| Ok(None))
            .err()
            .map(|e| format!("{e:#}"))
            .unwrap_or_default();
        assert!(err.contains("the expert succeeded on 0 of 30 seeds"), "{err}");
        assert!(!out.exists());
    }
}
