//! `stereopolicy view DATASET`: a rerun recording (`.rrd`) of each episode of a dataset we read
//! (LeRobot v2.1 / v3.0, PNG or video, robomimic HDF5), as LeRobot's dataset visualiser writes
//! them: `<out>/episode_<i>.rrd`, opened with the rerun viewer 0.36.x (`rerun FILE`). The layout
//! is [`crate::rrd`]'s. Evaluations are recorded by `eval --rrd DIR`. Builds without the `rerun`
//! feature say how to get it.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct ViewArgs {
    /// The dataset: a LeRobot folder (v2.1 or v3.0) or a robomimic HDF5 file.
    pub dataset: PathBuf,
    /// Names a stereo pair, as `train --stereo` (one flag per view).
    #[arg(long)]
    pub stereo: Vec<String>,
    /// The episodes to record, by index [default: all].
    #[arg(long, value_delimiter = ',')]
    pub episodes: Vec<usize>,
    /// The folder of recordings [default: <dataset>-rrd beside the dataset].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[cfg(feature = "rerun")]
pub fn run(args: ViewArgs) -> anyhow::Result<()> {
    use sp_data::{Dataset, StereoMapping};
    let mapping = StereoMapping::from_flags(&args.stereo).map_err(anyhow::Error::msg)?;
    let dataset = Dataset::open_mapped(&args.dataset, &mapping)?;
    let n = dataset.episodes.len();
    let chosen: Vec<usize> = if args.episodes.is_empty() {
        (0..n).collect()
    } else {
        args.episodes.clone()
    };
    if let Some(&bad) = chosen.iter().find(|&&i| i >= n) {
        anyhow::bail!(
            "{}: --episodes {bad}: the dataset has {n} episodes (0..{n})",
            args.dataset.display()
        );
    }
    let name = args
        .dataset
        .file_stem()
        .map_or_else(|| "dataset".into(), |n| n.to_string_lossy().into_owned());
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.dataset.with_file_name(format!("{name}-rrd")));
    std::fs::create_dir_all(&out)?;
    let bar = crate::progress::progress_bar(chosen.len() as u64, "view");
    for &i in &chosen {
        let path = out.join(format!("episode_{i:06}.rrd"));
        crate::rrd::write_episode(
            &path,
            &format!("{name}_episode_{i}"),
            &dataset.spec,
            &dataset.episodes[i],
        )?;
        bar.inc(1);
    }
    bar.finish();
    println!(
        "{}: {} recordings of {} ({}, cameras {}); open one with the rerun viewer 0.36: rerun {}",
        out.display(),
        chosen.len(),
        dataset.root.display(),
        dataset.format,
        dataset
            .spec
            .cameras
            .iter()
            .map(|c| c.key.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        out.join(format!("episode_{:06}.rrd", chosen.first().copied().unwrap_or(0)))
            .display()
    );
    Ok(())
}

#[cfg(not(feature = "rerun"))]
pub fn run(_: ViewArgs) -> anyhow::Result<()> {
    anyhow::bail!(NO_RERUN)
}

/// What a build without rerun says.
#[cfg(not(feature = "rerun"))]
pub const NO_RERUN: &str = "this stereopolicy was built without rerun recordings: build it with `cargo build --release --features rerun` (about 190 more crates; tools/install.sh passes FEATURES=rerun)";
