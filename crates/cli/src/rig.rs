//! `stereopolicy rig`: a planner for choosing and mounting a stereo camera for a stereo policy.
//!
//! Formulas (a rectified pinhole pair, focal length f in pixels, baseline B, z-depth Z; Hartley
//! and Zisserman, *Multiple View Geometry*, 2nd ed., section 11.12 and the triangulation of
//! chapter 12 for the rectified case):
//! - disparity d(Z) = f B / Z pixels;
//! - depth resolution |dZ/dd| = Z^2 / (f B) metres per pixel of disparity (finer near);
//! - overlap: a point at depth Z seen at column u of the left image is at u - d(Z) in the right
//!   one, so the fraction of left columns whose points at Z the right camera also sees is
//!   1 - d(Z) / W;
//! - the encoder compares left and right tokens of stride s pixels (the Stereo Transformer's
//!   token grid), so the workspace's depth range spans (d(near) - d(far)) / s tokens of disparity;
//! - the paper's advice (fig. 6): success peaks for r = B / distance in about [0.09, 0.13].

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde::Serialize;
use sp_policy::encoder::{EncoderConfig, EncoderVariant, ImageConfig};
use sp_policy::{DiffusionPolicy, PolicyPreset};

/// The paper's band of baseline / distance (fig. 6).
pub const PAPER_BAND: [f64; 2] = [0.09, 0.13];
/// Below this fraction of shared columns at the near plane, warn.
pub const MIN_OVERLAP: f64 = 0.8;

#[derive(Args, Debug)]
pub struct RigArgs {
    /// Metres from the rig to the workspace centre.
    #[arg(long)]
    pub distance_m: f64,
    /// Depth extent of the workspace along the optical axis, centred on --distance-m (metres).
    #[arg(long, default_value_t = 0.3)]
    pub workspace_depth_m: f64,
    /// Baseline in metres; without one the planner recommends one.
    #[arg(long)]
    pub baseline_m: Option<f64>,
    /// Vertical field of view in degrees (square pixels); ignored with --fx or --dataset.
    #[arg(long, default_value_t = 45.0)]
    pub fovy_deg: f64,
    /// Focal length in pixels, in place of --fovy-deg.
    #[arg(long)]
    pub fx: Option<f64>,
    /// Image height and width as the policy reads them.
    #[arg(long, num_args = 2, value_names = ["H", "W"], default_values_t = [64, 64])]
    pub image_size: Vec<usize>,
    /// The encoder's token grid from a preset (`cpu-small`: P3, stride 8; `paper`: P2, stride 4).
    #[arg(long, default_value = "cpu-small", value_parser = crate::args::kebab::<PolicyPreset>)]
    pub preset: PolicyPreset,
    /// The token grid of a trained checkpoint instead of --preset.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Read baseline, focal length and image size from a LeRobot dataset's stereo calibration
    /// (the first calibrated pair, or --view).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// The view of --dataset to read.
    #[arg(long)]
    pub view: Option<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// A rig's geometry as the planner reads it.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Rig {
    pub distance_m: f64,
    pub near_m: f64,
    pub far_m: f64,
    pub baseline_m: f64,
    pub fx: f64,
    pub width: usize,
    /// Token stride of the encoder in image pixels.
    pub token_stride: usize,
}

/// What the planner says of a rig.
#[derive(Debug, Clone, Serialize)]
pub struct Plan {
    pub rig: Rig,
    /// Baseline / distance.
    pub r: f64,
    pub in_paper_band: bool,
    /// Disparity in pixels at near, centre and far.
    pub disparity_px: [f64; 3],
    /// Disparity range over the workspace, pixels and encoder tokens.
    pub disparity_range_px: f64,
    pub disparity_range_tokens: f64,
    /// Metres of depth per pixel of disparity at near and far.
    pub depth_per_px_m: [f64; 2],
    /// Fraction of left columns shared with the right image at near and far.
    pub overlap: [f64; 2],
    pub warnings: Vec<String>,
}

impl Rig {
    pub fn disparity(&self, depth_m: f64) -> f64 {
        self.fx * self.baseline_m / depth_m
    }

    pub fn depth_per_px(&self, depth_m: f64) -> f64 {
        depth_m * depth_m / (self.fx * self.baseline_m)
    }

    pub fn overlap(&self, depth_m: f64) -> f64 {
        (1.0 - self.disparity(depth_m) / self.width as f64).max(0.0)
    }

    pub fn plan(self) -> Plan {
        let r = self.baseline_m / self.distance_m;
        let disparity_px = [self.near_m, self.distance_m, self.far_m].map(|z| self.disparity(z));
        let range = disparity_px[0] - disparity_px[2];
        let tokens = range / self.token_stride as f64;
        let overlap = [self.overlap(self.near_m), self.overlap(self.far_m)];
        let in_paper_band = (PAPER_BAND[0]..=PAPER_BAND[1]).contains(&r);
        let mut warnings = Vec::new();
        if !in_paper_band {
            warnings.push(format!(
                "r = {r:.3} is outside the paper's band [{}, {}]: a baseline of {:.3}-{:.3} m suits {:.2} m",
                PAPER_BAND[0],
                PAPER_BAND[1],
                PAPER_BAND[0] * self.distance_m,
                PAPER_BAND[1] * self.distance_m,
                self.distance_m
            ));
        }
        if tokens < 1.0 {
            warnings.push(format!(
                "the workspace's disparity range is {range:.2} px, {tokens:.2} of the encoder's {}-px tokens: \
                 its near and far ends fall within one token of disparity",
                self.token_stride
            ));
        }
        if overlap[0] < MIN_OVERLAP {
            warnings.push(format!(
                "at the near plane ({:.2} m) only {:.0}% of the left image is also in the right one (under {:.0}%)",
                self.near_m,
                overlap[0] * 100.0,
                MIN_OVERLAP * 100.0
            ));
        }
        Plan {
            rig: self,
            r,
            in_paper_band,
            disparity_px,
            disparity_range_px: range,
            disparity_range_tokens: tokens,
            depth_per_px_m: [self.depth_per_px(self.near_m), self.depth_per_px(self.far_m)],
            overlap,
            warnings,
        }
    }
}

/// The centre of the paper's band, the baseline recommended when none is given.
pub fn recommended_baseline(distance_m: f64) -> f64 {
    (PAPER_BAND[0] + PAPER_BAND[1]) / 2.0 * distance_m
}

/// Token stride in image pixels of a stereo encoder config.
fn token_stride(config: &EncoderConfig) -> anyhow::Result<usize> {
    match config {
        EncoderConfig::Stereo(c) => Ok(c.token_level.stride()),
        _ => anyhow::bail!("the planner needs a stereo policy's encoder (this one is not `stereo`)"),
    }
}

fn rig_from_args(args: &RigArgs) -> anyhow::Result<(Rig, bool)> {
    anyhow::ensure!(
        args.distance_m > 0.0
            && args.workspace_depth_m >= 0.0
            && args.workspace_depth_m < 2.0 * args.distance_m,
        "--distance-m must be positive and --workspace-depth-m under twice it (the near plane in front of the camera)"
    );
    let (mut baseline, mut fx, mut width) = (args.baseline_m, None, args.image_size[1]);
    if let Some(dir) = &args.dataset {
        let meta = sp_data::lerobot::LeRobotMetadata::read(dir)?;
        let camera = meta
            .spec
            .cameras
            .iter()
            .filter_map(|c| c.calibration.as_ref().map(|cal| (c, cal)))
            .find(|(_, cal)| args.view.as_ref().is_none_or(|v| &cal.view == v))
            .with_context(|| {
                format!(
                    "{}: no calibrated stereo camera{} (info.stereo of a `<view>_left` feature)",
                    dir.display(),
                    args.view
                        .as_ref()
                        .map(|v| format!(" of view `{v}`"))
                        .unwrap_or_default()
                )
            })?;
        baseline = baseline.or(Some(camera.1.baseline_m));
        fx = Some(camera.1.intrinsics[0]);
        width = camera.0.size[1];
    }
    let height = args.image_size[0];
    let fx = fx
        .or(args.fx)
        .unwrap_or_else(|| height as f64 / 2.0 / (args.fovy_deg.to_radians() / 2.0).tan());
    let token_stride = match &args.checkpoint {
        Some(dir) => token_stride(&DiffusionPolicy::saved_config(dir)?.encoder)?,
        None => token_stride(
            &args
                .preset
                .encoder(EncoderVariant::Stereo, ImageConfig::new(1, [height, width])),
        )?,
    };
    let given = baseline.is_some();
    let half = args.workspace_depth_m / 2.0;
    let rig = Rig {
        distance_m: args.distance_m,
        near_m: args.distance_m - half,
        far_m: args.distance_m + half,
        baseline_m: baseline.unwrap_or_else(|| recommended_baseline(args.distance_m)),
        fx,
        width,
        token_stride,
    };
    anyhow::ensure!(
        rig.baseline_m > 0.0 && rig.fx > 0.0,
        "baseline and focal length must be positive"
    );
    Ok((rig, given))
}

pub fn run(args: RigArgs) -> anyhow::Result<()> {
    let (rig, given) = rig_from_args(&args)?;
    let plan = rig.plan();
    if args.json {
        let value = serde_json::json!({"baseline_given": given, "plan": plan, "paper_band": PAPER_BAND});
        println!("{}", serde_json::to_string_pretty(&value)?);
        return Ok(());
    }
    let source = if given {
        "given"
    } else {
        "recommended: the centre of the paper's band"
    };
    println!(
        "rig: baseline {:.3} m ({source}), {:.2} m to the workspace (depth {:.2}-{:.2} m), f {:.1} px, {} px wide, encoder tokens of {} px",
        rig.baseline_m, rig.distance_m, rig.near_m, rig.far_m, rig.fx, rig.width, rig.token_stride
    );
    println!(
        "r = baseline / distance = {:.3} ({} the paper's band [{}, {}])",
        plan.r,
        if plan.in_paper_band { "inside" } else { "outside" },
        PAPER_BAND[0],
        PAPER_BAND[1]
    );
    let [near, centre, far] = plan.disparity_px;
    println!("disparity: {near:.2} px near, {centre:.2} px centre, {far:.2} px far");
    println!(
        "over the workspace: {:.2} px of disparity = {:.2} encoder tokens",
        plan.disparity_range_px, plan.disparity_range_tokens
    );
    println!(
        "depth per pixel of disparity: {:.1} mm near, {:.1} mm far",
        plan.depth_per_px_m[0] * 1e3,
        plan.depth_per_px_m[1] * 1e3
    );
    println!(
        "left/right overlap: {:.0}% near, {:.0}% far",
        plan.overlap[0] * 100.0,
        plan.overlap[1] * 100.0
    );
    for warning in &plan.warnings {
        println!("warning: {warning}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig(baseline_m: f64) -> Rig {
        Rig {
            distance_m: 1.0,
            near_m: 0.8,
            far_m: 1.2,
            baseline_m,
            fx: 100.0,
            width: 200,
            token_stride: 4,
        }
    }

    /// By hand: f B = 10 px m; at 0.8 m d = 12.5 px, at 1.2 m 8.333 px: a range of 4.1667 px,
    /// 1.0417 tokens of 4 px; Z^2 / (f B) = 0.064 and 0.144 m per px; overlap 1 - 12.5 / 200.
    #[test]
    fn hand_computed_rig() {
        let plan = rig(0.1).plan();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert!(close(plan.r, 0.1) && plan.in_paper_band);
        assert!(close(plan.disparity_px[0], 12.5) && close(plan.disparity_px[1], 10.0));
        assert!(close(plan.disparity_range_px, 12.5 - 10.0 / 1.2));
        assert!(close(plan.disparity_range_tokens, (12.5 - 10.0 / 1.2) / 4.0));
        assert!(close(plan.depth_per_px_m[0], 0.064) && close(plan.depth_per_px_m[1], 0.144));
        assert!(close(plan.overlap[0], 0.9375));
        assert!(plan.warnings.is_empty(), "{:?}", plan.warnings);
    }

    #[test]
    fn a_short_baseline_is_warned_of_twice_and_a_long_one_for_overlap() {
        let short = rig(0.02).plan();
        assert_eq!(short.warnings.len(), 2, "{:?}", short.warnings);
        assert!(short.warnings[0].contains("outside the paper's band"));
        assert!(short.warnings[1].contains("within one token"));
        let long = Rig {
            fx: 800.0,
            ..rig(0.25)
        }
        .plan();
        assert!(
            long.warnings
                .iter()
                .any(|w| w.contains("overlap") || w.contains("also in the right"))
        );
        assert!((recommended_baseline(0.8) - 0.088).abs() < 1e-12);
    }

    /// The planner's disparity is what the simulator's external rig renders: the workspace
    /// centre projected into its left and right cameras lands f B / Z pixels apart.
    #[test]
    fn disparity_matches_the_simulators_rig() {
        let config = sp_sim::rig::RigConfig::default();
        let pair = sp_sim::rig::StereoPair::external(&config);
        let point = sp_sim::rig::WORKSPACE_CENTRE;
        let left = pair.left.project(&pair.intrinsics, point);
        let right = pair.right.project(&pair.intrinsics, point);
        let planned = Rig {
            distance_m: config.distance_m,
            near_m: config.distance_m,
            far_m: config.distance_m,
            baseline_m: config.baseline_m,
            fx: pair.intrinsics.fx,
            width: config.image_size[1],
            token_stride: 8,
        };
        let depth = left[2];
        assert!((planned.disparity(depth) - (left[0] - right[0])).abs() < 1e-9);
    }
}
