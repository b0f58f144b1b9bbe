//! Closed-loop evaluation of a policy on a benchmark task.
//!
//! Action chunking as Diffusion Policy runs it: keep the last To observations (the first one
//! repeated at reset), sample a T-step chunk, execute its actions To-1 .. To-1+Ta, repeat.
//! Seeds are disjoint from the ones demonstrations are recorded on.

use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};
use sp_data::{DepthImage, Image};
use sp_policy::{ObsHistory, PolicyError, StepInputs, ViewImages};
use sp_sim::{Env, EnvConfig, Observation, SimError};

pub mod actor;
pub mod aloha;
pub mod first_chunk;
pub mod paired;

pub use actor::{Actor, LocalActor, RemoteActor};

/// Evaluation seeds start here; demonstrations use seeds below it.
pub const EVAL_SEED_BASE: u64 = 1_000_000;

/// The seed offset (from [`EVAL_SEED_BASE`]) that reports are measured on: `demo` and the studies
/// evaluate here by default. No recipe may be chosen on these seeds; `eval` and
/// `train --eval-every` default to offset 0, the development seeds, for that.
pub const REPORT_SEED_OFFSET: u64 = 500_000;

/// The seed offset the studies (`study modalities`, ...) evaluate on: no recipe was chosen on
/// it, and neither `demo`, `eval`'s default nor `train --eval-every` uses it.
pub const STUDY_SEED_OFFSET: u64 = 700_000;

/// Which seed set an evaluation offset is, as a report states it: only the report and study
/// seeds are held out from choosing recipes; any other offset (the development seeds at 0 and
/// 5000 among them) is one that a recipe may have been chosen on.
pub fn seed_set_description(offset: u64) -> &'static str {
    match offset {
        REPORT_SEED_OFFSET => "the report seeds, which no recipe was chosen on",
        STUDY_SEED_OFFSET => "the study seeds, which no recipe was chosen on",
        _ => "not the report or study seeds: recipes may be chosen on these, so they are development figures",
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("policy server: {0}")]
    Remote(#[from] sp_serve::ServeError),
    #[error("{0}")]
    Unsupported(String),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    pub seed: u64,
    pub success: bool,
    pub steps: usize,
    /// The furthest of the task's stages ([`EvalReport::stages`]) the episode reached, at any
    /// step (absent for the scripted expert's episodes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stage: Option<usize>,
}

/// A rollout as it happened: its result, and per control step the left external frame seen, the
/// state and the action taken, with the chunks the policy returned.
#[derive(Debug, Clone)]
pub struct RecordedRollout {
    pub result: EpisodeResult,
    /// One per observation: the first, then one after each step.
    pub frames: Vec<Image>,
    /// The proprioceptive state of each observation (as `frames`).
    pub states: Vec<Vec<f32>>,
    /// The chunks the actor returned, in order, each with the step it was asked at; their
    /// actions are the steps taken.
    pub chunks: Vec<ActionChunk>,
}

/// Actions an actor returned at once, asked at observation `step`.
#[derive(Debug, Clone)]
pub struct ActionChunk {
    pub step: usize,
    pub actions: Vec<Vec<f32>>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    pub episodes: Vec<EpisodeResult>,
    pub success_rate: f64,
    /// Standard error of the success rate, sqrt(p (1 - p) / n).
    pub stderr: f64,
    pub wall_secs: f64,
    /// The task's stages on the way to success, in order (the last is success; empty when the
    /// episodes did not record them).
    #[serde(default)]
    pub stages: Vec<String>,
    /// Episodes that reached each of `stages` (so the failures of each stage are the
    /// difference to the one before).
    #[serde(default)]
    pub reached: Vec<usize>,
}

impl EvalReport {
    pub fn from_episodes(episodes: Vec<EpisodeResult>, stages: &[&str], wall_secs: f64) -> Self {
        let n = episodes.len().max(1) as f64;
        let p = episodes.iter().filter(|e| e.success).count() as f64 / n;
        let recorded = episodes.iter().all(|e| e.stage.is_some()) && !episodes.is_empty();
        let stages: Vec<String> = if recorded {
            stages.iter().map(|s| s.to_string()).collect()
        } else {
            Vec::new()
        };
        let reached = (1..=stages.len())
            .map(|k| episodes.iter().filter(|e| e.stage >= Some(k)).count())
            .collect();
        Self {
            episodes,
            success_rate: p,
            stderr: (p * (1.0 - p) / n).sqrt(),
            wall_secs,
            stages,
            reached,
        }
    }

    /// "lifted 48, over the goal 40, success 38 of 50": how many episodes reached each stage.
    pub fn stages_reached(&self) -> Option<String> {
        (!self.stages.is_empty()).then(|| {
            let counts: Vec<String> = self
                .stages
                .iter()
                .zip(&self.reached)
                .map(|(stage, n)| format!("{stage} {n}"))
                .collect();
            format!("{} of {}", counts.join(", "), self.episodes.len())
        })
    }

    /// Share of episodes that succeeded within `steps` control steps. With `steps` = Ta (one
    /// chunk) it is what the first observation alone achieved, before any feedback.
    pub fn success_within(&self, steps: usize) -> f64 {
        let n = self.episodes.len().max(1) as f64;
        self.episodes
            .iter()
            .filter(|e| e.success && e.steps <= steps)
            .count() as f64
            / n
    }
}

/// The policy's inputs at one step of a rollout.
pub(crate) fn step_inputs(observation: &Observation) -> StepInputs {
    StepInputs {
        views: observation
            .frames
            .iter()
            .map(|f| ViewImages {
                left: f.left.rgb.clone(),
                right: Some(f.right.rgb.clone()),
                // As datasets store it (whole millimetres), so live and recorded depth agree.
                depth: f.depth.as_ref().map(|d| {
                    DepthImage::from_metres(f.left.width, f.left.height, d)
                        .metres()
                        .map(|m| m.unwrap_or(0.0) as f32)
                        .collect()
                }),
            })
            .collect(),
        state: observation.state.to_vec(),
    }
}

/// One rollout, recorded.
pub fn rollout(
    actor: &mut dyn Actor,
    env: &mut dyn ClosedLoop,
    seed: u64,
) -> Result<RecordedRollout, EvalError> {
    let first = env.observe()?;
    let mut states = vec![first.inputs.state.clone()];
    let mut frames = vec![first.frame];
    let mut chunks = Vec::new();
    let mut history = ObsHistory::new(actor.obs_steps());
    history.push(first.inputs);
    let (mut steps, mut stage) = (0, 0);
    loop {
        let actions = actor.act(&mut history)?;
        chunks.push(ActionChunk {
            step: steps,
            actions: actions.clone(),
        });
        for action in actions {
            let outcome = env.step(&action)?;
            steps += 1;
            stage = stage.max(outcome.stage);
            frames.push(outcome.seen.frame);
            states.push(outcome.seen.inputs.state.clone());
            history.push(outcome.seen.inputs);
            if outcome.done {
                // The chunk's actions after the last step were not taken.
                if let Some(last) = chunks.last_mut() {
                    last.actions.truncate(steps - last.step);
                }
                return Ok(RecordedRollout {
                    result: EpisodeResult {
                        seed,
                        success: outcome.success,
                        steps,
                        stage: Some(stage),
                    },
                    frames,
                    states,
                    chunks,
                });
            }
        }
    }
}

/// What a policy sees at one step, and the frame kept for contact sheets.
pub struct Seen {
    pub inputs: StepInputs,
    pub frame: Image,
}

pub struct Stepped {
    pub seen: Seen,
    pub success: bool,
    /// How many of the task's stages the state after the step shows reached.
    pub stage: usize,
    /// Success, or the step limit reached.
    pub done: bool,
}

/// A benchmark episode a rollout drives: observed, then stepped with actions.
pub trait ClosedLoop {
    fn observe(&mut self) -> Result<Seen, EvalError>;
    fn step(&mut self, action: &[f32]) -> Result<Stepped, EvalError>;
}

fn seen(observation: &Observation) -> Seen {
    Seen {
        inputs: step_inputs(observation),
        frame: observation.frames[0].left.clone(),
    }
}

impl ClosedLoop for Env {
    fn observe(&mut self) -> Result<Seen, EvalError> {
        Ok(seen(&Env::observe(self)?))
    }

    fn step(&mut self, action: &[f32]) -> Result<Stepped, EvalError> {
        let outcome = Env::step(self, action)?;
        Ok(Stepped {
            seen: seen(&outcome.observation),
            success: outcome.success,
            stage: outcome.stage,
            done: outcome.done,
        })
    }
}

/// `episodes` rollouts on seeds EVAL_SEED_BASE + offset ..; the frames of the first `keep_frames`
/// episodes are returned for contact sheets.
pub fn evaluate(
    actor: &mut dyn Actor,
    env_config: &EnvConfig,
    episodes: usize,
    seed_offset: u64,
    keep_frames: usize,
    progress: Option<&ProgressBar>,
) -> Result<(EvalReport, Vec<RecordedRollout>), EvalError> {
    let mut env: Option<Env> = None;
    let env_config = &EnvConfig {
        depth: env_config.depth || actor.reads_depth(),
        ..env_config.clone()
    };
    let stages = env_config.task.build().stages();
    evaluate_seeds(episodes, seed_offset, keep_frames, stages, progress, |seed| {
        let mut e = Env::next(env.take(), env_config, seed)?;
        let rollout = rollout(actor, &mut e, seed);
        env = Some(e);
        rollout
    })
}

/// `run(seed)` on seeds EVAL_SEED_BASE + offset .. for `episodes` episodes of a task with
/// `stages`, the progress shown; the frames of the first `keep_frames` are kept.
pub(crate) fn evaluate_seeds(
    episodes: usize,
    seed_offset: u64,
    keep_frames: usize,
    stages: &[&str],
    progress: Option<&ProgressBar>,
    mut run: impl FnMut(u64) -> Result<RecordedRollout, EvalError>,
) -> Result<(EvalReport, Vec<RecordedRollout>), EvalError> {
    let started = std::time::Instant::now();
    let (mut results, mut kept): (Vec<EpisodeResult>, Vec<RecordedRollout>) = (Vec::new(), Vec::new());
    for i in 0..episodes {
        let recorded = run(EVAL_SEED_BASE + seed_offset + i as u64)?;
        results.push(recorded.result.clone());
        if kept.len() < keep_frames {
            kept.push(recorded);
        }
        if let Some(bar) = progress {
            let ok = results.iter().filter(|r| r.success).count();
            bar.set_message(format!("success {ok}/{}", results.len()));
            bar.inc(1);
        }
    }
    Ok((
        EvalReport::from_episodes(results, stages, started.elapsed().as_secs_f64()),
        kept,
    ))
}

/// The expert's success rate on the same seeds (what the policies are measured against).
pub fn evaluate_expert(
    env_config: &EnvConfig,
    episodes: usize,
    seed_offset: u64,
) -> Result<EvalReport, EvalError> {
    let started = std::time::Instant::now();
    let mut results = Vec::new();
    let mut env: Option<Env> = None;
    for i in 0..episodes {
        let seed = EVAL_SEED_BASE + seed_offset + i as u64;
        let mut e = Env::next(env.take(), env_config, seed)?;
        let episode = sp_sim::record::expert_episode(&mut e)?;
        results.push(EpisodeResult {
            seed,
            success: episode.is_some(),
            steps: episode.map_or(e.max_steps(), |ep| ep.frames.len() - 1),
            stage: None,
        });
        env = Some(e);
    }
    Ok(EvalReport::from_episodes(
        results,
        &[],
        started.elapsed().as_secs_f64(),
    ))
}

/// Rows of (first, middle, last) left frames per kept episode, framed green on success and red
/// on failure.
pub fn rollout_sheet(kept: &[RecordedRollout]) -> Image {
    let mut tiles = Vec::new();
    for RecordedRollout { result, frames, .. } in kept {
        let n = frames.len();
        for &i in &[0, n / 2, n - 1] {
            let mut tile = frames[i].clone();
            let colour = if result.success {
                [40, 200, 60]
            } else {
                [220, 40, 40]
            };
            let (w, h) = (tile.width, tile.height);
            for y in 0..h {
                for x in 0..w {
                    if x < 2 || y < 2 || x >= w - 2 || y >= h - 2 {
                        tile.rgb[(y * w + x) * 3..][..3].copy_from_slice(&colour);
                    }
                }
            }
            tiles.push(sp_sim::sheet::upscale(&tile, 2));
        }
    }
    sp_sim::sheet::contact_sheet(&tiles, 3)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(seed: u64, stage: Option<usize>) -> EpisodeResult {
        EpisodeResult {
            seed,
            success: stage == Some(3),
            steps: 10,
            stage,
        }
    }

    #[test]
    fn stages_count_the_episodes_that_reached_each() {
        let stages = ["lifted", "over the goal", "success"];
        let episodes = [0, 1, 1, 2, 3, 3].map(|s| episode(s as u64, Some(s))).to_vec();
        let report = EvalReport::from_episodes(episodes, &stages, 1.0);
        assert_eq!(report.reached, [5, 3, 2]);
        assert_eq!(
            report.stages_reached().as_deref(),
            Some("lifted 5, over the goal 3, success 2 of 6")
        );
        // episodes that did not record their stage (the scripted expert's) count none
        let report = EvalReport::from_episodes(vec![episode(0, None)], &stages, 1.0);
        assert!(report.stages.is_empty() && report.stages_reached().is_none());
    }

    #[test]
    fn only_the_report_and_study_offsets_are_called_held_out() {
        assert!(seed_set_description(REPORT_SEED_OFFSET).starts_with("the report seeds"));
        assert!(seed_set_description(STUDY_SEED_OFFSET).starts_with("the study seeds"));
        for development in [0, 5000, REPORT_SEED_OFFSET + 1] {
            let said = seed_set_description(development);
            assert!(
                said.contains("development") && !said.contains("no recipe"),
                "{development}: {said}"
            );
        }
    }
}
