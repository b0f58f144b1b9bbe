//! `stereopolicy collect`: expert demonstrations on a benchmark task, written as a LeRobot v3
//! dataset (atomically: an interrupted run leaves no dataset folder).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

use anyhow::Context;
use sp_data::{Episode, ImageStorage, LeRobotWriter};
use sp_sim::EnvConfig;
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
    let started = std::time::Instant::now();
    let mut writer = LeRobotWriter::create(out, dataset_spec(config).with_image_storage(storage))?;
    let bar = crate::progress::progress_bar(episodes as u64, "collect");
    let workers = workers.max(1);
    // Seeds are dealt round-robin; results come back in any order and are written in seed order.
    let (tx, rx) = mpsc::channel::<(u64, Result<Option<Episode>, sp_sim::SimError>)>();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut kept = 0;
    let mut frames = 0;
    let mut tried = 0;
    std::thread::scope(|scope| -> anyhow::Result<()> {
        for w in 0..workers {
            let tx = tx.clone();
            let stop = &stop;
            scope.spawn(move || {
                let mut seed = first_seed + w as u64;
                let mut env: Option<sp_sim::Env> = None;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let episode = sp_sim::Env::next(env.take(), config, seed).and_then(|mut e| {
                        let episode = expert_episode(&mut e);
                        env = Some(e);
                        episode
                    });
                    if tx.send((seed, episode)).is_err() {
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
                while kept < episodes {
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
    let path = writer.finish()?;
    let scene = crate::args::SceneArgs::of_env(config);
    crate::scene_record::write(&path.join(crate::scene_record::DATASET_FILE), &scene)?;
    Ok(Collected {
        path,
        episodes: kept,
        frames,
        tried,
        seconds: started.elapsed().as_secs_f64(),
    })
}

pub fn run(args: CollectArgs) -> anyhow::Result<()> {
    let config = EnvConfig {
        depth: args.depth,
        ..args.scene.env_config()
    };
    let storage = ImageStorage::video_if(args.video);
    let c = collect(
        &config,
        args.episodes,
        args.seed,
        args.workers,
        storage,
        &args.out,
    )?;
    println!(
        "{}: {} episodes, {} frames of task {} ({} seeds tried: expert success {:.0}%), {:.1} s ({:.0} frames/s)",
        c.path.display(),
        c.episodes,
        c.frames,
        args.scene.task.name(),
        c.tried,
        100.0 * c.episodes as f64 / c.tried.max(1) as f64,
        c.seconds,
        c.frames as f64 / c.seconds
    );
    Ok(())
}
