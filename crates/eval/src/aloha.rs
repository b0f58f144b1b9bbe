//! Closed-loop evaluation on LeRobot's ALOHA tasks: the policy sees the stereo pair on `top`
//! (and its left depth, when the policy reads depth), or gym-aloha's `top` alone for a policy
//! trained on that one camera ([`AlohaView`]), and the 14-D joint state, as `collect --aloha`
//! records them; success is gym-aloha's last reward stage within 400 steps (LeRobot's episode
//! length for these tasks).

use indicatif::ProgressBar;
use sp_data::StereoMapping;
use sp_data::lerobot::Side;
use sp_data::lerobot::keys::image_key;
use sp_policy::{StepInputs, ViewImages};
use sp_sim::aloha::cameras::{TOP_STEREO_VIEW, TopCameras};
use sp_sim::aloha::record::TOP_KEY;
use sp_sim::aloha::{AlohaEnv, AlohaTask};
use sp_sim::depth_sensor::DepthModel;

use crate::{
    Actor, ClosedLoop, EVAL_SEED_BASE, EpisodeResult, EvalError, EvalReport, RecordedRollout, Seen, Stepped,
    evaluate_seeds, rollout,
};

/// What the policy's one view is of an ALOHA scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlohaView {
    /// The stereo pair on `top` (`observation.images.top_left` / `top_right`).
    TopPair,
    /// gym-aloha's `top` alone (`observation.images.top`), as LeRobot's ALOHA policies see it.
    Top,
}

impl AlohaView {
    /// The view of a policy trained with `mapping` (its recipe's `[stereo]`; empty: the
    /// dataset's own pair); an error names what the mapping reads when it is neither.
    pub fn of_mapping(mapping: &StereoMapping) -> Result<Self, EvalError> {
        let pair = (
            image_key(TOP_STEREO_VIEW, Side::Left),
            image_key(TOP_STEREO_VIEW, Side::Right),
        );
        let sources: Vec<_> = mapping.0.values().collect();
        match sources.as_slice() {
            [] => Ok(Self::TopPair),
            [one] if one.side_by_side.is_none() => match (one.left.as_deref(), one.right.as_deref()) {
                (Some(TOP_KEY), None) => Ok(Self::Top),
                (Some(l), Some(r)) if (l, r) == (pair.0.as_str(), pair.1.as_str()) => Ok(Self::TopPair),
                _ => Err(Self::unknown(mapping)),
            },
            _ => Err(Self::unknown(mapping)),
        }
    }

    /// The mapping that trains a policy on this view of an ALOHA dataset (the inverse of
    /// [`Self::of_mapping`]).
    pub fn mapping(self) -> StereoMapping {
        let mut mapping = StereoMapping::default();
        if self == Self::Top {
            mapping
                .add_flag(&format!("view={TOP_STEREO_VIEW},left={TOP_KEY}"))
                .expect("a one-camera view");
        }
        mapping
    }

    fn unknown(mapping: &StereoMapping) -> EvalError {
        EvalError::Unsupported(format!(
            "the ALOHA evaluation renders `{TOP_KEY}` alone or the pair on it; the policy's views read {:?}",
            mapping.source_keys().unwrap_or_default()
        ))
    }
}

/// An ALOHA episode with its renderer.
pub struct AlohaEpisode {
    pub env: AlohaEnv,
    pub cameras: TopCameras,
    pub view: AlohaView,
}

impl AlohaEpisode {
    /// `task` rendered at `size` [H, W] (the size the policy was trained on) as `view`, with
    /// depth (the pair's left depth) through `depth` when Some.
    pub fn new(
        task: AlohaTask,
        size: [usize; 2],
        view: AlohaView,
        depth: Option<DepthModel>,
    ) -> Result<Self, EvalError> {
        if view == AlohaView::Top && depth.is_some() {
            return Err(EvalError::Unsupported(format!(
                "the policy reads depth, which is recorded for the pair's left camera, not for `{TOP_KEY}`"
            )));
        }
        let env = AlohaEnv::new(task, 0)?;
        let cameras = TopCameras::new(env.data().model(), size, depth)?;
        Ok(Self { env, cameras, view })
    }

    /// Starts episode `gym_seed` (gym-aloha's seed of the episode).
    pub fn reset(&mut self, gym_seed: u32) {
        self.env.reset(gym_seed);
        self.cameras.reset(gym_seed);
    }
}

impl ClosedLoop for AlohaEpisode {
    fn observe(&mut self) -> Result<Seen, EvalError> {
        if self.view == AlohaView::Top {
            let top = self.cameras.top(self.env.data_mut())?;
            return Ok(Seen {
                inputs: StepInputs {
                    views: vec![ViewImages {
                        left: top.rgb.clone(),
                        right: None,
                        depth: None,
                    }],
                    state: self.env.qpos().to_vec(),
                },
                frame: top,
            });
        }
        let pair = self.cameras.pair(self.env.data_mut())?;
        Ok(Seen {
            inputs: StepInputs {
                views: vec![ViewImages {
                    left: pair.left.rgb.clone(),
                    right: Some(pair.right.rgb),
                    depth: pair.depth,
                }],
                state: self.env.qpos().to_vec(),
            },
            frame: pair.left,
        })
    }

    fn step(&mut self, action: &[f32]) -> Result<Stepped, EvalError> {
        let step = self.env.step(action)?;
        Ok(Stepped {
            seen: self.observe()?,
            success: step.success,
            stage: usize::from(step.reward),
            done: step.done,
        })
    }
}

/// `episodes` rollouts of `task` seen as `view` on seeds EVAL_SEED_BASE + offset ..; the
/// frames of the first `keep_frames` episodes are returned for contact sheets. A policy that
/// reads depth gets the pair's left depth through `depth_model`.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_aloha(
    actor: &mut dyn Actor,
    task: AlohaTask,
    size: [usize; 2],
    view: AlohaView,
    depth_model: DepthModel,
    episodes: usize,
    seed_offset: u64,
    keep_frames: usize,
    progress: Option<&ProgressBar>,
) -> Result<(EvalReport, Vec<RecordedRollout>), EvalError> {
    let mut episode = AlohaEpisode::new(task, size, view, actor.reads_depth().then_some(depth_model))?;
    evaluate_seeds(
        episodes,
        seed_offset,
        keep_frames,
        task.stages(),
        progress,
        |seed| {
            episode.reset(sp_sim::aloha::gym_seed(seed)?);
            rollout(actor, &mut episode, seed)
        },
    )
}

/// The scripted expert of `task` on the same seeds as [`evaluate_aloha`] (what the policies
/// are measured against), each episode's furthest reward stage kept.
pub fn evaluate_aloha_expert(
    task: AlohaTask,
    episodes: usize,
    seed_offset: u64,
) -> Result<EvalReport, EvalError> {
    let started = std::time::Instant::now();
    let mut env = AlohaEnv::new(task, 0)?;
    let mut results = Vec::with_capacity(episodes);
    for i in 0..episodes {
        let seed = EVAL_SEED_BASE + seed_offset + i as u64;
        let gym_seed = sp_sim::aloha::gym_seed(seed)?;
        let episode = sp_sim::aloha::expert::scripted_episode(&mut env, gym_seed)?;
        results.push(EpisodeResult {
            seed,
            success: episode.success(),
            steps: episode.actions.len(),
            stage: Some(usize::from(episode.max_reward)),
        });
    }
    Ok(EvalReport::from_episodes(
        results,
        task.stages(),
        started.elapsed().as_secs_f64(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_view_is_found_again_from_its_mapping_and_others_are_refused() {
        for view in [AlohaView::TopPair, AlohaView::Top] {
            assert_eq!(AlohaView::of_mapping(&view.mapping()).expect("known"), view);
        }
        let mut angle = StereoMapping::default();
        angle
            .add_flag("view=top,left=observation.images.angle")
            .expect("one camera");
        let e = AlohaView::of_mapping(&angle).unwrap_err().to_string();
        assert!(e.contains("observation.images.angle"), "{e}");
    }

    /// `Top` shows the policy gym-aloha's `top` and no right image; `TopPair` the pair, whose
    /// left camera sits beside `top` and sees another image. `top` has no depth to give.
    #[test]
    fn the_one_camera_view_shows_top_itself() {
        let size = [48, 64];
        let depth = Some(DepthModel::Perfect);
        let e = AlohaEpisode::new(AlohaTask::Insertion, size, AlohaView::Top, depth).err();
        assert!(e.is_some_and(|e| e.to_string().contains("not for `observation.images.top`")));
        let mut single = match AlohaEpisode::new(AlohaTask::Insertion, size, AlohaView::Top, None) {
            Err(EvalError::Sim(sp_sim::SimError::NoRenderer))
                if std::env::var_os("STEREOPOLICY_SKIP_WITHOUT_EGL").is_some() =>
            {
                return;
            }
            episode => episode.expect("an episode seen through `top`"),
        };
        let mut pair = AlohaEpisode::new(AlohaTask::Insertion, size, AlohaView::TopPair, None).expect("pair");
        single.reset(3);
        pair.reset(3);
        let seen = single.observe().expect("top");
        let top = single.cameras.top(single.env.data_mut()).expect("top");
        assert_eq!(seen.inputs.views[0].left, top.rgb);
        assert!(seen.inputs.views[0].right.is_none());
        let seen_pair = pair.observe().expect("pair");
        assert!(seen_pair.inputs.views[0].right.is_some());
        assert_ne!(
            seen_pair.inputs.views[0].left, top.rgb,
            "the pair's left camera is beside `top`"
        );
    }
}
