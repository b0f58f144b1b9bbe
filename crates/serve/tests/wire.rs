//! The wire format against openpi's own encoder: fixtures written by
//! `tools/golden/make_openpi_wire_fixtures.py` with `openpi_client.msgpack_numpy`.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use rmpv::Value;
use sp_serve::server::reply_map;
use sp_serve::{Dtype, NdArray, ObservationMapping, Request};

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn field<'a>(map: &'a Value, key: &str) -> &'a Value {
    sp_serve::msgpack::get(map, key).unwrap()
}

#[test]
fn a_python_client_request_decodes_to_the_arrays_it_was_made_from() {
    let bytes = fixture("openpi_request.msgpack");
    let message = rmpv::decode::read_value(&mut &bytes[..]).unwrap();

    // Array keys are binary in openpi's layout, and the scalar is an __npgeneric__.
    let scalar = NdArray::from_value(field(&message, "gripper_scalar"), "gripper_scalar")
        .unwrap()
        .unwrap();
    assert_eq!(
        (scalar.dtype, scalar.shape.clone(), scalar.to_f32()),
        (Dtype::F32, vec![], Some(vec![0.25]))
    );

    let mapping = ObservationMapping {
        cameras: vec!["front".into()],
        image_size: [4, 6],
        stereo: true,
        depth: false,
        state_dim: 10,
        training_cameras: Default::default(),
    };
    let Request::Infer { steps, seed } = mapping.parse(&message).unwrap() else {
        panic!("an observation was read as a reset");
    };
    assert_eq!(steps.len(), 1, "one frame, not a stacked history");
    let step = &steps[0];
    assert_eq!(seed, Some(7));
    let left: Vec<u8> = (0..72).map(|i| i as u8).collect();
    let right: Vec<u8> = (0..72).map(|i| ((i * 3) % 256) as u8).collect();
    assert_eq!(step.views[0].left, left, "flat `/` key, (4, 6, 3) uint8");
    assert_eq!(step.views[0].right.as_ref(), Some(&right), "nested map key");
    let expected: Vec<f32> = (0..10).map(|i| (-1.0 + 2.0 * i as f64 / 9.0) as f32).collect();
    assert_eq!(step.state, expected, "float64 state converted to f32");
}

#[test]
fn our_reply_is_byte_for_byte_what_openpi_encodes() {
    let actions: Vec<Vec<f32>> = (0..2)
        .map(|r| (0..7).map(|c| (r * 7 + c) as f32 / 4.0 - 1.0).collect())
        .collect();
    let mut ours = Vec::new();
    rmpv::encode::write_value(&mut ours, &reply_map(&actions, 12.5, 30.25)).unwrap();
    assert_eq!(ours, fixture("openpi_reply.msgpack"));
}

/// A message's (key, value) entries.
type MessageMap = Vec<(Value, Value)>;

#[test]
fn depth_travels_as_float_metres_and_bad_depth_is_refused_by_key() {
    use sp_policy::{StepInputs, ViewImages};
    let mapping = ObservationMapping {
        cameras: vec!["front".into()],
        image_size: [2, 3],
        stereo: false,
        depth: true,
        state_dim: 1,
        training_cameras: Default::default(),
    };
    assert!(
        mapping
            .expected_keys()
            .contains(&"observation.depth.front_left".to_string())
    );
    let step = |d: f32| StepInputs {
        views: vec![ViewImages {
            left: vec![7; 18],
            right: None,
            depth: Some((0..6).map(|i| d + i as f32 * 0.01).collect()),
        }],
        state: vec![0.5],
    };
    // One frame and a stacked history both come back as they were sent.
    for steps in [vec![step(0.8)], vec![step(0.8), step(1.2)]] {
        let Request::Infer { steps: parsed, .. } = mapping.parse(&mapping.message(&steps, None)).unwrap()
        else {
            panic!("read as a reset");
        };
        assert_eq!(parsed, steps);
    }
    let error = |edit: &dyn Fn(&mut MessageMap)| {
        let Value::Map(mut map) = mapping.message(&[step(0.8)], None) else {
            unreachable!()
        };
        edit(&mut map);
        mapping.parse(&Value::Map(map)).unwrap_err().to_string()
    };
    let key = "observation.depth.front_left";
    let set = |value: Value| {
        move |map: &mut MessageMap| {
            for (k, v) in map.iter_mut() {
                if k.as_str() == Some(key) {
                    *v = value.clone();
                }
            }
        }
    };
    let missing = error(&|map| map.retain(|(k, _)| k.as_str() != Some(key)));
    assert!(
        missing.contains(key) && missing.contains("is missing"),
        "{missing}"
    );
    let resized = error(&set(NdArray::from_f32(vec![3, 2], &[1.0; 6]).to_value()));
    assert!(
        resized.contains(key) && resized.contains("not resized"),
        "{resized}"
    );
    let bytes = error(&set(NdArray::from_u8(vec![2, 3], vec![1; 6]).to_value()));
    assert!(bytes.contains(key) && bytes.contains("float metres"), "{bytes}");
    let nan = error(&set(NdArray::from_f32(vec![2, 3], &[f32::NAN; 6]).to_value()));
    assert!(nan.contains(key) && nan.contains("NaN"), "{nan}");
}

#[test]
fn a_view_named_by_a_whole_key_is_read_from_that_key() {
    // Imported LeRobot policies name their cameras `observation.image`, `observation.images.top`.
    let mapping = ObservationMapping {
        cameras: vec!["observation.image".into()],
        image_size: [2, 3],
        stereo: false,
        depth: false,
        state_dim: 1,
        training_cameras: Default::default(),
    };
    assert_eq!(
        mapping.expected_keys(),
        ["observation.image", "observation.state"]
    );
    let step = sp_policy::StepInputs {
        views: vec![sp_policy::ViewImages {
            left: (0..18).collect(),
            right: None,
            depth: None,
        }],
        state: vec![0.5],
    };
    let message = mapping.message(std::slice::from_ref(&step), None);
    let Value::Map(entries) = &message else {
        panic!("{message}")
    };
    assert!(
        entries
            .iter()
            .any(|(k, _)| k.as_str() == Some("observation.image"))
    );
    let Request::Infer { steps, .. } = mapping.parse(&message).unwrap() else {
        panic!("an observation was read as a reset");
    };
    assert_eq!(steps, vec![step]);
    let missing = Value::Map(vec![(
        Value::from("observation.state"),
        NdArray::from_f32(vec![1], &[0.5]).to_value(),
    )]);
    let err = mapping.parse(&missing).unwrap_err().to_string();
    assert!(err.contains("observation.image"), "{err}");
}
