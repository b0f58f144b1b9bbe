//! `study modalities`: the paper's main comparison (tables 1-2) on one benchmark task: every
//! observation modality trained with one recipe on one dataset (recorded with depth) and
//! evaluated on the study seeds, over several training seeds.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use sp_policy::encoder::EncoderVariant;

use super::StudyFlags;
use super::runner::{self, RunResult, RunSpec, StudyRecipe, mean_and_spread};
use crate::args::kebab_name;

/// The methods of the paper's comparison, in its table's order.
pub const METHODS: [(EncoderVariant, &str); 7] = [
    (EncoderVariant::Rgb, "RGB-DP"),
    (EncoderVariant::Rgbd, "RGBD-DP"),
    (EncoderVariant::Rgbd3dda, "RGBD-3DDA"),
    (EncoderVariant::PcdPointnet, "PCD-PointNet"),
    (EncoderVariant::PcdDp3, "PCD-DP3"),
    (EncoderVariant::MultiView, "Multi-View-DP"),
    (EncoderVariant::Stereo, "StereoPolicy-DP"),
];

#[derive(clap::Args, Debug)]
pub struct ModalitiesArgs {
    #[command(flatten)]
    pub study: StudyFlags,
    /// Methods to compare, by encoder variant [default: all seven].
    #[arg(long, value_delimiter = ',', value_parser = crate::args::kebab::<EncoderVariant>)]
    pub methods: Vec<EncoderVariant>,
    #[arg(long, default_value = "out/study-modalities")]
    pub out: PathBuf,
}

fn label(variant: EncoderVariant) -> &'static str {
    METHODS
        .iter()
        .find(|(v, _)| *v == variant)
        .map_or("state-only", |(_, name)| name)
}

pub fn run(args: ModalitiesArgs) -> anyhow::Result<()> {
    let recipe = args.study.recipe(true);
    let methods: Vec<EncoderVariant> = if args.methods.is_empty() {
        METHODS.iter().map(|(v, _)| *v).collect()
    } else {
        args.methods.clone()
    };
    let out = &args.out;
    runner::begin(&recipe, out, "study modalities")?;
    let dataset = runner::dataset(&recipe, out)?;
    let seeds = args.study.seeds();
    println!(
        "study modalities: task {}, {} demos, {} methods x {} training seeds, {} steps each, {} episodes on seeds {}..",
        recipe.scene.task.name(),
        recipe.demos,
        methods.len(),
        seeds,
        recipe.training.steps,
        recipe.eval_episodes,
        recipe.eval_seed
    );
    let mut results = Vec::new();
    for &variant in &methods {
        for seed in 0..seeds as u64 {
            let spec = RunSpec {
                label: label(variant).to_string(),
                variant,
                seed,
            };
            results.push(runner::run(&recipe, &dataset, &spec, out)?);
        }
    }
    let table = table(&methods, &results);
    println!("\n{table}");
    write_report(out, &recipe, &args.study, &methods, &results, &table)
}

/// A row per method: final-checkpoint success (mean and spread over training seeds, and the
/// per-seed standard error), best over checkpoints, training throughput and time.
fn table(methods: &[EncoderVariant], results: &[RunResult]) -> String {
    let mut t = String::from(
        "| method | training seeds | success, final checkpoint | spread over seeds | +- stderr (per seed) | best over checkpoints | train samples/s | train min per seed |\n|---|---|---|---|---|---|---|---|\n",
    );
    for &variant in methods {
        let runs: Vec<&RunResult> = results.iter().filter(|r| r.variant == variant).collect();
        let finals: Vec<f64> = runs.iter().map(|r| r.last.success_rate).collect();
        let bests: Vec<f64> = runs.iter().map(|r| r.best()).collect();
        let (mean, spread) = mean_and_spread(&finals);
        let (best, _) = mean_and_spread(&bests);
        let stderr = runs.iter().map(|r| r.last.stderr).sum::<f64>() / runs.len().max(1) as f64;
        let (rate, _) = mean_and_spread(&runs.iter().map(|r| r.samples_per_sec).collect::<Vec<_>>());
        let (minutes, _) = mean_and_spread(&runs.iter().map(|r| r.train_secs / 60.0).collect::<Vec<_>>());
        let _ = writeln!(
            t,
            "| {} | {} | {:.1}% | {:.1} | {:.1} | {:.1}% | {rate:.1} | {minutes:.1} |",
            label(variant),
            runs.len(),
            100.0 * mean,
            100.0 * spread,
            100.0 * stderr,
            100.0 * best,
        );
    }
    t
}

fn write_report(
    out: &Path,
    recipe: &StudyRecipe,
    flags: &StudyFlags,
    methods: &[EncoderVariant],
    results: &[RunResult],
    table: &str,
) -> anyhow::Result<()> {
    let compute: f64 = results.iter().map(|r| r.train_secs + r.eval_secs).sum();
    use crate::figure::{Bar, method_colour, success_bars};
    let bars: Vec<Bar> = methods
        .iter()
        .map(|&variant| {
            let finals: Vec<f64> = results
                .iter()
                .filter(|r| r.variant == variant)
                .map(|r| r.last.success_rate)
                .collect();
            let (rate, spread) = mean_and_spread(&finals);
            let stderr = if finals.len() > 1 {
                spread / (finals.len() as f64).sqrt()
            } else {
                results
                    .iter()
                    .find(|r| r.variant == variant)
                    .map_or(0.0, |r| r.last.stderr)
            };
            Bar {
                label: label(variant).to_string(),
                rate,
                stderr,
                colour: method_colour(variant),
            }
        })
        .collect();
    let task = recipe.scene.task.name();
    success_bars(
        &out.join("success"),
        &format!(
            "{task}: final-checkpoint success on {} study seeds",
            recipe.eval_episodes
        ),
        &bars,
    )?;
    let json = serde_json::json!({
        "commit": crate::recipe::COMMIT,
        "machine": sp_bench::machine::describe(),
        "recipe": recipe,
        "runs": results,
        "compute_secs": compute,
    });
    sp_io::write_bytes_atomically(
        &out.join("study.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    let md = format!(
        "# Modalities study: {task}\n\nRun: `stereopolicy study modalities --task {task} --budget {}{}` at commit {}, on {}; \
         training and evaluation took {:.1} min in all (the runs' own times, whichever invocation ran them).\n\n\
         Every method: preset {}, {} demonstrations (recorded with depth: {}, quantised to the millimetre), \
         {} steps of batch {} at lr {:e}, {} at evaluation, {} episodes per checkpoint on the study seeds (offset {}, \
         which no recipe was chosen on). Success is the final checkpoint's; the bars show its mean over training seeds with \
         +- one standard error (over seeds when there are several, else the binomial one). \"Best over checkpoints\" is the \
         paper's protocol ({} checkpoints per run) and picks on the seeds it reports, so it reads high.\n\n{table}\n\
         ![final-checkpoint success per method](success.png)\n\n\
         The shared recipe: `study.toml`. Per run: `runs/<method>/seed-<s>/` (recipe, checkpoint, loss curve, `eval/rollouts.png`, `result.json`); all \
         numbers in `study.json`.\n",
        kebab_name(&flags.budget),
        flags.overrides(),
        crate::recipe::COMMIT,
        sp_bench::machine::describe(),
        compute / 60.0,
        kebab_name(&recipe.preset),
        recipe.demos,
        match recipe.scene.depth_model {
            sp_sim::depth_sensor::DepthModel::Perfect => "perfect depth as rendered",
            sp_sim::depth_sensor::DepthModel::Sensor =>
                "as an Intel RealSense D435 reads it (range, depth-squared noise, edge dropouts; sp_sim::depth_sensor)",
        },
        recipe.training.steps,
        recipe.training.batch_size,
        recipe.training.lr,
        crate::eval::eval_sampler(),
        recipe.eval_episodes,
        recipe.eval_seed,
        recipe.checkpoints,
    );
    std::fs::write(out.join("report.md"), md)?;
    println!("report in {}", out.join("report.md").display());
    Ok(())
}
