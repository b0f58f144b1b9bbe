//! The paper's hardware and design studies (DESIGN.md 10), StereoPolicy-DP against RGB-DP under
//! each condition, on the shared runner:
//!
//! - `baseline-distance` (fig. 6): stereo baselines x camera distances; r = baseline / distance
//!   (the paper finds the best r in about [0.09, 0.13]); RGB-DP at each distance.
//! - `camera-angles` (fig. 5): the rig's ten named views.
//! - `no-wrist` (table 5): with and without the wrist stereo camera.
//! - `data`: success against the number of demonstrations.
//! - `components` (fig. 7): StereoPolicy-DP with a part removed or swapped (recipe overrides).
//! - `backbones` (fig. 7): StereoPolicy-DP from each pretrained network whose file is present.

use std::path::PathBuf;

use sp_policy::encoder::{Backbone, EncoderVariant, VitRole};
use sp_sim::ViewAngle;

use super::runner::{self, RunSpec, StudyRecipe};
use super::{StudyFlags, report};
use crate::args::{SceneArgs, kebab_name};

/// Which design study, with what it sweeps.
#[derive(Debug, Clone)]
pub enum DesignStudy {
    BaselineDistance {
        baselines: Vec<f64>,
        distances: Vec<f64>,
    },
    CameraAngles,
    NoWrist,
    Data {
        demos: Vec<usize>,
    },
    Components,
    Backbones {
        /// Holds `<backbone>.safetensors` for the networks to compare.
        weights_dir: PathBuf,
    },
}

/// What every design study takes.
#[derive(clap::Args, Debug)]
pub struct DesignArgs {
    #[command(flatten)]
    pub flags: StudyFlags,
    /// The methods compared under each condition of `camera-angles`, `no-wrist` and `data`, by
    /// encoder variant [default: stereo,rgb]; when one reads depth, the datasets record it (the
    /// paper's table 5 compares every modality with and without the wrist camera).
    #[arg(long, value_delimiter = ',', value_parser = crate::args::kebab::<EncoderVariant>)]
    pub methods: Vec<EncoderVariant>,
    /// The study's folder [default: out/study-<name>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct BaselineDistanceArgs {
    #[command(flatten)]
    pub design: DesignArgs,
    /// Baselines in metres [default: quick 0.02,0.06,0.09,0.18 (r 0.025-0.225 at 0.8 m, about
    /// 70 min); full 0.02,0.04,0.06,0.10,0.14, the paper's grid].
    #[arg(long, value_delimiter = ',')]
    pub baselines: Vec<f64>,
    /// Camera distances in metres [default: quick 0.8; full 0.6,0.8,1.0].
    #[arg(long, value_delimiter = ',')]
    pub distances: Vec<f64>,
}

impl BaselineDistanceArgs {
    /// The (baselines, distances) grid: as given, else the budget's.
    pub fn grid(&self) -> (Vec<f64>, Vec<f64>) {
        let full = self.design.flags.budget == super::Budget::Full;
        let or = |given: &[f64], quick: &[f64], paper: &[f64]| match given {
            [] if full => paper.to_vec(),
            [] => quick.to_vec(),
            list => list.to_vec(),
        };
        (
            or(
                &self.baselines,
                &[0.02, 0.06, 0.09, 0.18],
                &[0.02, 0.04, 0.06, 0.10, 0.14],
            ),
            or(&self.distances, &[0.8], &[0.6, 0.8, 1.0]),
        )
    }
}

#[derive(clap::Args, Debug)]
pub struct BackbonesArgs {
    #[command(flatten)]
    pub design: DesignArgs,
    /// A folder of local weights files named `<backbone>.safetensors` (resnet18,
    /// edgenext-small, dinov2-vits14, dinov2-vitb14, openclip-vitb16, siglip-so400m14); a network without its
    /// file is reported as skipped, never run on random weights.
    #[arg(long)]
    pub weights_dir: PathBuf,
}

/// The backbones without their file in `dir`, named with the file looked for.
fn skipped(dir: &std::path::Path) -> Vec<String> {
    Backbone::ALL
        .into_iter()
        .filter(|b| !weights_file(dir, *b).is_file())
        .map(|b| format!("`{}` ({})", b.name(), weights_file(dir, b).display()))
        .collect()
}

/// The weights file of `backbone` in `dir`.
fn weights_file(dir: &std::path::Path, backbone: Backbone) -> PathBuf {
    dir.join(format!("{}.safetensors", backbone.name()))
}

const STEREO: (EncoderVariant, &str) = (EncoderVariant::Stereo, "StereoPolicy-DP");
const RGB: (EncoderVariant, &str) = (EncoderVariant::Rgb, "RGB-DP");

/// One ablation of `components`.
struct Ablation {
    condition: &'static str,
    folder: &'static str,
    /// Recipe keys set on the stereo policy's training recipe.
    overrides: Vec<(String, toml::Value)>,
}

fn components() -> Vec<Ablation> {
    let s = |v: &str| toml::Value::String(v.to_string());
    let ablation = |condition, folder, set: Vec<(&str, toml::Value)>| Ablation {
        condition,
        folder,
        overrides: set.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
    };
    let transformer = |key: &str| format!("policy.encoder.transformer.{key}");
    let (layers, readout) = (transformer("layers"), transformer("readout"));
    let (cross, rope) = (transformer("cross_attention"), transformer("rope"));
    vec![
        ablation("full", "full", vec![]),
        ablation(
            "no Stereo Transformer (each image's mean token, concatenated)",
            "no-transformer",
            vec![
                (layers.as_str(), toml::Value::Integer(0)),
                (readout.as_str(), s("concat")),
            ],
        ),
        ablation(
            "no cross-attention (each image's mean token, concatenated)",
            "no-cross-attention",
            vec![
                (cross.as_str(), toml::Value::Boolean(false)),
                (readout.as_str(), s("concat")),
            ],
        ),
        ablation(
            "no RoPE",
            "no-rope",
            vec![(rope.as_str(), toml::Value::Boolean(false))],
        ),
        ablation(
            "mean readout",
            "mean-readout",
            vec![(readout.as_str(), s("mean"))],
        ),
        ablation(
            "left image only",
            "left-only",
            vec![("policy.encoder.left_only", toml::Value::Boolean(true))],
        ),
        ablation(
            "no C5 keypoints",
            "no-keypoints",
            vec![("policy.encoder.keypoints", toml::Value::Integer(0))],
        ),
        ablation(
            "P2 tokens",
            "p2-tokens",
            vec![("policy.encoder.token_level", s("p2"))],
        ),
        ablation(
            "no FPN (C5 tokens)",
            "c5-tokens",
            vec![("policy.encoder.token_level", s("c5"))],
        ),
    ]
}

/// The runs of `study`: (method, condition) x training seeds; `methods` are compared under each
/// condition of the studies that compare methods.
fn plan(
    study: &DesignStudy,
    recipe: &StudyRecipe,
    methods: &[(EncoderVariant, &str)],
    seeds: usize,
) -> Vec<RunSpec> {
    let scene = &recipe.scene;
    // One seed-0 run per cell, under its condition; the seeds are added at the end.
    let mut cells: Vec<RunSpec> = Vec::new();
    let mut overrides: Vec<Vec<(String, toml::Value)>> = Vec::new();
    let mut pretrained: Vec<Option<(Backbone, PathBuf, VitRole)>> = Vec::new();
    let mut add = |method: (EncoderVariant, &str),
                   scene: SceneArgs,
                   demos: usize,
                   condition: String,
                   folder: String| {
        let mut spec = RunSpec::method(recipe, method.1, method.0, 0);
        spec.scene = scene;
        spec.demos = demos;
        cells.push(spec.under(&condition, &folder));
    };
    match study {
        DesignStudy::BaselineDistance { baselines, distances } => {
            for &d in distances {
                let at = |b: f64| SceneArgs {
                    baseline_m: b,
                    distance_m: d,
                    ..scene.clone()
                };
                for &b in baselines {
                    let condition = format!("b {:.0} cm, d {d:.1} m, r {:.3}", b * 100.0, b / d);
                    add(STEREO, at(b), recipe.demos, condition, format!("b{b:.3}-d{d:.2}"));
                }
                // One image of the pair: the baseline does not matter to RGB-DP.
                add(
                    RGB,
                    at(scene.baseline_m),
                    recipe.demos,
                    format!("d {d:.1} m"),
                    format!("d{d:.2}"),
                );
            }
        }
        DesignStudy::CameraAngles => {
            for angle in ViewAngle::ALL {
                for &method in methods {
                    let at = SceneArgs {
                        angle,
                        ..scene.clone()
                    };
                    add(method, at, recipe.demos, angle.name().into(), angle.name().into());
                }
            }
        }
        DesignStudy::NoWrist => {
            for wrist in [true, false] {
                for &method in methods {
                    let at = SceneArgs {
                        wrist,
                        ..scene.clone()
                    };
                    let (condition, folder) = if wrist {
                        ("with wrist", "wrist")
                    } else {
                        ("no wrist", "no-wrist")
                    };
                    add(method, at, recipe.demos, condition.into(), folder.into());
                }
            }
        }
        DesignStudy::Data { demos } => {
            for &n in demos {
                for &method in methods {
                    add(
                        method,
                        scene.clone(),
                        n,
                        format!("{n} demos"),
                        format!("demos-{n}"),
                    );
                }
            }
        }
        DesignStudy::Components => {
            for ablation in components() {
                let folder = ablation.folder.to_string();
                add(
                    STEREO,
                    scene.clone(),
                    recipe.demos,
                    ablation.condition.into(),
                    folder,
                );
                overrides.push(ablation.overrides);
            }
        }
        DesignStudy::Backbones { weights_dir } => {
            add(
                STEREO,
                scene.clone(),
                recipe.demos,
                "ResNet18-GN from scratch + FPN (the default)".into(),
                "scratch".into(),
            );
            pretrained.push(None);
            for backbone in Backbone::ALL {
                let file = weights_file(weights_dir, backbone);
                if !file.is_file() {
                    continue;
                }
                // A ViT both ways: the 2D encoder in place of the CNN (fig. 7's axis), and the
                // frozen branch beside it (the DINOv2 slot).
                let roles: &[VitRole] = match backbone.vit() {
                    Some(_) => &[VitRole::Tokens, VitRole::Features],
                    None => &[VitRole::Features],
                };
                for &role in roles {
                    let folder = match (backbone.vit(), role) {
                        (Some(_), VitRole::Tokens) => format!("{}-tokens", backbone.name()),
                        _ => backbone.name(),
                    };
                    add(
                        STEREO,
                        scene.clone(),
                        recipe.demos,
                        backbone.describe(role),
                        folder,
                    );
                    pretrained.push(Some((backbone, file.clone(), role)));
                }
            }
        }
    }
    // The ablations' recipe edits and pretrained files, one per cell in order (none for the
    // other studies).
    for (cell, edits) in cells.iter_mut().zip(overrides) {
        cell.overrides = edits;
    }
    for (cell, file) in cells.iter_mut().zip(pretrained) {
        cell.pretrained = file;
    }
    cells
        .into_iter()
        .flat_map(|cell| (0..seeds as u64).map(move |seed| cell.with_seed(seed)))
        .collect()
}

/// success_vs_r.png: StereoPolicy-DP's success against r = baseline / distance, a colour per
/// distance, the paper's best band [0.09, 0.13] shaded, RGB-DP at each distance dashed.
fn success_against_r(
    out: &std::path::Path,
    task: &str,
    specs: &[RunSpec],
    results: &[runner::RunResult],
    distances: &[f64],
) -> anyhow::Result<()> {
    use crate::figure::{PALETTE, Point, Reference, Scatter, success_scatter};
    let group = |d: f64| distances.iter().position(|&x| (x - d).abs() < 1e-9).unwrap_or(0);
    let (mut points, mut references) = (Vec::new(), Vec::new());
    for cell in report::cells(results) {
        let Some(spec) = specs
            .iter()
            .find(|s| s.condition == cell.condition && s.label == cell.label)
        else {
            continue;
        };
        let (rate, stderr) = cell.success();
        let g = group(spec.scene.distance_m);
        if spec.variant == EncoderVariant::Stereo {
            let x = spec.scene.baseline_m / spec.scene.distance_m;
            points.push(Point {
                x,
                rate,
                stderr,
                group: g,
            });
        } else {
            references.push(Reference { rate, group: g });
        }
    }
    let groups: Vec<(String, plotters::style::RGBColor)> = distances
        .iter()
        .enumerate()
        .map(|(i, d)| {
            (
                format!("distance {d:.1} m (RGB-DP dashed)"),
                PALETTE[1 + i % (PALETTE.len() - 1)],
            )
        })
        .collect();
    success_scatter(
        &out.join("success_vs_r"),
        &Scatter {
            title: &format!("{task}: StereoPolicy-DP success against baseline / distance"),
            x_desc: "r = baseline / distance",
            points: &points,
            groups: &groups,
            band: Some((0.09, 0.13, "the paper's best r")),
            references: &references,
        },
    )
}

fn name(study: &DesignStudy) -> &'static str {
    match study {
        DesignStudy::BaselineDistance { .. } => "baseline-distance",
        DesignStudy::CameraAngles => "camera-angles",
        DesignStudy::NoWrist => "no-wrist",
        DesignStudy::Data { .. } => "data",
        DesignStudy::Components => "components",
        DesignStudy::Backbones { .. } => "backbones",
    }
}

fn about(study: &DesignStudy) -> String {
    let text = match study {
        DesignStudy::BaselineDistance { .. } => {
            "Each (baseline, distance) cell records its own dataset with that external rig; RGB-DP trains once per distance (it reads the left image alone). The paper (fig. 6) finds stereo best at r = baseline / distance in about [0.09, 0.13].\n\n![StereoPolicy-DP's success against r, RGB-DP dashed](success_vs_r.png)"
        }
        DesignStudy::CameraAngles => {
            "Each named view records its own dataset with the external rig there. The paper (fig. 5) finds the largest stereo gain on front views (+18 / +14)."
        }
        DesignStudy::NoWrist => {
            "With the wrist stereo camera as a second view (on ALOHA a pair on each gripper: two more views), and without it. The paper (table 5): stereo 96 -> 94, RGB 90 -> 86 without the wrist camera."
        }
        DesignStudy::Data { .. } => "The first n demonstrations of the same seeds at each size.",
        DesignStudy::Components => {
            "StereoPolicy-DP with one part removed or swapped, by recipe overrides of the cpu-small stereo encoder (`runs/<part>/stereo/seed-<s>/recipe.toml` holds each). The paper's fig. 7 removes the Stereo Transformer (0.94 -> 0.85): here its tokens go through the token MLP and each image's mean token is concatenated (`transformer.layers = 0`, `readout = \"concat\"`). Without cross-attention a CLS token on the left stream would never see the right image, so that ablation reads out the same concatenation. No RoPE keeps the sin-cos grid positions of the cpu-small preset. No FPN reads C5 through the FPN's 1x1 lateral convolution alone (`token_level = \"c5\"`, stride 32: 2x2 tokens on the 58x58 crops of 64x64 images, where the preset's P3 gives 8x8). The C5 keypoints (ours, not the paper's) stay in every ablation but their own. Without pretrained weights a frozen DINOv2 would be random features, so the cpu-small preset has none (`study backbones` takes weights files)."
        }
        DesignStudy::Backbones { weights_dir } => {
            let skipped = match skipped(weights_dir).as_slice() {
                [] => String::new(),
                list => format!("\n\n**Skipped, no weights file:** {}.", list.join(", ")),
            };
            return format!(
                "StereoPolicy-DP from the pretrained networks whose files are in `{}` (`train --backbone NAME --backbone-weights FILE [--vit-role tokens|features]`), beside the from-scratch default: torchvision's ResNet18 and timm's EdgeNeXt-S (the paper's other multi-scale CNN) in place of the from-scratch CNN, both trained on; each ViT twice, frozen: as the 2D encoder of both images in place of the CNN (its blocks 1/4, 1/2, 3/4 and all the way through the FPN to the token grid: the paper's fig. 7 comparison) and as the feature branch on the external view beside the CNN (the slot of the paper's DINOv2). Each run's recipe records its file's sha256.{skipped}",
                weights_dir.display()
            );
        }
    };
    text.to_string()
}

pub fn run(kind: DesignStudy, args: &DesignArgs) -> anyhow::Result<()> {
    let study = name(&kind);
    let compares_methods = matches!(
        kind,
        DesignStudy::CameraAngles | DesignStudy::NoWrist | DesignStudy::Data { .. }
    );
    if !args.methods.is_empty() && !compares_methods {
        anyhow::bail!(
            "--methods: study {study} runs its own methods; camera-angles, no-wrist and data take a list"
        );
    }
    let methods: Vec<(EncoderVariant, &str)> = match args.methods.as_slice() {
        [] => vec![STEREO, RGB],
        list => list.iter().map(|&v| (v, super::modalities::label(v))).collect(),
    };
    let recipe = args.flags.recipe(methods.iter().any(|(v, _)| v.reads_depth()));
    // (no-wrist runs on ALOHA too: its wrist pairs are on the grippers)
    let moves_cameras = matches!(
        kind,
        DesignStudy::BaselineDistance { .. } | DesignStudy::CameraAngles
    );
    if let Some(task) = recipe.aloha
        && moves_cameras
    {
        anyhow::bail!(
            "study {study} moves the benchmark's cameras, and {} keeps gym-aloha's (the stereo \
             pair on `top`): run it on a benchmark --task, or run data, components, no-wrist or \
             backbones on ALOHA",
            task.name()
        );
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("out/study-{study}")));
    runner::begin(&recipe, &out, &format!("study {study}"))?;
    let specs = plan(&kind, &recipe, &methods, args.flags.seeds());
    println!(
        "study {study}: task {}, {} runs of {} steps, {} episodes each on seeds {}..",
        recipe.task_name(),
        specs.len(),
        recipe.training.steps,
        recipe.eval_episodes,
        recipe.eval_seed
    );
    if let DesignStudy::Backbones { weights_dir } = &kind {
        for missing in skipped(weights_dir) {
            println!("study {study}: skipped, no weights file: {missing}");
        }
    }
    let results = runner::run_all(&recipe, &specs, &out)?;
    let task = recipe.task_name();
    if let DesignStudy::BaselineDistance { distances, .. } = &kind {
        success_against_r(&out, task, &specs, &results, distances)?;
    }
    report::write(
        &out,
        &recipe,
        &results,
        &report::ReportText {
            title: &format!("Study {study}: {task}"),
            command: &format!(
                "stereopolicy study {study} {} --budget {}{}{}{}",
                recipe.task_flag(),
                kebab_name(&args.flags.budget),
                match args.methods.as_slice() {
                    [] => String::new(),
                    list => {
                        let names: Vec<String> = list.iter().map(kebab_name).collect();
                        format!(" --methods {}", names.join(","))
                    }
                },
                args.flags.overrides(),
                match &kind {
                    DesignStudy::Backbones { weights_dir } =>
                        format!(" --weights-dir {}", weights_dir.display()),
                    DesignStudy::BaselineDistance { baselines, distances } => {
                        let list = |v: &[f64]| v.iter().map(f64::to_string).collect::<Vec<_>>().join(",");
                        format!(" --baselines {} --distances {}", list(baselines), list(distances))
                    }
                    _ => String::new(),
                }
            ),
            about: &about(&kind),
        },
    )
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        study: super::super::StudyFlags,
    }

    #[derive(Parser)]
    struct Design {
        #[command(flatten)]
        design: DesignArgs,
    }

    #[derive(Parser)]
    struct Grid {
        #[command(flatten)]
        grid: BaselineDistanceArgs,
    }

    /// The quick budget's grid spans the paper's r at one distance; the full one is the paper's.
    #[test]
    fn the_baseline_distance_grid_follows_the_budget_unless_given() {
        let grid = |args: &[&str]| {
            Grid::parse_from(std::iter::once("study").chain(args.iter().copied()))
                .grid
                .grid()
        };
        assert_eq!(grid(&[]), (vec![0.02, 0.06, 0.09, 0.18], vec![0.8]));
        assert_eq!(
            grid(&["--budget", "full"]),
            (vec![0.02, 0.04, 0.06, 0.10, 0.14], vec![0.6, 0.8, 1.0])
        );
        assert_eq!(
            grid(&["--budget", "full", "--distances", "0.7"]),
            (vec![0.02, 0.04, 0.06, 0.10, 0.14], vec![0.7])
        );
    }

    /// `--methods` puts each listed method under every condition of the studies that compare
    /// methods; the others refuse it before running anything.
    #[test]
    fn listed_methods_run_under_each_condition_and_only_where_methods_are_compared() {
        let recipe = Flags::parse_from(["study"]).study.recipe(true);
        let methods = [(EncoderVariant::Rgbd, "RGBD-DP"), STEREO];
        let runs: Vec<String> = plan(&DesignStudy::NoWrist, &recipe, &methods, 1)
            .iter()
            .map(|r| format!("{} {}", r.name.display(), r.label))
            .collect();
        assert_eq!(
            runs,
            [
                "wrist/rgbd/seed-0 RGBD-DP",
                "wrist/stereo/seed-0 StereoPolicy-DP",
                "no-wrist/rgbd/seed-0 RGBD-DP",
                "no-wrist/stereo/seed-0 StereoPolicy-DP",
            ]
        );
        let args = Design::parse_from(["study", "--methods", "rgbd,stereo"]).design;
        let error = run(DesignStudy::Components, &args).unwrap_err().to_string();
        assert!(
            error.contains("--methods") && error.contains("components"),
            "{error}"
        );
    }

    /// A ViT's file gives two runs (in place of the CNN and beside it), a CNN's one; the
    /// components study removes the transformer, the cross-attention and RoPE by recipe keys.
    #[test]
    fn each_vit_file_runs_in_both_roles_and_components_cut_the_transformer() {
        let dir = std::env::temp_dir().join(format!("sp-design-plan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["resnet18", "edgenext-small", "openclip-vitb16"] {
            std::fs::write(dir.join(format!("{name}.safetensors")), b"").unwrap();
        }
        let recipe = Flags::parse_from(["study"]).study.recipe(false);
        let study = DesignStudy::Backbones {
            weights_dir: dir.clone(),
        };
        let runs: Vec<_> = plan(&study, &recipe, &[STEREO, RGB], 1)
            .into_iter()
            .map(|r| {
                (
                    r.name.display().to_string(),
                    r.pretrained.map(|(b, _, role)| (b, role)),
                )
            })
            .collect();
        assert_eq!(
            runs,
            [
                ("scratch/stereo/seed-0".to_string(), None),
                (
                    "resnet18/stereo/seed-0".into(),
                    Some((Backbone::Resnet18, VitRole::Features))
                ),
                (
                    "edgenext-small/stereo/seed-0".into(),
                    Some((Backbone::EdgenextSmall, VitRole::Features))
                ),
                (
                    "openclip-vitb16-tokens/stereo/seed-0".into(),
                    Some((Backbone::OpenclipVitb16, VitRole::Tokens))
                ),
                (
                    "openclip-vitb16/stereo/seed-0".into(),
                    Some((Backbone::OpenclipVitb16, VitRole::Features))
                ),
            ]
        );
        std::fs::remove_dir_all(&dir).unwrap();

        let cut: Vec<_> = plan(&DesignStudy::Components, &recipe, &[STEREO, RGB], 1)
            .into_iter()
            .filter(|r| r.name.starts_with("no-transformer") || r.name.starts_with("no-rope"))
            .map(|r| r.overrides)
            .collect();
        let key = |k: &str| format!("policy.encoder.transformer.{k}");
        assert_eq!(
            cut,
            [
                vec![
                    (key("layers"), toml::Value::Integer(0)),
                    (key("readout"), toml::Value::String("concat".into()))
                ],
                vec![(key("rope"), toml::Value::Boolean(false))],
            ]
        );
    }
}
