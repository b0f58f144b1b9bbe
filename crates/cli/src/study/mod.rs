//! `stereopolicy study ...`: the paper's comparisons as commands on the built-in benchmark, on
//! one shared runner ([`runner`]): one dataset, every run trained with one recipe, evaluated on
//! the study seeds ([`sp_eval::STUDY_SEED_OFFSET`]), resumable, with a report (Markdown, PNG,
//! JSON with the commit).

mod design;
mod modalities;
mod report;
pub mod runner;

pub use runner::CheckpointEval;

use serde::{Deserialize, Serialize};
use sp_policy::PolicyPreset;
use sp_sim::aloha::AlohaTask;

use crate::args::SceneArgs;
use runner::StudyRecipe;

#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    #[command(subcommand)]
    pub study: Study,
}

#[derive(clap::Subcommand, Debug)]
pub enum Study {
    /// The paper's main comparison: RGB, RGB-D, RGBD-3DDA, point clouds (PointNet, DP3),
    /// Multi-View and StereoPolicy-DP with one recipe on one dataset.
    Modalities(modalities::ModalitiesArgs),
    /// Stereo baseline x camera distance (fig. 6): success against r = baseline / distance.
    BaselineDistance(design::BaselineDistanceArgs),
    /// StereoPolicy-DP and RGB-DP on the rig's ten named camera views (fig. 5).
    CameraAngles(design::DesignArgs),
    /// With and without the wrist stereo camera (table 5).
    NoWrist(design::DesignArgs),
    /// Success against the number of demonstrations (`--demos 30,100,300,1000`).
    Data(design::DesignArgs),
    /// StereoPolicy-DP with each part removed or swapped (fig. 7).
    Components(design::DesignArgs),
    /// StereoPolicy-DP from pretrained networks (fig. 7's backbones) whose local files are in
    /// `--weights-dir`; missing ones are reported as skipped.
    Backbones(design::BackbonesArgs),
}

/// How much a study spends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Budget {
    /// The demo's recipe (1000 demos, 2000 steps of batch 16), one training seed, the final
    /// checkpoint: about 1-2 hours for the seven methods on 2 cores.
    Quick,
    /// Three training seeds per method and five evaluated checkpoints per run (the paper's
    /// protocol), the same recipe.
    Full,
}

/// What every study takes: the scene, the budget and its overrides.
#[derive(clap::Args, Debug)]
pub struct StudyFlags {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// One of LeRobot's ALOHA tasks (`transfer-cube`, `insertion`) in place of `--task`:
    /// gym-aloha's models and scripted experts, the stereo pair on `top` (with its left depth
    /// when a method reads depth), at 96x128 unless `--image-size` gives another size than the
    /// benchmark's 64x64.
    /// The studies that move the benchmark's cameras (baseline-distance, camera-angles,
    /// no-wrist) do not take it.
    #[arg(long, value_parser = crate::args::kebab::<AlohaTask>)]
    pub aloha: Option<AlohaTask>,
    #[arg(long, value_enum, default_value_t = Budget::Quick)]
    pub budget: Budget,
    /// Expert demonstrations [default: 1000, ALOHA 50]; `study data` takes a list
    /// (30,100,300,1000).
    #[arg(long, value_delimiter = ',')]
    pub demos: Vec<usize>,
    /// Training seeds per method [default: 1 quick, 3 full].
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Training steps per run [default: the preset's].
    #[arg(long)]
    pub steps: Option<usize>,
    /// Evaluated checkpoints per run, the last one final [default: 1 quick, 5 full].
    #[arg(long)]
    pub checkpoints: Option<usize>,
    /// Evaluation episodes per checkpoint [default: 50].
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Offset of the evaluation seeds [default: the study seeds, 700000].
    #[arg(long)]
    pub eval_seed: Option<u64>,
}

impl StudyFlags {
    /// The shared recipe of the study's runs (cpu-small preset and its training recipe), with
    /// depth recorded when `depth`.
    fn recipe(&self, depth: bool) -> StudyRecipe {
        let preset = PolicyPreset::CpuSmall;
        let mut training = preset.training();
        if let Some(steps) = self.steps {
            training.steps = steps;
            training.warmup_steps = training.warmup_steps.min(steps / 4).max(1);
        }
        let full = self.budget == Budget::Full;
        let mut scene = self.scene.clone();
        if self.aloha.is_some() && scene.image_size == SceneArgs::default().image_size {
            scene.image_size = crate::collect::ALOHA_IMAGE_SIZE.to_vec();
        }
        StudyRecipe {
            demos: self.demos.iter().copied().max().unwrap_or(match self.aloha {
                Some(_) => crate::collect::ALOHA_EPISODES,
                None => 1000,
            }),
            depth,
            preset,
            training,
            scene,
            eval_episodes: self.eval_episodes.unwrap_or(50),
            eval_seed: self.eval_seed.unwrap_or(sp_eval::STUDY_SEED_OFFSET),
            checkpoints: self.checkpoints.unwrap_or(if full { 5 } else { 1 }),
            aloha: self.aloha,
        }
    }

    fn seeds(&self) -> usize {
        self.seeds
            .unwrap_or(if self.budget == Budget::Full { 3 } else { 1 })
            .max(1)
    }

    /// The flags that changed the budget's defaults, as given (for the report's command line).
    fn overrides(&self) -> String {
        let mut s = String::new();
        let flags = [
            (
                "--demos",
                (!self.demos.is_empty()).then(|| {
                    let list: Vec<String> = self.demos.iter().map(|d| d.to_string()).collect();
                    list.join(",")
                }),
            ),
            ("--seeds", self.seeds.map(|v| v.to_string())),
            ("--steps", self.steps.map(|v| v.to_string())),
            ("--checkpoints", self.checkpoints.map(|v| v.to_string())),
            ("--eval-episodes", self.eval_episodes.map(|v| v.to_string())),
            ("--eval-seed", self.eval_seed.map(|v| v.to_string())),
        ];
        for (flag, value) in flags {
            if let Some(v) = value {
                s.push_str(&format!(" {flag} {v}"));
            }
        }
        let default = SceneArgs::default();
        if self.scene.baseline_m != default.baseline_m {
            s.push_str(&format!(" --baseline-m {}", self.scene.baseline_m));
        }
        if self.scene.distance_m != default.distance_m {
            s.push_str(&format!(" --distance-m {}", self.scene.distance_m));
        }
        if self.scene.angle != default.angle {
            s.push_str(&format!(" --angle {}", self.scene.angle.name()));
        }
        if self.scene.image_size != default.image_size {
            let [h, w] = [self.scene.image_size[0], self.scene.image_size[1]];
            s.push_str(&format!(" --image-size {h} {w}"));
        }
        if self.scene.wrist {
            s.push_str(" --wrist");
        }
        if self.scene.depth_model != sp_sim::depth_sensor::DepthModel::Perfect {
            s.push_str(&format!(" --depth-model {}", self.scene.depth_model));
        }
        if self.scene.object_material != sp_sim::material::ObjectMaterial::Default {
            s.push_str(&format!(" --object-material {}", self.scene.object_material));
        }
        s
    }
}

pub fn run(args: StudyArgs) -> anyhow::Result<()> {
    match args.study {
        Study::Modalities(args) => modalities::run(args),
        Study::BaselineDistance(args) => {
            let (baselines, distances) = args.grid();
            design::run(
                design::DesignStudy::BaselineDistance { baselines, distances },
                &args.design,
            )
        }
        Study::CameraAngles(args) => design::run(design::DesignStudy::CameraAngles, &args),
        Study::NoWrist(args) => design::run(design::DesignStudy::NoWrist, &args),
        Study::Data(args) => {
            let demos = match args.flags.demos.as_slice() {
                [] => vec![30, 100, 300, 1000],
                list => list.to_vec(),
            };
            design::run(design::DesignStudy::Data { demos }, &args)
        }
        Study::Components(args) => design::run(design::DesignStudy::Components, &args),
        Study::Backbones(args) => design::run(
            design::DesignStudy::Backbones {
                weights_dir: args.weights_dir.clone(),
            },
            &args.design,
        ),
    }
}
