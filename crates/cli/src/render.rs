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
    // A labelled row per view: left, right, depth of the left camera.
    let mut rows = Vec::new();
    for (view, frame) in config.views().iter().zip(&obs.frames) {
        let (w, h) = (frame.left.width, frame.left.height);
        let depth = frame.depth.as_deref().context("the renderer returned no depth")?;
        let tiles: Vec<_> = [frame.left.clone(), frame.right.clone(), depth_image(depth, w, h)]
            .iter()
            .map(|t| upscale(t, args.zoom.max(1)))
            .collect();
        let label = format!("{view}: left | right | left depth (near bright, no return red)");
        rows.push((label, contact_sheet(&tiles, 3)));
    }
    crate::figure::labelled_rows(&rows)?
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
