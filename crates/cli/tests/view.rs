//! `stereopolicy view` writes one rerun recording per episode that rerun's own decoder reads
//! back with both images of the pair, the depth, the state and the action at every frame;
//! `eval --rrd` records rollouts with the chunks the policy returned. Without the `rerun`
//! feature both say how to build it.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

mod common;

use std::process::Command;

fn stereopolicy(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args(args)
        .output()
        .unwrap()
}

#[cfg(feature = "rerun")]
mod with_rerun {
    use std::collections::BTreeMap;
    use std::path::Path;

    use super::*;

    /// Rows per entity path of the recording at `path`, read with rerun's decoder.
    fn rows_per_entity(path: &Path) -> BTreeMap<String, usize> {
        use rerun::external::re_log_encoding::DecoderApp;
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        let mut rows = BTreeMap::new();
        for msg in DecoderApp::decode_eager(file).unwrap() {
            if let rerun::log::LogMsg::ArrowMsg(_, arrow) = msg.unwrap() {
                let chunk = rerun::log::Chunk::from_arrow_msg(&arrow).unwrap();
                if chunk.is_static() {
                    continue;
                }
                *rows.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
            }
        }
        rows
    }

    #[test]
    fn every_frame_of_every_episode_is_in_its_recording() {
        let dir = common::collected("view", 2);
        let data = dir.join("data");
        let out = dir.join("rrd");
        let run = stereopolicy(&["view", data.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let dataset = sp_data::Dataset::open(&data).unwrap();
        for (i, episode) in dataset.episodes.iter().enumerate() {
            let rows = rows_per_entity(&out.join(format!("episode_{i:06}.rrd")));
            let frames = episode.frames.len();
            for camera in &dataset.spec.cameras {
                assert_eq!(
                    rows.get(&format!("/{}", camera.key)),
                    Some(&frames),
                    "{}: {rows:?}",
                    camera.key
                );
            }
            assert_eq!(rows.get("/state"), Some(&frames), "{rows:?}");
            assert_eq!(rows.get("/action"), Some(&frames), "{rows:?}");
        }
        // An episode the dataset does not have is named.
        let run = stereopolicy(&[
            "view",
            data.to_str().unwrap(),
            "--episodes",
            "7",
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(
            !run.status.success() && err.contains("--episodes 7") && err.contains("2 episodes"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_evaluation_records_its_rollouts_and_their_chunks() {
        let dir = common::collected("view-eval", 2);
        let run_dir = dir.join("run");
        common::trained("rgb", &dir.join("data"), &run_dir);
        let rrd = dir.join("eval-rrd");
        let eval = stereopolicy(&[
            "eval",
            "--episodes",
            "1",
            "--scheduler",
            "ddim-2",
            "--checkpoint",
            run_dir.join("checkpoint").to_str().unwrap(),
            "--out",
            dir.join("eval").to_str().unwrap(),
            "--rrd",
            rrd.to_str().unwrap(),
        ]);
        assert!(eval.status.success(), "{}", String::from_utf8_lossy(&eval.stderr));
        let results: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("eval/results.json")).unwrap()).unwrap();
        let episode = &results["episodes"][0];
        let steps = episode["steps"].as_u64().unwrap() as usize;
        let rows = rows_per_entity(&rrd.join(format!("seed_{}.rrd", episode["seed"])));
        assert_eq!(
            rows.get("/observation.images.left"),
            Some(&(steps + 1)),
            "{rows:?}"
        );
        assert_eq!(rows.get("/state"), Some(&(steps + 1)), "{rows:?}");
        assert_eq!(rows.get("/action"), Some(&steps), "{rows:?}");
        // One chunk per policy call: the executed actions of each are its path of targets.
        let chunks = rows.get("/policy/chunk").copied().unwrap_or(0);
        assert!(
            chunks >= 1 && chunks <= steps,
            "{chunks} chunks over {steps} steps: {rows:?}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[cfg(not(feature = "rerun"))]
#[test]
fn without_rerun_view_says_how_to_build_it() {
    let run = stereopolicy(&["view", "anything"]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("--features rerun"), "{err}");
}
