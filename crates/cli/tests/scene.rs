//! The scene travels with the data: `collect` records it beside the dataset, `train` takes it
//! as its recipe's scene and leaves it beside the checkpoint, and `eval` renders it unless a flag
//! says otherwise (then it says so).
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

mod common;

use std::process::Command;

fn stereopolicy(args: &[&str], paths: &[&std::path::Path]) -> std::process::Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_stereopolicy"));
    command.args(args);
    for p in paths {
        command.arg(p);
    }
    command.output().unwrap()
}

fn ok(out: &std::process::Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{err}");
    err
}

#[test]
fn a_policy_is_evaluated_on_the_rig_its_data_was_recorded_with() {
    let dir = std::env::temp_dir().join(format!("sp-scene-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    ok(&stereopolicy(
        &["collect", "--episodes", "2", "--baseline-m", "0.06", "--out"],
        &[&data],
    ));
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("meta/stereopolicy_scene.json")).unwrap())
            .unwrap();
    assert_eq!(record["baseline_m"], 0.06);

    let run = dir.join("run");
    common::trained("rgb", &data, &run);
    let recipe = std::fs::read_to_string(run.join("recipe.toml")).unwrap();
    assert!(recipe.contains("baseline_m = 0.06"), "{recipe}");
    let kept: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("checkpoint/scene.json")).unwrap()).unwrap();
    assert_eq!(kept, record);

    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--episodes", "1"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out"]);
        stereopolicy(
            &args,
            &[
                &dir.join("eval"),
                std::path::Path::new("--checkpoint"),
                &run.join("checkpoint"),
            ],
        )
    };
    let err = ok(&eval(&[]));
    assert!(!err.contains("another scene"), "{err}");
    let err = ok(&eval(&["--baseline-m", "0.09"]));
    assert!(
        err.contains("another scene") && err.contains("0.06") && err.contains("0.09"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
