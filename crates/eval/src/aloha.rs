//! Closed-loop evaluation on LeRobot's ALOHA tasks: the policy sees the stereo pair on `top`
//! (and the pair on each gripper, and each pair's left depth, when the policy reads them), or
//! gym-aloha's `top` alone for a policy trained on that one camera ([`AlohaViews`]), and the
//! 14-D joint state, as `collect --aloha` records them; success is gym-aloha's last reward stage within 400 steps (LeRobot's episode
//! length for these tasks).

use indicatif::ProgressBar;
use sp_data::StereoMapping;
use sp_data::lerobot::Side;
use sp_data::lerobot::keys::image_key;
use sp_policy::{StepInputs, ViewImages};
use sp_sim::aloha::cameras::{AlohaCameras, TOP_STEREO_VIEW, WRIST_STEREO_VIEWS, stereo_views};
use sp_sim::aloha::record::TOP_KEY;
use sp_sim::aloha::{AlohaEnv, AlohaTask};
use sp_sim::depth_sensor::DepthModel;

use crate::{
    Actor, ClosedLoop, EVAL_SEED_BASE, EpisodeResult, EvalError, EvalReport, RecordedRollout, Seen, Stepped,
    evaluate_seeds, rollout,
};

/// Where one of a policy's views comes from in an ALOHA scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlohaSource {
    /// gym-aloha's `top` alone (`observation.images.top`), as LeRobot's ALOHA policies see it.
    Top,
    /// The stereo pair of a view of [`stereo_views`] (`observation.images.<view>_left` / `_right`).
    Pair(&'static str),
    /// That pair's left image alone.
    Left(&'static str),
}

/// A policy's views of an ALOHA scene, in the policy's order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AlohaViews(pub Vec<AlohaSource>);

impl AlohaViews {
    /// The dataset's own pairs: `top`'s, then with `wrist` each gripper's.
    pub fn pairs(wrist: bool) -> Self {
        Self(stereo_views(wrist).into_iter().map(AlohaSource::Pair).collect())
    }

    /// LeRobot's camera: gym-aloha's `top` itself, and with `wrist` the left image of each
    /// gripper's pair (in the order the mapping reads them).
    pub fn lerobot(wrist: bool) -> Self {
        let cameras = std::iter::once(AlohaSource::Top).chain(
            WRIST_STEREO_VIEWS
                .iter()
                .filter(|_| wrist)
                .map(|&view| AlohaSource::Left(view)),
        );
        let views = Self(cameras.collect());
        // A policy trained on these holds them in its mapping's order (by view name).
        Self::of_mapping(&views.mapping(), views.0.len()).expect("views of the scene")
    }

    /// The views of a policy with `policy_views` views trained with `mapping` (its recipe's
    /// `[stereo]`; empty: the dataset's own pairs); an error names what the mapping reads when
    /// the scene has no such camera.
    pub fn of_mapping(mapping: &StereoMapping, policy_views: usize) -> Result<Self, EvalError> {
        let views = match mapping.is_empty() {
            true => Self::pairs(policy_views > 1),
            false => Self(
                mapping
                    .0
                    .values()
                    .map(|source| Self::source(source).ok_or_else(|| Self::unknown(mapping)))
                    .collect::<Result<_, _>>()?,
            ),
        };
        if views.0.len() != policy_views {
            return Err(EvalError::Unsupported(format!(
                "the policy has {policy_views} views; its training data's cameras give {}: {:?}",
                views.0.len(),
                views.0
            )));
        }
        Ok(views)
    }

    fn source(source: &sp_data::stereo_mapping::StereoSource) -> Option<AlohaSource> {
        if source.side_by_side.is_some() {
            return None;
        }
        let (left, right) = (source.left.as_deref()?, source.right.as_deref());
        if left == TOP_KEY && right.is_none() {
            return Some(AlohaSource::Top);
        }
        let view = stereo_views(true)
            .into_iter()
            .find(|view| image_key(view, Side::Left) == left)?;
        match right {
            None => Some(AlohaSource::Left(view)),
            Some(right) if right == image_key(view, Side::Right) => Some(AlohaSource::Pair(view)),
            Some(_) => None,
        }
    }

    /// The mapping that trains a policy on these views of an ALOHA dataset (the inverse of
    /// [`Self::of_mapping`]; empty for the dataset's own pairs).
    pub fn mapping(&self) -> StereoMapping {
        let mut mapping = StereoMapping::default();
        if *self == Self::pairs(self.wrist()) {
            return mapping;
        }
        for source in &self.0 {
            let flag = match *source {
                AlohaSource::Top => format!("view={TOP_STEREO_VIEW},left={TOP_KEY}"),
                AlohaSource::Left(view) => format!("view={view},left={}", image_key(view, Side::Left)),
                AlohaSource::Pair(view) => format!(
                    "view={view},left={},right={}",
                    image_key(view, Side::Left),
                    image_key(view, Side::Right)
                ),
            };
            mapping.add_flag(&flag).expect("a view of the scene");
        }
        mapping
    }

    /// Whether a view is on a gripper (the wrist pairs are then rendered).
    fn wrist(&self) -> bool {
        self.0.iter().any(|source| match source {
            AlohaSource::Pair(view) | AlohaSource::Left(view) => WRIST_STEREO_VIEWS.contains(view),
            AlohaSource::Top => false,
        })
    }

    fn unknown(mapping: &StereoMapping) -> EvalError {
        EvalError::Unsupported(format!(
            "the ALOHA evaluation renders `{TOP_KEY}` and the pairs {:?}; the policy's views read {:?}",
            stereo_views(true),
            mapping.source_keys().unwrap_or_default()
        ))
    }
}

/// An ALOHA episode with its renderer.
pub struct AlohaEpisode {
    pub env: AlohaEnv,
    pub cameras: AlohaCameras,
    pub views: AlohaViews,
    /// The rendered pairs' views, in [`AlohaCameras::pairs`] order.
    rendered: Vec<&'static str>,
}

impl AlohaEpisode {
    /// `task` rendered at `size` [H, W] (the size the policy was trained on) as `views`, with
    /// depth (each pair's left depth) through `depth` when Some.
    pub fn new(
        task: AlohaTask,
        size: [usize; 2],
        views: AlohaViews,
        depth: Option<DepthModel>,
    ) -> Result<Self, EvalError> {
        if depth.is_some() && views.0.contains(&AlohaSource::Top) {
            return Err(EvalError::Unsupported(format!(
                "the policy reads depth, which is recorded for the pairs' left cameras, not for `{TOP_KEY}`"
            )));
        }
        let env = AlohaEnv::new(task, 0)?;
        let wrist = views.wrist();
        let cameras = AlohaCameras::new(env.data().model(), size, wrist, depth)?;
        Ok(Self {
            env,
            cameras,
            views,
            rendered: stereo_views(wrist),
        })
    }

    /// Starts episode `gym_seed` (gym-aloha's seed of the episode).
    pub fn reset(&mut self, gym_seed: u32) {
        self.env.reset(gym_seed);
        self.cameras.reset(gym_seed);
    }
}

impl ClosedLoop for AlohaEpisode {
    fn observe(&mut self) -> Result<Seen, EvalError> {
        let sources = &self.views.0;
        let mut pairs: Vec<Option<_>> = match sources.iter().all(|s| *s == AlohaSource::Top) {
            true => Vec::new(),
            false => self
                .cameras
                .pairs(self.env.data_mut())?
                .into_iter()
                .map(Some)
                .collect(),
        };
        let mut top = match sources.contains(&AlohaSource::Top) {
            true => Some(self.cameras.top(self.env.data_mut())?),
            false => None,
        };
        let mut views = Vec::with_capacity(sources.len());
        let mut first = None;
        for source in sources {
            let (image, right, depth) = match *source {
                AlohaSource::Top => (top.take().expect("rendered above"), None, None),
                AlohaSource::Pair(view) | AlohaSource::Left(view) => {
                    let i = self
                        .rendered
                        .iter()
                        .position(|v| *v == view)
                        .expect("rendered view");
                    let pair = pairs[i].take().expect("each pair read by one view");
                    let right = matches!(source, AlohaSource::Pair(_)).then_some(pair.right.rgb);
                    (pair.left, right, pair.depth)
                }
            };
            views.push(ViewImages {
                left: image.rgb.clone(),
                right,
                depth,
            });
            first.get_or_insert(image);
        }
        Ok(Seen {
            inputs: StepInputs {
                views,
                state: self.env.qpos().to_vec(),
            },
            frame: first.expect("a policy with views"),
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

/// `episodes` rollouts of `task` seen through `views` on seeds EVAL_SEED_BASE + offset ..; the
/// frames of the first `keep_frames` episodes are returned for contact sheets. A policy that
/// reads depth gets the pair's left depth through `depth_model`.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_aloha(
    actor: &mut dyn Actor,
    task: AlohaTask,
    size: [usize; 2],
    views: AlohaViews,
    depth_model: DepthModel,
    episodes: usize,
    seed_offset: u64,
    keep_frames: usize,
    progress: Option<&ProgressBar>,
) -> Result<(EvalReport, Vec<RecordedRollout>), EvalError> {
    let mut episode = AlohaEpisode::new(task, size, views, actor.reads_depth().then_some(depth_model))?;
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
    fn views_are_found_again_from_their_mapping_and_others_are_refused() {
        for wrist in [false, true] {
            for views in [AlohaViews::pairs(wrist), AlohaViews::lerobot(wrist)] {
                let n = views.0.len();
                assert_eq!(AlohaViews::of_mapping(&views.mapping(), n).expect("known"), views);
            }
        }
        assert!(AlohaViews::pairs(false).mapping().is_empty());
        // the mapping reads its views in name order: the wrists' left images before `top`
        assert_eq!(
            AlohaViews::lerobot(true).0,
            [
                AlohaSource::Left("left_wrist"),
                AlohaSource::Left("right_wrist"),
                AlohaSource::Top
            ]
        );
        let mut angle = StereoMapping::default();
        angle
            .add_flag("view=top,left=observation.images.angle")
            .expect("one camera");
        let e = AlohaViews::of_mapping(&angle, 1).unwrap_err().to_string();
        assert!(e.contains("observation.images.angle"), "{e}");
        let e = AlohaViews::of_mapping(&StereoMapping::default(), 2)
            .unwrap_err()
            .to_string();
        assert!(e.contains("the policy has 2 views"), "{e}");
    }

    /// `Top` shows the policy gym-aloha's `top` and no right image; `TopPair` the pair, whose
    /// left camera sits beside `top` and sees another image. `top` has no depth to give.
    #[test]
    fn the_one_camera_view_shows_top_itself() {
        let size = [48, 64];
        let depth = Some(DepthModel::Perfect);
        let e = AlohaEpisode::new(AlohaTask::Insertion, size, AlohaViews::lerobot(false), depth).err();
        assert!(e.is_some_and(|e| e.to_string().contains("not for `observation.images.top`")));
        let mut single = match AlohaEpisode::new(AlohaTask::Insertion, size, AlohaViews::lerobot(false), None)
        {
            Err(EvalError::Sim(sp_sim::SimError::NoRenderer))
                if std::env::var_os("STEREOPOLICY_SKIP_WITHOUT_EGL").is_some() =>
            {
                return;
            }
            episode => episode.expect("an episode seen through `top`"),
        };
        let mut pair =
            AlohaEpisode::new(AlohaTask::Insertion, size, AlohaViews::pairs(false), None).expect("pair");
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
        // With the wrist pairs: `top`'s pair first, as recorded; LeRobot's views read the
        // wrist pairs' left images and `top`, in the mapping's order.
        let mut wrists =
            AlohaEpisode::new(AlohaTask::Insertion, size, AlohaViews::pairs(true), None).expect("wrists");
        wrists.reset(3);
        let seen_wrists = wrists.observe().expect("wrists");
        assert_eq!(seen_wrists.inputs.views.len(), 3);
        assert!(seen_wrists.inputs.views.iter().all(|v| v.right.is_some()));
        assert_eq!(seen_wrists.inputs.views[0].left, seen_pair.inputs.views[0].left);
        let mut lerobot =
            AlohaEpisode::new(AlohaTask::Insertion, size, AlohaViews::lerobot(true), None).expect("lerobot");
        lerobot.reset(3);
        let seen_lerobot = lerobot.observe().expect("lerobot");
        let lefts: Vec<&Vec<u8>> = seen_lerobot.inputs.views.iter().map(|v| &v.left).collect();
        assert_eq!(
            lefts,
            [
                &seen_wrists.inputs.views[1].left,
                &seen_wrists.inputs.views[2].left,
                &top.rgb
            ]
        );
        assert!(seen_lerobot.inputs.views.iter().all(|v| v.right.is_none()));
    }
}
