//! `stereopolicy`: the command-line entry point of StereoPolicy-rs.

mod args;
mod bench;
mod collect;
mod demo;
mod eval;
mod inspect;
mod jsonl;
mod periodic_eval;
mod plot;
mod recipe;
mod render;
mod serve;
mod train;
mod train_synthetic;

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
    Inspect(inspect::InspectArgs),
    /// Train a low-dim diffusion policy on synthetic reaching trajectories and evaluate it.
    TrainSynthetic(train_synthetic::TrainSyntheticArgs),
    /// Measure latency and throughput; prints a table.
    Bench(bench::BenchArgs),
    /// Record expert demonstrations on a benchmark task as a LeRobot v3 dataset.
    Collect(collect::CollectArgs),
    /// The main job: collect demonstrations, train StereoPolicy-DP and RGB-DP, evaluate both.
    Demo(demo::DemoArgs),
    /// Train a diffusion policy (any encoder variant) on a recorded dataset.
    Train(train::TrainArgs),
    /// Closed-loop success rate of a checkpoint on held-out seeds of a benchmark task.
    Eval(eval::EvalArgs),
    /// Serve a checkpoint over the openpi websocket protocol (robots and simulators connect).
    Serve(serve::ServeArgs),
    /// Render a benchmark scene's cameras as a contact sheet (left, right, depth, wrist).
    Render(render::RenderArgs),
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
        Command::Collect(args) => collect::run(args),
        Command::Train(args) => train::run(args, &given),
        Command::Demo(args) => demo::run(args, &given),
        Command::Eval(args) => eval::run(args),
        Command::Serve(args) => serve::run(args),
    }
}
