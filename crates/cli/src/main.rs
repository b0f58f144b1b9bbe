//! `stereopolicy`: the command-line entry point of StereoPolicy-rs.

mod args;
mod bench;
mod camera_record;
mod collect;
mod compare;
mod convert;
mod demo;
mod eval;
mod figure;
mod import;
mod inspect;
mod inspect_dataset;
mod jsonl;
mod periodic_eval;
mod plot;
mod progress;
mod recipe;
mod render;
mod rig;
#[cfg(feature = "rerun")]
mod rrd;
mod scene_record;
mod serve;
mod study;
mod train;
mod train_synthetic;
mod view;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "stereopolicy",
    version,
    about = "Stereo visuomotor diffusion policies in Rust"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print a configuration's structure as JSON (parameter counts, schedules).
    #[command(
        after_long_help = "Examples:\n  stereopolicy inspect unet --preset paper --action-dim 10 --cond-dim 274\n  stereopolicy inspect encoder --variant stereo --preset paper --image-size 84 84"
    )]
    Inspect(inspect::InspectArgs),
    /// Train a low-dim diffusion policy on synthetic reaching trajectories and evaluate it.
    #[command(after_long_help = "Example:\n  stereopolicy train-synthetic --steps 1000 --prediction epsilon")]
    TrainSynthetic(train_synthetic::TrainSyntheticArgs),
    /// Measure latency and throughput; prints a table.
    #[command(
        after_long_help = "Examples:\n  stereopolicy bench latency --pytorch .venv/bin/python     # the paper setup beside PyTorch\n  stereopolicy bench train-step --workers 2 --variants stereo,rgb"
    )]
    Bench(bench::BenchArgs),
    /// Record expert demonstrations on a benchmark task as a LeRobot v3 dataset.
    #[command(
        after_long_help = "Examples:\n  stereopolicy collect --task reach --episodes 100 --out data/reach\n  stereopolicy collect --task pick-place --episodes 200 --depth --wrist --out data/pick"
    )]
    Collect(collect::CollectArgs),
    /// Write any dataset we read (LeRobot v2.1 / v3.0, robomimic HDF5) as LeRobot v3.0.
    #[command(
        after_long_help = "Examples:\n  stereopolicy convert --dataset old-v21 --out new-v30 --video\n  stereopolicy convert --dataset lift.hdf5 --stereo left=agentview_left_image,right=agentview_right_image --out lift"
    )]
    Convert(convert::ConvertArgs),
    /// Turn a policy trained elsewhere (LeRobot's DiffusionPolicy, Diffusion Policy's hybrid
    /// image policy) into a checkpoint that eval and serve run.
    #[command(
        after_long_help = "Examples:\n  stereopolicy import --from outputs/train/pusht/checkpoints/last/pretrained_model --out runs/pusht-imported\n  python tools/export_diffusion_policy.py data/outputs/<run>/checkpoints/latest.ckpt dp-export && stereopolicy import --from dp-export --out runs/dp-imported"
    )]
    Import(import::ImportArgs),
    /// The main job: collect demonstrations, train StereoPolicy-DP and RGB-DP, evaluate both.
    #[command(
        after_long_help = "Examples:\n  stereopolicy demo                                  # reach, 1000 demos, about 16 min on 2 cores\n  stereopolicy demo --quick                          # a half-minute smoke run\n  stereopolicy demo --config out/demo/recipe.toml    # rerun a demo from its recipe"
    )]
    Demo(demo::DemoArgs),
    /// Train a diffusion policy (any encoder variant) on a recorded dataset.
    #[command(
        after_long_help = "Examples:\n  stereopolicy train --dataset data/reach --variant stereo --out runs/stereo\n  stereopolicy train --dataset data/reach --preset paper --steps 200000 --out runs/paper\n  stereopolicy train --config runs/stereo/recipe.toml --out runs/again   # the same run\n  stereopolicy train --resume --out runs/stereo                          # after a kill"
    )]
    Train(train::TrainArgs),
    /// Closed-loop success rate of a checkpoint on held-out seeds of a benchmark task.
    #[command(
        after_long_help = "Examples:\n  stereopolicy eval --checkpoint runs/stereo/checkpoint --episodes 50 --out runs/stereo/eval\n  stereopolicy eval --server ws://127.0.0.1:8000 --episodes 50 --out runs/served"
    )]
    Eval(eval::EvalArgs),
    /// Serve a checkpoint over the openpi websocket protocol (robots and simulators connect).
    #[command(
        after_long_help = "Examples:\n  stereopolicy serve --checkpoint runs/stereo/checkpoint --scheduler ddim-8\n  STEREOPOLICY_API_KEY=... stereopolicy serve --checkpoint runs/stereo/checkpoint --host 0.0.0.0"
    )]
    Serve(serve::ServeArgs),
    /// The paper's studies on the built-in benchmark (resumable; report.md + PNG + JSON).
    #[command(
        after_long_help = "Examples:\n  stereopolicy study modalities --task reach                      # six methods, about 1-2 h on 2 cores\n  stereopolicy study modalities --task hang --budget full         # 3 training seeds, 5 checkpoints each\n  stereopolicy study modalities --methods stereo,rgb,pcd-dp3 --demos 200 --steps 500"
    )]
    Study(study::StudyArgs),
    /// Evaluations side by side: success per run, mean and spread per method over its runs
    /// (training seeds), per-seed paired counts and the exact McNemar test between methods.
    #[command(
        after_long_help = "Examples:\n  stereopolicy compare stereo=runs/stereo/eval rgb=runs/rgb/eval\n  stereopolicy compare stereo=s0/eval stereo=s1/eval rgb=r0/eval rgb=r1/eval --out cmp   # two training seeds each"
    )]
    Compare(compare::CompareArgs),
    /// Render a benchmark scene's cameras as a contact sheet (left, right, depth, wrist).
    #[command(
        after_long_help = "Example:\n  stereopolicy render --task hang --wrist --baseline-m 0.1 --out scene.png"
    )]
    Render(render::RenderArgs),
    /// Plan a stereo camera: baseline / distance against the paper's band, disparity in pixels
    /// and encoder tokens over the workspace, depth resolution, left/right overlap.
    #[command(
        after_long_help = "Examples:\n  stereopolicy rig --distance-m 0.8                       # recommends a baseline\n  stereopolicy rig --distance-m 0.8 --baseline-m 0.06 --image-size 84 84 --preset paper\n  stereopolicy rig --distance-m 1.0 --dataset data/my-rig --json"
    )]
    Rig(rig::RigArgs),
    /// Write rerun recordings (.rrd) of a dataset's episodes: cameras, depth, state, action
    /// (needs a build with `--features rerun`).
    #[command(
        after_long_help = "Examples:\n  stereopolicy view data/reach --episodes 0,1      # data/reach-rrd/episode_000000.rrd ...\n  rerun data/reach-rrd/episode_000000.rrd          # the rerun viewer 0.36\n  stereopolicy eval --checkpoint runs/stereo/checkpoint --rrd runs/stereo/eval-rrd   # rollouts"
    )]
    View(view::ViewArgs),
}

fn main() -> anyhow::Result<()> {
    let matches = Cli::command().get_matches();
    // Flags given on the command line override recipe files; clap's defaults do not.
    let given = matches
        .subcommand()
        .map_or_else(recipe::Given::default, |(_, m)| recipe::Given::from_matches(m));
    match Cli::from_arg_matches(&matches)?.command {
        Command::Inspect(args) => inspect::run(args),
        Command::TrainSynthetic(args) => train_synthetic::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Render(args) => render::run(args),
        Command::Rig(args) => rig::run(args),
        Command::Collect(args) => collect::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Import(args) => import::run(args),
        Command::Train(args) => train::run(args, &given),
        Command::Demo(args) => demo::run(args, &given),
        Command::Eval(args) => eval::run(args, &given),
        Command::Serve(args) => serve::run(args),
        Command::Study(args) => study::run(args),
        Command::Compare(args) => compare::run(args),
        Command::View(args) => view::run(args),
    }
}
