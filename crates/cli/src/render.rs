//! `stereopolicy render`: one look at a scene and its rig, as a PNG contact sheet.

use std::path::PathBuf;

use anyhow::Context;
use sp_sim::sheet::{contact_sheet, depth_image, upscale};
use sp_sim::{Env, EnvConfig};

use crate::args::SceneArgs;

#[derive(clap::Args, Debug)]
pub struct RenderArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output PNG.
    #[arg(long, default_value = "scene.png")]
    pub out: PathBuf,
    /// Integer upscaling of each tile.
    #[arg(long, default_value_t = 4)]
    pub zoom: usize,
}

pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    let config = EnvConfig {
        depth: true,
        ..args.scene.env_config()
    };
    let mut env = Env::new(&config, args.seed)?;
    let obs = env.observe()?;
    // Row per view: left, right, depth of the left camera.
    let mut tiles = Vec::new();
    for frame in &obs.frames {
        let (w, h) = (frame.left.width, frame.left.height);
        tiles.push(frame.left.clone());
        tiles.push(frame.right.clone());
        let depth = frame.depth.as_deref().context("the renderer returned no depth")?;
        tiles.push(depth_image(depth, w, h));
    }
    let tiles: Vec<_> = tiles.iter().map(|t| upscale(t, args.zoom.max(1))).collect();
    let sheet = contact_sheet(&tiles, 3);
    sheet
        .write_png(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let rig = env.rig();
    println!(
        "{}: task {}, seed {}, views {:?} (rows: left | right | left depth), baseline {} m, fx {:.1} px",
        args.out.display(),
        args.scene.task.name(),
        args.seed,
        config.views(),
        rig.baseline_m,
        rig.intrinsics.fx
    );
    Ok(())
}
