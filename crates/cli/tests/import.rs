//! `stereopolicy import` turns a LeRobot DiffusionPolicy folder into a checkpoint that loads,
//! says how to serve it, and refuses what is not one by name.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::prelude::*;
use sp_policy::DiffusionPolicy;

/// The LeRobot fixture `lerobot-default` (crates/import) with its weights written back.
fn lerobot_folder(dir: &Path) -> PathBuf {
    let fixture = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../import/tests/fixtures/lerobot-default");
    let folder = dir.join("pretrained_model");
    std::fs::create_dir_all(&folder).unwrap();
    for entry in std::fs::read_dir(&fixture).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, folder.join(path.file_name().unwrap())).unwrap();
    }
    sp_testing::write_hashed_state_dict(
        &folder.join("model.safetensors"),
        &sp_testing::metadata_json(fixture.join("expected.safetensors"), "weights"),
    );
    folder
}

fn import(from: &Path, out: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args([
            "import",
            "--from",
            from.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap()
}

#[test]
fn a_lerobot_policy_imports_into_a_checkpoint_that_loads() {
    let dir = std::env::temp_dir().join(format!("sp-cli-import-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    lerobot_folder(&dir);
    let out = dir.join("imported");
    // A LeRobot training checkpoint folder holds `pretrained_model/`: either is accepted.
    let run = import(&dir, &out);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(
        stdout
            .contains("requests send observation.images.top, observation.images.wrist and observation.state"),
        "{stdout}"
    );
    assert!(stdout.contains("sampler: ddpm-100"), "{stdout}");
    let provenance: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("imported.json")).unwrap()).unwrap();
    assert_eq!(provenance["format"], "lerobot-diffusion");
    assert_eq!(provenance["state_key"], "observation.state");
    let policy = DiffusionPolicy::load(&out, &Device::flex()).unwrap();
    assert_eq!(policy.config().encoder.images().unwrap().views, 2);

    // Output folders whose replacement would lose something are refused, the source kept: the
    // source's own folder, one above it, and one reached through `..`.
    let through_dots = dir.join("not-yet/../pretrained_model");
    for bad in [dir.clone(), dir.join("pretrained_model"), through_dots] {
        let run = import(&dir, &bad);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(
            !run.status.success() && stderr.contains("would replace it"),
            "{}: {stderr}",
            bad.display()
        );
        assert!(dir.join("pretrained_model/config.json").exists());
    }
    // Importing again over our own checkpoint is fine.
    assert!(import(&dir, &out).status.success());

    // Serving it with its cameras swapped is refused before anything binds.
    let run = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args(["serve", "--checkpoint", out.to_str().unwrap(), "--port", "0"])
        .args(["--cameras", "observation.images.wrist,observation.images.top"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success()
            && stderr.contains("in its order: observation.images.top,observation.images.wrist"),
        "{stderr}"
    );

    // Not a LeRobot policy folder: named.
    let run = import(&dir.join("nothing-here"), &dir.join("x"));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success() && stderr.contains("config.json"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The Diffusion Policy fixture `dp-lift` (crates/import) as tools/export_diffusion_policy.py
/// writes it.
fn diffusion_policy_export(dir: &Path) -> PathBuf {
    let fixture = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../import/tests/fixtures/dp-lift");
    let folder = dir.join("dp-export");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::copy(fixture.join("config.json"), folder.join("config.json")).unwrap();
    sp_testing::write_hashed_export(
        &folder.join("model.safetensors"),
        fixture.join("expected.safetensors"),
        fixture.join("rest.safetensors"),
    );
    folder
}

#[test]
fn a_diffusion_policy_checkpoint_imports_and_says_what_requests_send() {
    let dir = std::env::temp_dir().join(format!("sp-cli-import-dp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let export = diffusion_policy_export(&dir);
    let out = dir.join("imported");
    let run = import(&export, &out);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("imported Diffusion Policy"), "{stdout}");
    assert!(
        stdout.contains(
            "requests send agentview_image, robot0_eye_in_hand_image and observation.state (= robot0_eef_pos + robot0_eef_quat + robot0_gripper_qpos, concatenated)"
        ),
        "{stdout}"
    );
    assert!(stdout.contains("sampler: ddpm-100"), "{stdout}");
    let provenance: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("imported.json")).unwrap()).unwrap();
    assert_eq!(provenance["format"], "diffusion-policy");
    let policy = DiffusionPolicy::load(&out, &Device::flex()).unwrap();
    assert_eq!(policy.config().state_dim, 9);
    assert_eq!(policy.config().encoder.images().unwrap().crop_size, [76, 76]);
    std::fs::remove_dir_all(&dir).unwrap();
}
