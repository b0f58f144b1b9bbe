//! `stereopolicy convert`: any dataset we read (LeRobot v2.1 or v3.0, robomimic HDF5, its
//! stereo pairs named by `--stereo`) written as a LeRobot v3.0 dataset in our key convention,
//! atomically. Video is decoded and, with `--video`, encoded again (a second lossy pass; PNG
//! keeps the decoded pixels exactly).

use std::path::PathBuf;

use sp_data::{Dataset, ImageStorage, LeRobotWriter, StereoMapping};

#[derive(clap::Args, Debug)]
pub struct ConvertArgs {
    /// The dataset to read: a LeRobot folder (v2.1 or v3.0) or a robomimic HDF5 file.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Names a stereo pair, as `train --stereo` (one flag per view).
    #[arg(long)]
    pub stereo: Vec<String>,
    /// The LeRobot v3.0 folder to create (must not exist).
    #[arg(long)]
    pub out: PathBuf,
    /// Store the camera images as AV1 video (LeRobot's default) instead of PNG.
    #[arg(long)]
    pub video: bool,
}

pub fn run(args: ConvertArgs) -> anyhow::Result<()> {
    let mapping = StereoMapping::from_flags(&args.stereo).map_err(anyhow::Error::msg)?;
    let started = std::time::Instant::now();
    let dataset = Dataset::open_mapped(&args.dataset, &mapping)?;
    let spec = dataset
        .spec
        .clone()
        .with_image_storage(ImageStorage::video_if(args.video));
    let mut writer = LeRobotWriter::create(&args.out, spec)?;
    let bar = crate::progress::progress_bar(dataset.episodes.len() as u64, "convert");
    for episode in &dataset.episodes {
        writer.add_episode(episode)?;
        bar.inc(1);
    }
    bar.finish();
    let path = writer.finish()?;
    let frames: usize = dataset.episodes.iter().map(|e| e.frames.len()).sum();
    println!(
        "{}: {} episodes, {frames} frames from {} ({}), views {:?}, {:.1} s",
        path.display(),
        dataset.episodes.len(),
        dataset.root.display(),
        dataset.format,
        dataset.stereo_views(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
