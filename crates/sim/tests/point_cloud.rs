//! Depth back-projected to the world lands on the geometry that was rendered: pixels of the
//! `reach` target seen by the external camera lie on the sphere's surface; the wrist camera's
//! pose read from the simulation is the gripper's pose composed with the wrist rig; the fused
//! cloud stays in the workspace.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use mujoco_rs::prelude::MjtObjBase;
use sp_data::point_cloud::{Bounds, DepthView, fused_cloud};
use sp_sim::point_cloud::camera_pose;
use sp_sim::render::ray_depth_and_segmentation;
use sp_sim::tasks::body_position;
use sp_sim::vec3::{norm, sub};
use sp_sim::{Env, EnvConfig, TaskKind};

/// Renderers of one test binary render one at a time (as in tests/tasks.rs).
static ONE_RENDERER: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn target_pixels_back_project_onto_the_target_sphere() {
    let _one = ONE_RENDERER.lock().unwrap_or_else(|p| p.into_inner());
    let mut config = EnvConfig::new(TaskKind::Reach);
    config.depth = true;
    config.wrist = true;
    let mut env = Env::new(&config, 3).unwrap();
    if !sp_sim::test_support::renders_or_skip(&env) {
        return;
    }
    let obs = env.observe().unwrap();
    let rig = *env.rig();
    let k = rig.intrinsics;
    let data = env.data_mut();
    let centre = body_position(data, "target");
    let geom = data.model().name_to_id(MjtObjBase::mjOBJ_GEOM, "target").unwrap() as i32;
    let radius = data.model().geom_size()[geom as usize][0];

    // The model's camera pose is the rig's.
    let front = camera_pose(data, "front_left").unwrap();
    for (a, b) in [
        (front.position, rig.left.position),
        (front.x_axis, rig.left.x_axis),
        (front.y_axis, rig.left.y_axis),
    ] {
        assert!(norm(sub(a, b)) < 1e-6, "camera pose {a:?} vs rig {b:?}");
    }

    let (_, segmentation) = ray_depth_and_segmentation(data, &rig);
    let depth = obs.frames[0].depth.as_ref().unwrap();
    let mut errors: Vec<f64> = segmentation
        .iter()
        .enumerate()
        .filter(|(_, g)| **g == geom)
        .map(|(i, _)| {
            let (u, v) = ((i % k.width) as f64 + 0.5, (i / k.width) as f64 + 0.5);
            let p = front.pinhole(&k).back_project(u, v, depth[i] as f64);
            (norm(sub(p, centre)) - radius).abs()
        })
        .collect();
    errors.sort_by(f64::total_cmp);
    assert!(errors.len() > 10, "the target covers {} pixels", errors.len());
    let median = errors[errors.len() / 2];
    eprintln!(
        "front: {} target pixels, distance to the sphere surface median {:.2} mm, p90 {:.2} mm",
        errors.len(),
        median * 1e3,
        errors[errors.len() * 9 / 10] * 1e3
    );
    assert!(median < 0.005, "median {median} m off the surface");

    // The wrist camera's pose from the simulation = the gripper's pose o the wrist rig's left
    // camera in the gripper frame.
    let wrist = camera_pose(data, "wrist_left").unwrap();
    let gripper = data
        .model()
        .name_to_id(MjtObjBase::mjOBJ_BODY, "gripper")
        .unwrap();
    let (t, m) = (data.xpos()[gripper], data.xmat()[gripper]);
    let rotate = |v: [f64; 3]| {
        [
            m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
            m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
            m[6] * v[0] + m[7] * v[1] + m[8] * v[2],
        ]
    };
    let local = sp_sim::scene::wrist_pair(k).left;
    let expected_position = sp_sim::vec3::add(t, rotate(local.position));
    for (a, b) in [
        (wrist.position, expected_position),
        (wrist.x_axis, rotate(local.x_axis)),
        (wrist.y_axis, rotate(local.y_axis)),
    ] {
        assert!(
            norm(sub(a, b)) < 1e-4,
            "wrist camera {a:?} vs gripper o rig {b:?}"
        );
    }

    // Fused with the wrist view: every point is in the workspace, and the cloud has the
    // asked-for size.
    let views = [
        DepthView {
            depth,
            rgb: None,
            width: k.width,
            camera: front.pinhole(&k),
        },
        DepthView {
            depth: obs.frames[1].depth.as_ref().unwrap(),
            rgb: None,
            width: k.width,
            camera: wrist.pinhole(&k),
        },
    ];
    let cloud = fused_cloud(&views, &Bounds::WORKSPACE, 512);
    assert_eq!(cloud.len(), 512);
    assert!(cloud.iter().all(|p| Bounds::WORKSPACE.contains(p.xyz)));
    let near_target = cloud
        .iter()
        .filter(|p| (norm(sub(p.xyz, centre)) - radius).abs() < 0.005)
        .count();
    eprintln!("fused cloud: 512 points, {near_target} on the target sphere");
    assert!(near_target > 0, "the fused cloud misses the target");
}

#[test]
fn sensor_depth_is_the_rendered_depth_with_the_sensor_errors() {
    use sp_sim::depth_sensor::{DepthModel, SensorParams};
    let _one = ONE_RENDERER.lock().unwrap_or_else(|p| p.into_inner());
    let observe = |depth_model| {
        let mut config = EnvConfig::new(TaskKind::PickPlace);
        config.depth = true;
        config.depth_model = depth_model;
        let mut env = Env::new(&config, 11).unwrap();
        sp_sim::test_support::renders_or_skip(&env).then(|| env.observe().unwrap())
    };
    let (Some(perfect), Some(sensor)) = (observe(DepthModel::Perfect), observe(DepthModel::Sensor)) else {
        return;
    };
    let (p, s) = (&perfect.frames[0], &sensor.frames[0]);
    assert_eq!(p.left.rgb, s.left.rgb, "images are not touched");
    let (pd, sd) = (p.depth.as_ref().unwrap(), s.depth.as_ref().unwrap());
    let in_range: Vec<usize> = (0..pd.len())
        .filter(|&i| pd[i] > SensorParams::D435.min_depth_m && pd[i] < SensorParams::D435.max_depth_m)
        .collect();
    let kept: Vec<usize> = in_range.iter().copied().filter(|&i| sd[i] > 0.0).collect();
    let lost = 1.0 - kept.len() as f64 / in_range.len() as f64;
    // Errors relative to the RMS the sensor has at each pixel's depth: about 1 RMS on average.
    let relative: f64 = kept
        .iter()
        .map(|&i| f64::from(((sd[i] - pd[i]) / SensorParams::D435.rms_at(pd[i])).powi(2)))
        .sum::<f64>()
        / kept.len() as f64;
    eprintln!(
        "sensor depth: {:.1}% of in-range pixels lost (edges), error {:.2} RMS",
        100.0 * lost,
        relative.sqrt()
    );
    assert!(lost > 0.005 && lost < 0.3, "lost {lost}");
    assert!(
        (relative.sqrt() - 1.0).abs() < 0.1,
        "relative error {}",
        relative.sqrt()
    );
}

#[test]
fn glass_and_steel_objects_have_no_sensor_depth() {
    use sp_sim::depth_sensor::DepthModel;
    use sp_sim::material::ObjectMaterial;
    let _one = ONE_RENDERER.lock().unwrap_or_else(|p| p.into_inner());
    let observe = |object_material, depth_model| {
        let mut config = EnvConfig::new(TaskKind::PickPlace);
        config.depth = true;
        config.depth_model = depth_model;
        config.object_material = object_material;
        let mut env = Env::new(&config, 4).unwrap();
        if !sp_sim::test_support::renders_or_skip(&env) {
            return None;
        }
        let obs = env.observe().unwrap();
        let rig = *env.rig();
        let (_, geoms) = ray_depth_and_segmentation(env.data_mut(), &rig);
        let block = env
            .data_mut()
            .model()
            .name_to_id(MjtObjBase::mjOBJ_GEOM, "block")
            .unwrap() as i32;
        let pixels: Vec<usize> = (0..geoms.len()).filter(|&i| geoms[i] == block).collect();
        Some((obs, pixels))
    };
    let Some((plain, pixels)) = observe(ObjectMaterial::Default, DepthModel::Sensor) else {
        return;
    };
    assert!(pixels.len() > 5, "the block covers {} pixels", pixels.len());
    let plain_depth = plain.frames[0].depth.clone().unwrap();
    let returned = pixels.iter().filter(|&&i| plain_depth[i] > 0.0).count();
    assert!(returned * 2 > pixels.len(), "a plain block mostly returns depth");
    for material in [ObjectMaterial::Glass, ObjectMaterial::Steel] {
        let (sensed, _) = observe(material, DepthModel::Sensor).unwrap();
        let depth = sensed.frames[0].depth.as_ref().unwrap();
        assert!(
            pixels.iter().all(|&i| depth[i] == 0.0),
            "{material}: the block returned depth"
        );
        assert_ne!(
            sensed.frames[0].left.rgb, plain.frames[0].left.rgb,
            "{material} looks the same"
        );
        // Perfect depth is the renderer's, whatever the material.
        let (perfect, _) = observe(material, DepthModel::Perfect).unwrap();
        let depth = perfect.frames[0].depth.as_ref().unwrap();
        assert!(
            pixels.iter().any(|&i| depth[i] > 0.0 && depth[i] < 2.0),
            "{material}: perfect depth"
        );
    }
}
