//! `train --eval-every N`: closed-loop success of the EMA policy while it trains, on the held-out
//! seeds `eval` uses, written to evals.jsonl (a row per evaluation) and evals.png (a bar per
//! evaluation, in step order, with its standard error).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};
use sp_data::Dataset;
use sp_eval::{LocalActor, evaluate};
use sp_policy::DiffusionPolicy;
use sp_sim::EnvConfig;
use sp_train::Periodic;

use crate::args::SceneArgs;
use crate::eval::eval_sampler;

#[derive(Debug, Clone, Serialize, Deserialize)]
struct EvalRow {
    step: usize,
    success_rate: f64,
    stderr: f64,
    episodes: usize,
    /// The task's stages and how many episodes reached each (rows of older runs have none).
    #[serde(default)]
    stages: Vec<String>,
    #[serde(default)]
    reached: Vec<usize>,
}

fn read_rows(out: &Path) -> anyhow::Result<Vec<EvalRow>> {
    let path = out.join("evals.jsonl");
    match std::fs::read_to_string(&path) {
        Ok(text) => text
            .lines()
            .map(serde_json::from_str)
            .collect::<Result<Vec<EvalRow>, _>>()
            .with_context(|| format!("reading {}", path.display())),
        Err(_) => Ok(Vec::new()),
    }
}

/// The evaluations a run with `--eval-every` wrote into `out`, in step order.
pub fn rows(out: &Path) -> anyhow::Result<Vec<crate::study::CheckpointEval>> {
    Ok(read_rows(out)?
        .into_iter()
        .map(|r| crate::study::CheckpointEval {
            step: r.step,
            success_rate: r.success_rate,
            stderr: r.stderr,
        })
        .collect())
}

pub struct PeriodicEval<'a> {
    env_config: EnvConfig,
    episodes: usize,
    /// Offset of the evaluation seeds (0: the development seeds).
    seed_offset: u64,
    out: PathBuf,
    bar: &'a ProgressBar,
    /// Evaluations so far (those before a resume included), in step order.
    rows: Vec<EvalRow>,
}

impl<'a> PeriodicEval<'a> {
    /// Checks that `scene` is the benchmark `dataset` was recorded on (task, views, image size)
    /// and takes over the rows a killed run left in `out/evals.jsonl`.
    pub fn new(
        dataset: &Dataset,
        scene: &SceneArgs,
        episodes: usize,
        seed_offset: u64,
        out: &Path,
        bar: &'a ProgressBar,
    ) -> anyhow::Result<Self> {
        let env_config = scene.env_config();
        let instruction = scene.task.build().instruction();
        if let Some(recorded) = dataset
            .episodes
            .iter()
            .map(|e| &e.task)
            .find(|t| *t != instruction)
        {
            bail!(
                "{}: recorded on task {recorded:?}, but --task {} is {instruction:?}; \
                 --eval-every evaluates on the scene the scene flags give",
                dataset.root.display(),
                scene.task.name()
            );
        }
        let views: Vec<String> = env_config.views().iter().map(|v| v.to_string()).collect();
        let recorded = dataset.stereo_views();
        if views != recorded {
            bail!(
                "{}: has views {recorded:?}, the scene flags give {views:?} (--wrist?)",
                dataset.root.display()
            );
        }
        if let Some(camera) = dataset.spec.cameras.first()
            && camera.size != env_config.rig.image_size
        {
            bail!(
                "{}: camera {} is {:?}, --image-size gives {:?}",
                dataset.root.display(),
                camera.key,
                camera.size,
                env_config.rig.image_size
            );
        }
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let rows = read_rows(out)?;
        Ok(Self {
            env_config,
            episodes,
            seed_offset,
            out: out.to_path_buf(),
            bar,
            rows,
        })
    }

    /// The hook `fit` calls every `every` steps.
    pub fn hook(&mut self, every: usize) -> Periodic<'_> {
        Periodic {
            every,
            run: Box::new(move |step, policy| Ok(self.evaluate(step, policy)?)),
        }
    }

    fn evaluate(&mut self, step: usize, policy: &DiffusionPolicy) -> anyhow::Result<()> {
        // Acting on a copy without the training run's feature caches: rollout frames are new
        // and must not fill the cache the dataset's frames are kept in.
        let policy = policy.clone().for_inference().with_scheduler(eval_sampler())?;
        let mut actor = LocalActor::new(&policy, 0);
        let (report, _) = evaluate(
            &mut actor,
            &self.env_config,
            self.episodes,
            self.seed_offset,
            0,
            None,
        )?;
        // A resumed run evaluates again the steps it redoes.
        self.rows.retain(|r| r.step < step);
        self.rows.push(EvalRow {
            step,
            success_rate: report.success_rate,
            stderr: report.stderr,
            episodes: report.episodes.len(),
            stages: report.stages.clone(),
            reached: report.reached.clone(),
        });
        let line = format!(
            "step {step}: success {:.0}% +- {:.0} on {} held-out episodes ({:.0} s){}",
            100.0 * report.success_rate,
            100.0 * report.stderr,
            report.episodes.len(),
            report.wall_secs,
            report
                .stages_reached()
                .map_or(String::new(), |s| format!("; stages reached: {s}"))
        );
        // A hidden bar (no terminal: logs, CI) prints nothing, the line goes to stderr then.
        if self.bar.is_hidden() {
            eprintln!("{line}");
        } else {
            self.bar.println(line);
        }
        crate::jsonl::write_atomically(&self.out.join("evals.jsonl"), &self.rows)?;
        let points: Vec<(f64, f64, f64)> = self
            .rows
            .iter()
            .map(|r| (r.step as f64, r.success_rate, r.stderr))
            .collect();
        let episodes = self.rows.last().map_or(0, |r| r.episodes);
        crate::figure::success_curve(
            &self.out.join("evals"),
            &format!("Success while training ({episodes} held-out episodes each, +- 1 s.e.)"),
            &points,
            crate::figure::PALETTE[1],
        )?;
        Ok(())
    }
}
