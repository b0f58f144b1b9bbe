//! The ALOHA tasks against gym-aloha 0.1.5's definitions: its initial poses for a seed (numpy's
//! generator, values printed by numpy 2.4.6 running gym-aloha's own `utils.py`:
//! `[sample_box_pose(s)[:3], concatenate(sample_insertion_pose(s))[[0,1,2,7,8,9]]]`), its
//! start pose, and its reward stages on states built for each stage.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use mujoco_rs::prelude::*;
use sp_sim::aloha::{AlohaEnv, AlohaTask, START_ARM_POSE, normalize_gripper_position};

const NUMPY: [(u32, [f64; 3], [f64; 6]); 4] = [
    (
        0,
        [0.10976270078546496, 0.5430378732744838, 0.05],
        [
            0.1548813503927325,
            0.5430378732744838,
            0.05,
            -0.1455116817003103,
            0.4847309598677809,
            0.05,
        ],
    ),
    (
        1,
        [0.08340440094051481, 0.5440648986884316, 0.05],
        [
            0.14170220047025742,
            0.5440648986884316,
            0.05,
            -0.16976674273681602,
            0.4293511781634226,
            0.05,
        ],
    ),
    (
        42,
        [0.0749080237694725, 0.5901428612819832, 0.05],
        [
            0.13745401188473627,
            0.5901428612819832,
            0.05,
            -0.14013415158029635,
            0.43120372808848734,
            0.05,
        ],
    ),
    (
        4294967295,
        [0.01952640579880276, 0.5824765690605244, 0.05],
        [
            0.10976320289940139,
            0.5824765690605244,
            0.05,
            -0.12199964018865322,
            0.40358793479734906,
            0.05,
        ],
    ),
];

#[test]
fn initial_objects_are_gym_alohas_for_the_seed_bit_for_bit() {
    for (seed, cube, insertion) in NUMPY {
        assert_eq!(
            AlohaTask::TransferCube.initial_objects(seed),
            vec![cube],
            "seed {seed}"
        );
        let objects = AlohaTask::Insertion.initial_objects(seed);
        assert_eq!(objects.concat(), insertion.to_vec(), "seed {seed}");
    }
}

/// The free joint of object `i` (after the 16 arm joints) moved to `position`; contacts recomputed.
fn place(env: &mut AlohaEnv, i: usize, position: [f64; 3]) {
    let at = 16 + 7 * i;
    env.data_mut().qpos_mut()[at..at + 3].copy_from_slice(&position);
    env.data_mut().forward();
}

fn geom_position(env: &AlohaEnv, name: &str) -> [f64; 3] {
    let id = env
        .data()
        .model()
        .name_to_id(MjtObjBase::mjOBJ_GEOM, name)
        .unwrap();
    env.data().geom_xpos()[id]
}

/// Between the two fingers of `arm`'s gripper (`left` or `right`).
fn between_fingers(env: &AlohaEnv, arm: &str) -> [f64; 3] {
    let a = geom_position(env, &format!("vx300s_{arm}/10_left_gripper_finger"));
    let b = geom_position(env, &format!("vx300s_{arm}/10_right_gripper_finger"));
    std::array::from_fn(|i| (a[i] + b[i]) / 2.0)
}

#[test]
fn episodes_start_at_gym_alohas_pose_and_hold_it() {
    for task in AlohaTask::ALL {
        let mut env = AlohaEnv::new(task, 7).unwrap();
        assert_eq!(env.physics_per_step(), 10, "2 ms physics under 50 Hz control");
        let q = env.qpos();
        let start_gripper = normalize_gripper_position(START_ARM_POSE[6]) as f32;
        for arm in 0..2 {
            let start: Vec<f32> = START_ARM_POSE[..6].iter().map(|&v| v as f32).collect();
            assert_eq!(q[7 * arm..7 * arm + 6], start[..]);
            assert_eq!(q[7 * arm + 6], start_gripper);
        }
        assert_eq!(env.reward(), 0, "{}", task.name());
        // Holding the start pose for a second keeps the arms there; the objects settle on the table.
        let hold: Vec<f32> = q.to_vec();
        for _ in 0..50 {
            let step = env.step(&hold).unwrap();
            assert!(!step.done);
        }
        let after = env.qpos();
        let drift = after
            .iter()
            .zip(&q)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(
            drift < 0.05,
            "{}: the arms drifted {drift} rad from the held pose",
            task.name()
        );
        assert_eq!(env.reward(), 0, "{}: nothing grasped yet", task.name());
    }
}

#[test]
fn transfer_cube_stages_follow_which_finger_holds_the_cube_and_whether_it_is_lifted() {
    let mut env = AlohaEnv::new(AlohaTask::TransferCube, 0).unwrap();
    assert_eq!(env.reward(), 0);
    let right = between_fingers(&env, "right");
    place(&mut env, 0, right);
    assert_eq!(env.reward(), 2, "in the right gripper, off the table: lifted");
    let left = between_fingers(&env, "left");
    place(&mut env, 0, left);
    assert_eq!(env.reward(), 4, "in the left gripper, off the table: transferred");
    // On the table again, touching nothing else.
    place(&mut env, 0, [0.1, 0.5, 0.02]);
    assert_eq!(env.reward(), 0);
}

#[test]
fn insertion_succeeds_when_the_peg_touches_the_pin() {
    let mut env = AlohaEnv::new(AlohaTask::Insertion, 0).unwrap();
    assert_eq!(env.reward(), 0);
    let pin = geom_position(&env, "pin");
    place(&mut env, 0, pin);
    assert_eq!(env.reward(), 4);
}

#[test]
fn a_malformed_action_is_refused_by_name() {
    let mut env = AlohaEnv::new(AlohaTask::TransferCube, 0).unwrap();
    let err = env.step(&[0.0; 10]).unwrap_err().to_string();
    assert!(err.contains("10 numbers") && err.contains("14"), "{err}");
    let mut action = env.qpos();
    action[8] = f32::NAN;
    let err = env.step(&action).unwrap_err().to_string();
    assert!(err.contains("action[8]"), "{err}");
}

/// Each pair is rectified (its two cameras in one orientation, `baseline` apart along their x
/// axis) and, at the start pose, centred on gym-aloha's camera of its name in that camera's
/// orientation: `top` (8 cm) and each wrist camera (3 cm). A point on the table shows the
/// disparity f b / z between the two images.
#[test]
fn the_stereo_pairs_are_rectified_around_gym_alohas_cameras() {
    use sp_sim::aloha::cameras::{TOP_STEREO_BASELINE_M, WRIST_STEREO_BASELINE_M, WRIST_STEREO_VIEWS};
    let mut env = AlohaEnv::new(AlohaTask::TransferCube, 0).unwrap();
    let pairs = std::iter::once(("top", TOP_STEREO_BASELINE_M))
        .chain(WRIST_STEREO_VIEWS.map(|view| (view, WRIST_STEREO_BASELINE_M)));
    for (view, baseline) in pairs {
        let (data, model) = (env.data(), env.data().model());
        let cam = |name: &str| model.name_to_id(MjtObjBase::mjOBJ_CAMERA, name).unwrap();
        let (centre, left, right) = (
            cam(view),
            cam(&format!("{view}_left")),
            cam(&format!("{view}_right")),
        );
        assert_rectified(data, left, right, baseline);
        for i in 0..9 {
            assert!(
                (data.cam_xmat()[left][i] - data.cam_xmat()[centre][i]).abs() < 1e-9,
                "{view}"
            );
        }
        for i in 0..3 {
            let middle = (data.cam_xpos()[left][i] + data.cam_xpos()[right][i]) / 2.0;
            assert!((middle - data.cam_xpos()[centre][i]).abs() < 1e-9, "{view}");
        }
    }
    // The wrist pairs are screwed to the grippers: rotated with the wrist, still rectified.
    let rotate = 5; // left_wrist_rotate in qpos
    env.data_mut().qpos_mut()[rotate] += 0.7;
    env.data_mut().forward();
    let (data, model) = (env.data(), env.data().model());
    let cam = |name: &str| model.name_to_id(MjtObjBase::mjOBJ_CAMERA, name).unwrap();
    let (left, right) = (cam("left_wrist_left"), cam("left_wrist_right"));
    assert_rectified(data, left, right, WRIST_STEREO_BASELINE_M);
    let moved = (0..9).map(|i| (data.cam_xmat()[left][i] - data.cam_xmat()[cam("left_wrist")][i]).abs());
    assert!(moved.fold(0.0, f64::max) > 0.1, "the pair turned with the wrist");
}

/// `left` and `right` share one orientation and sit `baseline` apart along its x axis.
fn assert_rectified(data: &sp_sim::Data, left: usize, right: usize, baseline: f64) {
    for i in 0..9 {
        assert!((data.cam_xmat()[left][i] - data.cam_xmat()[right][i]).abs() < 1e-9);
    }
    let rotation = data.cam_xmat()[left];
    let x_axis = [rotation[0], rotation[3], rotation[6]];
    for i in 0..3 {
        let offset = data.cam_xpos()[right][i] - data.cam_xpos()[left][i];
        assert!(
            (offset - baseline * x_axis[i]).abs() < 1e-9,
            "offset {offset} along axis {i}"
        );
    }
}

/// The pair renders (EGL), and the two images differ by the horizontal shift of stereo.
#[test]
fn the_top_stereo_pair_renders() {
    let mut env = AlohaEnv::new(AlohaTask::Insertion, 3).unwrap();
    let mut cameras = sp_sim::render::Cameras::new(env.data().model(), &["top"], [240, 320], false).unwrap();
    if !cameras.can_render() {
        assert!(
            std::env::var_os("STEREOPOLICY_SKIP_WITHOUT_EGL").is_some(),
            "no EGL renderer"
        );
        return;
    }
    let frames = cameras.render(env.data_mut()).unwrap();
    let (l, r) = (&frames[0].left, &frames[0].right);
    assert_eq!((l.height, l.width), (240, 320));
    assert_ne!(l.rgb, r.rgb, "the two cameras see different images");
    let mean =
        |img: &sp_sim::Image| img.rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / img.rgb.len() as f64;
    assert!(mean(l) > 10.0, "the table scene is lit");
    // To look at it: STEREOPOLICY_ALOHA_PNG=pair.png cargo test -p sp-sim --test aloha renders
    if let Some(path) = std::env::var_os("STEREOPOLICY_ALOHA_PNG") {
        sp_sim::sheet::contact_sheet(&[l.clone(), r.clone()], 2)
            .write_png(std::path::Path::new(&path))
            .unwrap();
    }
}

/// The scripted experts over 10 seeds (deterministic physics, so the counts are exact): ACT's
/// waypoints through inverse kinematics on the joint model (the insertion's closing phase
/// servoed) reach the last stage on all of seeds 0-49 for both tasks and on 50 / 48 of seeds
/// 200-249 (insertion / transfer-cube; the gains and the grasp depth were chosen on seeds
/// 100-139). The floors leave room for one miss; a regression shows as fewer.
#[test]
fn scripted_experts_reach_their_floors() {
    for task in AlohaTask::ALL {
        let mut env = AlohaEnv::new(task, 0).unwrap();
        let mut rewards = Vec::new();
        for seed in 0..10 {
            let episode = sp_sim::aloha::expert::scripted_episode(&mut env, seed).unwrap();
            assert_eq!(episode.actions.len(), sp_sim::aloha::expert::EPISODE_STEPS);
            rewards.push(episode.max_reward);
        }
        eprintln!("{}: max reward per seed {rewards:?}", task.name());
        let successes = rewards.iter().filter(|&&r| r == 4).count();
        assert!(successes >= 9, "{}: successes {rewards:?}", task.name());
    }
}

/// A scripted episode's actions, replayed open loop from the same seed, do the same: the
/// expert acts in the joint-controlled model itself, so a recorded demonstration is what
/// happened.
#[test]
fn a_scripted_episode_replays_to_the_same_end() {
    let mut env = AlohaEnv::new(AlohaTask::Insertion, 0).unwrap();
    let episode = sp_sim::aloha::expert::scripted_episode(&mut env, 3).unwrap();
    let end = env.data().qpos().to_vec();
    env.reset(3);
    let mut max_reward = 0;
    for action in &episode.actions {
        max_reward = max_reward.max(env.step(action).unwrap().reward);
    }
    assert_eq!(max_reward, episode.max_reward);
    assert_eq!(env.data().qpos(), end.as_slice());
}

/// The arms' inverse kinematics brings each gripper link to where a known joint configuration
/// has it (forearm and wrist rolls at zero, where the solver leans when the pose leaves them free).
#[test]
fn inverse_kinematics_reaches_a_pose_of_the_arm() {
    use sp_sim::aloha::ik::ArmIk;
    use sp_sim::aloha::pose::Pose;
    let env = AlohaEnv::new(AlohaTask::TransferCube, 0).unwrap();
    let model = std::sync::Arc::new(env.data().model().clone());
    let mut data = MjData::new(model.clone());
    let goal = [[0.3, -0.5, 0.8, 0.0, 0.7, 0.0], [-0.2, -0.3, 0.6, 0.0, 0.9, 0.0]];
    let qpos = data.qpos_mut();
    qpos[..16].copy_from_slice(&START_ARM_POSE);
    for arm in 0..2 {
        qpos[8 * arm..8 * arm + 6].copy_from_slice(&goal[arm]);
    }
    data.forward();
    let gripper = |data: &MjData<_>, arm: usize| {
        let side = ["left", "right"][arm];
        let id = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, &format!("vx300s_{side}/gripper_link"))
            .unwrap();
        Pose {
            xyz: data.xpos()[id],
            quat: data.xquat()[id],
        }
    };
    let targets = [gripper(&data, 0), gripper(&data, 1)];
    let mut ik = ArmIk::new(&model).unwrap();
    let start: Vec<f64> = env.data().qpos().to_vec();
    let mut joints = [0, 1].map(|arm| ik.joints(arm, &start));
    for _ in 0..20 {
        joints = ik.solve(&start, targets, joints);
    }
    let qpos = data.qpos_mut();
    for arm in 0..2 {
        qpos[8 * arm..8 * arm + 6].copy_from_slice(&joints[arm]);
    }
    data.forward();
    for arm in 0..2 {
        let reached = gripper(&data, arm);
        let dx: f64 = (0..3)
            .map(|i| (reached.xyz[i] - targets[arm].xyz[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let turn = sp_sim::vec3::norm(targets[arm].rotation_from(reached)).to_degrees();
        assert!(dx < 1e-3 && turn < 0.1, "arm {arm}: {dx} m, {turn} degrees off");
    }
}

/// The pair's left depth, back-projected through the calibration an ALOHA dataset stores and
/// cropped to the ALOHA workspace, puts the red peg's pixels on the peg: the point-cloud and
/// RGB-D baselines see the scene where it is.
#[test]
fn the_depth_cloud_of_an_aloha_frame_lands_on_the_peg() {
    use sp_data::point_cloud::{DepthView, fused_cloud};
    use sp_sim::aloha::cameras::AlohaCameras;
    use sp_sim::depth_sensor::DepthModel;
    // the 2 cm peg is a few pixels wide at this size
    let size = [240, 320];
    let mut env = AlohaEnv::new(AlohaTask::Insertion, 3).unwrap();
    let spec = sp_sim::aloha::record::dataset_spec(&env, size, false, true).unwrap();
    assert_eq!(spec.depth_cameras[0].key, "observation.depth.top_left");
    let camera = spec.depth_cameras[0]
        .calibration
        .as_ref()
        .unwrap()
        .pinhole()
        .unwrap();
    let mut cameras = match AlohaCameras::new(env.data().model(), size, false, Some(DepthModel::Perfect)) {
        Ok(cameras) => cameras,
        Err(sp_sim::SimError::NoRenderer) => {
            assert!(
                std::env::var_os("STEREOPOLICY_SKIP_WITHOUT_EGL").is_some(),
                "no EGL renderer"
            );
            return;
        }
        Err(e) => panic!("{e}"),
    };
    let pair = cameras.pairs(env.data_mut()).unwrap().swap_remove(0);
    let depth = pair.depth.unwrap();
    let rgb: Vec<[f32; 3]> = pair
        .left
        .rgb
        .chunks(3)
        .map(|p| [p[0], p[1], p[2]].map(|c| f32::from(c) / 255.0))
        .collect();
    let view = DepthView {
        depth: &depth,
        rgb: Some(&rgb),
        width: size[1],
        camera,
    };
    let cloud = fused_cloud(&[view], &sp_sim::aloha::WORKSPACE, usize::MAX);
    // the arms and the objects (the table top, at z = 0, is cropped away)
    assert!(cloud.len() > 1000, "{} points in the workspace", cloud.len());
    let model = env.data().model();
    let peg = model.name_to_id(MjtObjBase::mjOBJ_BODY, "peg").unwrap();
    let centre = env.data().xpos()[peg];
    let red: Vec<[f64; 3]> = cloud
        .iter()
        .filter(|p| p.rgb[0] > 0.3 && p.rgb[0] > 2.0 * p.rgb[1] && p.rgb[0] > 2.0 * p.rgb[2])
        .map(|p| p.xyz)
        .collect();
    assert!(red.len() >= 10, "{} red points", red.len());
    // the peg is a 12 x 2 x 2 cm box along x; its visible faces, give or take half a pixel
    let half = [0.06, 0.01, 0.01];
    let on_peg = red
        .iter()
        .filter(|p| (0..3).all(|i| (p[i] - centre[i]).abs() <= half[i] + 0.005))
        .count();
    assert!(
        on_peg as f64 >= 0.95 * red.len() as f64,
        "{on_peg} of {} red points on the peg at {centre:?}",
        red.len()
    );
}
