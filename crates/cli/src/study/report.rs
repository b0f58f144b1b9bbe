//! A study's report: a table with a row per (condition, method) over its training seeds, a bar
//! chart, study.json (every run, the recipe, the commit, the machine) and report.md.

use std::fmt::Write as _;
use std::path::Path;

use super::runner::{RunResult, StudyRecipe, mean_and_spread};
use crate::args::kebab_name;
use sp_eval::paired::{PairedCounts, format_p};
use sp_policy::encoder::EncoderVariant;

/// The runs of one (condition, method) cell, in the order they first appear.
pub struct Cell<'a> {
    pub condition: &'a str,
    pub label: &'a str,
    pub runs: Vec<&'a RunResult>,
}

impl Cell<'_> {
    fn finals(&self) -> Vec<f64> {
        self.runs.iter().map(|r| r.last.success_rate).collect()
    }

    /// Mean final success over the training seeds and its standard error: over seeds when
    /// there are several, else the run's binomial one.
    pub fn success(&self) -> (f64, f64) {
        let finals = self.finals();
        let (mean, spread) = mean_and_spread(&finals);
        let stderr = if finals.len() > 1 {
            spread / (finals.len() as f64).sqrt()
        } else {
            self.runs.first().map_or(0.0, |r| r.last.stderr)
        };
        (mean, stderr)
    }
}

/// The cells of `results`, grouped by (condition, method) in first-appearance order.
pub fn cells(results: &[RunResult]) -> Vec<Cell<'_>> {
    let mut cells: Vec<Cell> = Vec::new();
    for r in results {
        match cells
            .iter_mut()
            .find(|c| c.condition == r.condition && c.label == r.label)
        {
            Some(cell) => cell.runs.push(r),
            None => cells.push(Cell {
                condition: &r.condition,
                label: &r.label,
                runs: vec![r],
            }),
        }
    }
    cells
}

/// The Markdown table: a row per cell.
pub fn table(results: &[RunResult]) -> String {
    let mut t = String::from(
        "| condition | method | training seeds | success, final checkpoint | spread over seeds | +- stderr (per seed) | best over checkpoints | train samples/s | train min per seed |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for cell in cells(results) {
        let (mean, spread) = mean_and_spread(&cell.finals());
        let per_seed = cell.runs.iter().map(|r| r.last.stderr).sum::<f64>() / cell.runs.len() as f64;
        let average = |f: &dyn Fn(&RunResult) -> f64| {
            mean_and_spread(&cell.runs.iter().map(|r| f(r)).collect::<Vec<_>>()).0
        };
        let best = average(&|r| r.best());
        let rate = average(&|r| r.samples_per_sec);
        let minutes = average(&|r| r.train_secs / 60.0);
        let _ = writeln!(
            t,
            "| {} | {} | {} | {:.1}% | {:.1} | {:.1} | {:.1}% | {rate:.1} | {minutes:.1} |",
            if cell.condition.is_empty() {
                "-"
            } else {
                cell.condition
            },
            cell.label,
            cell.runs.len(),
            100.0 * mean,
            100.0 * spread,
            100.0 * per_seed,
            100.0 * best,
        );
    }
    t
}

/// The cell each cell is compared with, seed by seed: StereoPolicy-DP under the same condition
/// when the cell is another method, else the first StereoPolicy-DP cell (the full model of a
/// one-method study, the condition-free stereo run of `modalities`), else the first cell.
fn reference<'c, 'a>(cells: &'c [Cell<'a>], cell: &Cell<'a>) -> Option<&'c Cell<'a>> {
    let stereo = |c: &&Cell| c.runs[0].variant == EncoderVariant::Stereo;
    let same = |c: &&Cell| c.condition == cell.condition && c.label == cell.label;
    let reference = cells
        .iter()
        .filter(stereo)
        .find(|c| c.condition == cell.condition && !stereo(&cell))
        .or_else(|| cells.iter().find(stereo))
        .or(cells.first())?;
    (!same(&reference)).then_some(reference)
}

/// The Markdown table of every cell against its [`reference`], the runs paired by training
/// seed and their episodes by episode seed (runs without recorded episodes left out).
pub fn paired_table(results: &[RunResult]) -> String {
    let cells = cells(results);
    let mut t = String::new();
    for cell in &cells {
        let Some(reference) = reference(&cells, cell) else {
            continue;
        };
        let counts: Vec<PairedCounts> = cell
            .runs
            .iter()
            .filter_map(|run| {
                let other = reference.runs.iter().find(|r| r.seed == run.seed)?;
                PairedCounts::of_episodes(&run.episodes, &other.episodes)
                    .ok()
                    .filter(|k| k.episodes() > 0)
            })
            .collect();
        if counts.is_empty() {
            continue;
        }
        let k = PairedCounts::pooled(&counts);
        let name = |c: &Cell| match c.condition {
            "" => c.label.to_string(),
            condition => format!("{} ({condition})", c.label),
        };
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            name(cell),
            name(reference),
            counts.len(),
            k.both,
            k.first_only,
            k.second_only,
            k.neither,
            format_p(k.mcnemar_p())
        );
    }
    if t.is_empty() {
        return t;
    }
    format!(
        "Seed by seed (episodes of the same training seed paired by episode seed, pooled over seeds; exact McNemar p \
         on the discordant episodes):\n\n| run | against | training seeds paired | both | run alone | against alone | neither | McNemar p |\n\
         |---|---|---|---|---|---|---|---|\n{t}"
    )
}

/// What a report says beyond the table.
pub struct ReportText<'a> {
    /// `Modalities study: reach`.
    pub title: &'a str,
    /// The command line that ran it (continuing it too).
    pub command: &'a str,
    /// What was compared and how, after the shared recipe (a paragraph).
    pub about: &'a str,
}

/// report.md, success.png/.svg and study.json in `out`.
pub fn write(
    out: &Path,
    recipe: &StudyRecipe,
    results: &[RunResult],
    text: &ReportText,
) -> anyhow::Result<()> {
    use crate::figure::{Bar, method_colour, success_bars};
    let grouped = cells(results);
    // one method throughout (`components`): the title names it, the bars their condition alone
    let one_method = grouped.windows(2).all(|w| w[0].label == w[1].label);
    let bars: Vec<Bar> = grouped
        .iter()
        .map(|cell| {
            let (rate, stderr) = cell.success();
            // the table has the condition in full, the bar its name before any explanation
            let condition = cell.condition.split(" (").next().unwrap_or(cell.condition);
            Bar {
                label: match (one_method, condition.is_empty()) {
                    (true, false) => condition.to_string(),
                    (_, true) => cell.label.to_string(),
                    (false, false) => format!("{} {condition}", cell.label),
                },
                rate,
                stderr,
                colour: method_colour(cell.runs[0].variant),
                runs: match cell.runs.len() {
                    1 => Vec::new(),
                    _ => cell.finals(),
                },
            }
        })
        .collect();
    let method = match (one_method, grouped.first()) {
        (true, Some(cell)) => format!(" ({})", cell.label),
        _ => String::new(),
    };
    success_bars(
        &out.join("success"),
        &format!(
            "{}{method}: final-checkpoint success on {} study seeds",
            text.title, recipe.eval_episodes
        ),
        &bars,
    )?;
    let compute: f64 = results.iter().map(|r| r.train_secs + r.eval_secs).sum();
    let json = serde_json::json!({
        "commit": crate::recipe::COMMIT,
        "machine": sp_bench::machine::describe(),
        "command": text.command,
        "recipe": recipe,
        "runs": results,
        "compute_secs": compute,
    });
    sp_io::write_bytes_atomically(
        &out.join("study.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    let depth = match recipe.scene.depth_model {
        sp_sim::depth_sensor::DepthModel::Perfect => "perfect depth as rendered",
        sp_sim::depth_sensor::DepthModel::Sensor => {
            "depth as an Intel RealSense D435 reads it (range, depth-squared noise, edge dropouts; sp_sim::depth_sensor)"
        }
    };
    let md = format!(
        "# {}\n\nRun: `{}` at commit {}, on {}; training and evaluation took {:.1} min in all (the runs' own \
         times, whichever invocation ran them).\n\n\
         Every run: preset {}, {} steps of batch {} at lr {:e}, {} at evaluation, {} episodes per checkpoint on the \
         evaluation seeds (offset {}, {}), in the scene its dataset was recorded in{}. {}\n\n\
         Success is the final checkpoint's; the bars show its mean over training seeds with +- one standard error (over \
         seeds when there are several, else the binomial one). \"Best over checkpoints\" is the paper's protocol ({} \
         checkpoints per run) and picks on the seeds it reports, so it reads high.\n\n{}\n\
         {}\n![final-checkpoint success](success.png)\n\n\
         The shared recipe: `study.toml`. Per run: `runs/<...>/seed-<s>/` (recipe, checkpoint, loss curve, \
         `eval/rollouts.png`, `result.json`); all numbers in `study.json`.\n",
        text.title,
        text.command,
        crate::recipe::COMMIT,
        sp_bench::machine::describe(),
        compute / 60.0,
        kebab_name(&recipe.preset),
        recipe.training.steps,
        recipe.training.batch_size,
        recipe.training.lr,
        crate::eval::eval_sampler(),
        recipe.eval_episodes,
        recipe.eval_seed,
        sp_eval::seed_set_description(recipe.eval_seed),
        if recipe.depth {
            format!(" (recorded with depth: {depth}, quantised to the millimetre)")
        } else {
            String::new()
        },
        text.about,
        recipe.checkpoints,
        table(results),
        paired_table(results),
    );
    std::fs::write(out.join("report.md"), md)?;
    println!(
        "\n{}\nreport in {}",
        table(results),
        out.join("report.md").display()
    );
    Ok(())
}
