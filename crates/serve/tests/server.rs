//! The server end to end over loopback: a round trip equals local inference, each kind of bad
//! input gets its error while other clients keep being served, and concurrent load loses nothing.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::io::{Read, Write};

use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rmpv::Value;
use sp_diffusion::{SchedulerConfig, UnetArchitecture};
use sp_policy::encoder::EncoderVariant;
use sp_policy::{
    DataShape, DiffusionPolicy, LinearNormalizer, ObsHistory, PolicyConfig, StepInputs, ViewImages,
};
use sp_serve::msgpack::encode;
use sp_serve::{NdArray, ObservationMapping, PolicyClient, ServeError, ServerConfig, spawn};

const SIZE: [usize; 2] = [40, 40];

fn tiny(variant: EncoderVariant, device: &Device) -> DiffusionPolicy {
    let shape = DataShape {
        views: 1,
        image_size: SIZE,
        state_dim: 3,
        action_dim: 2,
    };
    let config = PolicyConfig {
        unet: UnetArchitecture::with_down_dims(vec![16, 32]),
        ..PolicyConfig::cpu_small(variant, shape)
    };
    DiffusionPolicy::new(
        config,
        LinearNormalizer::identity(3),
        LinearNormalizer::identity(2),
        device,
    )
    .unwrap()
    .with_scheduler(SchedulerConfig::ddim(2))
    .unwrap()
}

fn stereo_policy() -> DiffusionPolicy {
    let device = Device::flex();
    device.seed(5);
    tiny(EncoderVariant::Stereo, &device)
}

fn cameras() -> Vec<String> {
    vec!["front".into()]
}

/// The largest absolute difference between two action lists of the same shape.
fn max_difference(a: &[Vec<f32>], b: &[Vec<f32>]) -> f32 {
    assert_eq!(a.len(), b.len(), "action rows");
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f32::max)
}

fn config(port_seed: u64) -> ServerConfig {
    ServerConfig {
        port: 0,
        seed: port_seed,
        ..ServerConfig::default()
    }
}

fn random_step(rng: &mut ChaCha8Rng) -> StepInputs {
    let mut image = || {
        (0..SIZE[0] * SIZE[1] * 3)
            .map(|_| rng.random::<u8>())
            .collect::<Vec<u8>>()
    };
    let (left, right) = (image(), image());
    StepInputs {
        views: vec![ViewImages {
            left,
            right: Some(right),
            depth: None,
        }],
        state: vec![0.1, -0.2, 0.3],
    }
}

fn local(policy: &DiffusionPolicy, history: &ObsHistory, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>> {
    policy.act(&mut history.clone(), rng).unwrap()
}

fn field<'a>(map: &'a Value, key: &str) -> &'a Value {
    sp_serve::msgpack::get(map, key).unwrap()
}

/// (H, W, 3) -> (2H, 2W, 3) by repeating pixels: bilinear halving gives the original back.
fn upscale2(pixels: &[u8], [h, w]: [usize; 2]) -> Vec<u8> {
    let mut out = Vec::with_capacity(pixels.len() * 4);
    for y in 0..2 * h {
        for x in 0..2 * w {
            out.extend_from_slice(&pixels[((y / 2) * w + x / 2) * 3..][..3]);
        }
    }
    out
}

fn set(map: &mut Value, key: &str, value: Value) {
    let entries = match map {
        Value::Map(entries) => entries,
        _ => panic!("not a map"),
    };
    entries.retain(|(k, _)| k.as_str() != Some(key));
    entries.push((Value::from(key), value));
}

fn remove(map: &mut Value, key: &str) {
    if let Value::Map(entries) = map {
        entries.retain(|(k, _)| k.as_str() != Some(key));
    }
}

#[test]
fn the_metadata_tells_clients_the_cameras_the_views_were_trained_on() {
    use sp_serve::metadata::{client_mapping, metadata};
    let policy = stereo_policy();
    let mut mapping = ObservationMapping::for_policy(&policy, &cameras()).unwrap();
    // the dataset's own pairs: nothing said, nothing read back
    let (read, _) = client_mapping(&metadata(&policy, &mapping)).unwrap();
    assert!(read.training_cameras.is_empty());
    assert!(sp_serve::msgpack::get(&metadata(&policy, &mapping), "training_cameras").is_none());
    mapping.training_cameras = sp_data::StereoMapping::from_flags(&[
        "view=front,left=observation.images.cam_high,right=observation.images.cam_low".to_string(),
    ])
    .unwrap();
    let meta = metadata(&policy, &mapping);
    let (read, obs_steps) = client_mapping(&meta).unwrap();
    assert_eq!(read, mapping);
    assert_eq!(obs_steps, policy.config().obs_steps);
    let mut bad = meta.clone();
    set(&mut bad, "training_cameras", Value::from("{not json"));
    let e = client_mapping(&bad).unwrap_err().to_string();
    assert!(e.contains("training_cameras"), "{e}");
}

#[test]
fn a_round_trip_returns_what_the_policy_computes_locally() {
    let policy = stereo_policy();
    let reference = policy.clone();
    let mapping = ObservationMapping::for_policy(&policy, &cameras()).unwrap();
    let server = spawn(policy, mapping.clone(), config(3)).unwrap();
    let mut client = PolicyClient::connect(&format!("ws://{}", server.addr), None).unwrap();

    let meta = &client.metadata;
    assert_eq!(field(meta, "action_dim").as_u64(), Some(2));
    assert_eq!(field(meta, "action_horizon").as_u64(), Some(8));
    assert_eq!(field(meta, "variant").as_str(), Some("stereo"));
    let keys: Vec<&str> = field(meta, "image_keys")
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(
        keys,
        ["observation.images.front_left", "observation.images.front_right"]
    );

    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (a, b, c) = (
        random_step(&mut rng),
        random_step(&mut rng),
        random_step(&mut rng),
    );
    let mut history = ObsHistory::new(2);

    // No seed: the connection's own noise stream (server seed 3, first connection: stream 0).
    history.push(a.clone());
    let mut stream = ChaCha8Rng::seed_from_u64(3);
    stream.set_stream(0);
    let reply = client
        .infer(&mapping.message(std::slice::from_ref(&a), None))
        .unwrap();
    assert_eq!(reply.actions, local(&reference, &history, &mut stream));
    assert_eq!(reply.actions.len(), 8);

    // The server keeps the history: the second step sees [a, b].
    history.push(b.clone());
    let reply = client
        .infer(&mapping.message(std::slice::from_ref(&b), Some(11)))
        .unwrap();
    assert_eq!(
        reply.actions,
        local(&reference, &history, &mut ChaCha8Rng::seed_from_u64(11))
    );
    assert!(reply.infer_ms > 0.0);

    // A stacked history (T, H, W, 3) / (T, Ds) replaces the connection's: [c, a] from scratch.
    let stacked = mapping.message(&[c.clone(), a.clone()], Some(13));
    let mut replaced = ObsHistory::new(2);
    replaced.push(c.clone());
    replaced.push(a.clone());
    let reply = client.infer(&stacked).unwrap();
    assert_eq!(
        reply.actions,
        local(&reference, &replaced, &mut ChaCha8Rng::seed_from_u64(13))
    );

    // Reset clears it: the next step fills the history alone.
    client.reset().unwrap();
    history.clear();
    history.push(c.clone());
    let expected = local(&reference, &history, &mut ChaCha8Rng::seed_from_u64(12));
    assert_eq!(
        client
            .infer(&mapping.message(std::slice::from_ref(&c), Some(12)))
            .unwrap()
            .actions,
        expected
    );

    // The same observation as one side-by-side frame, and at twice the size (resized back).
    for (key_images, size) in [(false, SIZE), (true, [2 * SIZE[0], 2 * SIZE[1]])] {
        client.reset().unwrap();
        let (left, right) = (&c.views[0].left, c.views[0].right.as_ref().unwrap());
        let mut message = mapping.message(std::slice::from_ref(&c), Some(12));
        remove(&mut message, "observation.images.front_left");
        remove(&mut message, "observation.images.front_right");
        if key_images {
            let image = |p: &[u8]| NdArray::from_u8(vec![size[0], size[1], 3], upscale2(p, SIZE)).to_value();
            set(&mut message, "observation/images/front_left", image(left));
            set(&mut message, "observation/images/front_right", image(right));
        } else {
            let mut pair = Vec::new();
            for y in 0..SIZE[0] {
                pair.extend_from_slice(&left[y * SIZE[1] * 3..(y + 1) * SIZE[1] * 3]);
                pair.extend_from_slice(&right[y * SIZE[1] * 3..(y + 1) * SIZE[1] * 3]);
            }
            set(
                &mut message,
                "observation.images.front",
                NdArray::from_u8(vec![SIZE[0], 2 * SIZE[1], 3], pair).to_value(),
            );
        }
        assert_eq!(
            client.infer(&message).unwrap().actions,
            expected,
            "resized: {key_images}"
        );
    }
}

/// A msgpack-numpy uint8 array with any shape and data, consistent or not.
fn raw_array(shape: &[u64], data: Vec<u8>) -> Value {
    let bin = |k: &[u8]| Value::Binary(k.to_vec());
    Value::Map(vec![
        (bin(b"__ndarray__"), Value::Boolean(true)),
        (bin(b"data"), Value::Binary(data)),
        (bin(b"dtype"), Value::from("|u1")),
        (
            bin(b"shape"),
            Value::Array(shape.iter().map(|&d| Value::from(d)).collect()),
        ),
    ])
}

/// `{"a": {"a": ... 1}}`, `depth` maps deep.
fn nested(depth: usize) -> Value {
    (0..depth).fold(Value::from(1), |inner, _| {
        Value::Map(vec![(Value::from("a"), inner)])
    })
}

/// Messages built to break a server (sizes that wrap around in 64 bits or index past their
/// data, a history that would be resized frame by frame, deep nesting, a long key), made from a
/// good `message`: (name, bytes, what the error must mention).
fn hostile_cases(message: &Value) -> Vec<(&'static str, Vec<u8>, &'static [&'static str])> {
    const LEFT: &str = "observation.images.front_left";
    let with = |value: Value| {
        let mut m = message.clone();
        set(&mut m, LEFT, value);
        encode(&m)
    };
    vec![
        (
            "overflowing shape",
            with(raw_array(&[1 << 16, 1 << 16, 1 << 16, 1 << 16, 3], vec![])),
            &[LEFT, "overflows"],
        ),
        (
            "huge dimension",
            with(raw_array(&[20, 922_337_203_685_477_581, 3], vec![0; 12])),
            &[LEFT, "per dimension"],
        ),
        (
            "endless history",
            with(NdArray::from_u8(vec![5000, 1, 1, 3], vec![0; 15_000]).to_value()),
            &[LEFT, "5000 frames"],
        ),
        ("deep nesting", encode(&nested(200)), &["nest deeper than"]),
        (
            "long key",
            encode(&Value::Map(vec![(Value::from("k".repeat(5000)), Value::from(1))])),
            &["5000 bytes long"],
        ),
    ]
}

/// The stereo test policy served with `config`: the server, its mapping and its URL.
fn serve_stereo(config: ServerConfig) -> (sp_serve::RunningServer, ObservationMapping, String) {
    let policy = stereo_policy();
    let mapping = ObservationMapping::for_policy(&policy, &cameras()).unwrap();
    let server = spawn(policy, mapping.clone(), config).unwrap();
    let url = format!("ws://{}", server.addr);
    (server, mapping, url)
}

/// Sends `bytes` on a fresh connection and returns the server's error text.
fn error_for(url: &str, bytes: Vec<u8>) -> String {
    let mut client = PolicyClient::connect(url, None).unwrap();
    client.send_bytes(bytes).unwrap();
    let error = match client.receive() {
        Err(ServeError::Server(text)) => text,
        other => panic!("expected an error frame, got {other:?}"),
    };
    // ... and then the connection is closed.
    assert!(client.receive().is_err());
    error
}

#[test]
fn bad_input_gets_an_error_naming_the_key_and_other_clients_are_still_served() {
    let (server, mapping, url) = serve_stereo(ServerConfig {
        max_message_bytes: 100_000,
        ..config(0)
    });
    let mut good = PolicyClient::connect(&url, None).unwrap();
    let step = random_step(&mut ChaCha8Rng::seed_from_u64(2));
    let good_message = mapping.message(std::slice::from_ref(&step), Some(1));
    let expected = good.infer(&good_message).unwrap();

    let with = |key: &str, value: Value| {
        let mut m = good_message.clone();
        set(&mut m, key, value);
        encode(&m)
    };
    let without = |keys: &[&str]| {
        let mut m = good_message.clone();
        keys.iter().for_each(|k| remove(&mut m, k));
        encode(&m)
    };
    const LEFT: &str = "observation.images.front_left";
    let mut cases: Vec<(&str, Vec<u8>, &[&str])> = vec![
        ("truncated", vec![0x92, 0x01], &["not valid msgpack"]),
        ("trailing bytes", vec![0x80, 0x01], &["1 bytes follow"]),
        (
            "not a map",
            encode(&Value::Array(vec![Value::from(1)])),
            &["must be a msgpack map"],
        ),
        (
            "float image",
            with(
                LEFT,
                NdArray::from_f32(vec![SIZE[0], SIZE[1], 3], &vec![0.0; SIZE[0] * SIZE[1] * 3]).to_value(),
            ),
            &[LEFT, "uint8"],
        ),
        (
            "four channels",
            with(
                LEFT,
                NdArray::from_u8(vec![SIZE[0], SIZE[1], 4], vec![0; SIZE[0] * SIZE[1] * 4]).to_value(),
            ),
            &[LEFT, "shape"],
        ),
        (
            "missing right",
            without(&["observation.images.front_right"]),
            &["observation.images.front_right", "missing"],
        ),
        (
            "missing camera",
            without(&[LEFT, "observation.images.front_right"]),
            &[LEFT, "camera `front`"],
        ),
        (
            "short state",
            with(
                "observation.state",
                NdArray::from_f32(vec![2], &[0.0, 1.0]).to_value(),
            ),
            &["observation.state", "2 values"],
        ),
        (
            "NaN state",
            with(
                "observation.state",
                NdArray::from_f32(vec![3], &[0.0, f32::NAN, 1.0]).to_value(),
            ),
            &["observation.state", "not finite"],
        ),
        ("bad seed", with("seed", Value::from("seven")), &["seed"]),
        (
            "frames disagree",
            with(
                "observation.state",
                NdArray::from_f32(vec![2, 3], &[0.0; 6]).to_value(),
            ),
            &["has 1 frames but `observation.state` has 2"],
        ),
        ("oversize", vec![0u8; 200_000], &["limit is 100000 bytes"]),
    ];
    cases.extend(hostile_cases(&good_message));
    for (name, bytes, needles) in cases {
        let error = error_for(&url, bytes);
        for needle in needles {
            assert!(
                error.contains(needle),
                "{name}: `{error}` should mention `{needle}`"
            );
        }
        // The well-behaved client is still served, with the same answer.
        assert_eq!(
            good.infer(&good_message).unwrap().actions,
            expected.actions,
            "after {name}"
        );
    }

    // A text frame instead of binary msgpack.
    let (mut socket, _) = tungstenite::connect(url.as_str()).unwrap();
    let _metadata = socket.read().unwrap();
    socket.send(tungstenite::Message::text("{}")).unwrap();
    let reply = socket.read().unwrap();
    assert!(reply.to_string().contains("binary"), "{reply}");

    // GET /healthz answers 200 on the same port.
    let mut tcp = std::net::TcpStream::connect(server.addr).unwrap();
    tcp.write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n")
        .unwrap();
    let mut response = String::new();
    tcp.read_to_string(&mut response).unwrap();
    assert!(
        response.starts_with("HTTP/1.1 200") && response.ends_with("OK"),
        "{response}"
    );
    assert_eq!(good.infer(&good_message).unwrap().actions, expected.actions);
}

#[test]
fn an_api_key_is_required_when_set() {
    let policy = stereo_policy();
    let mapping = ObservationMapping::for_policy(&policy, &cameras()).unwrap();
    let server = spawn(
        policy,
        mapping,
        ServerConfig {
            api_key: Some("sesame".into()),
            ..config(0)
        },
    )
    .unwrap();
    let url = format!("ws://{}", server.addr);
    for key in [None, Some("open")] {
        match PolicyClient::connect(&url, key) {
            Err(ServeError::Websocket(tungstenite::Error::Http(response))) => {
                assert_eq!(response.status(), 401, "key {key:?}");
            }
            other => panic!("key {key:?} was not refused: {:?}", other.map(|c| c.metadata)),
        }
    }
    assert!(PolicyClient::connect(&url, Some("sesame")).is_ok());
}

#[test]
fn eight_concurrent_clients_lose_no_request_and_get_their_own_replies() {
    let device = Device::flex();
    device.seed(9);
    let policy = tiny(EncoderVariant::StateOnly, &device);
    let mapping = ObservationMapping::for_policy(&policy, &[]).unwrap();
    const CLIENTS: usize = 8;
    const REQUESTS: usize = 200;
    const DISTINCT: usize = 10;
    // Each client cycles through its own DISTINCT (state, seed) requests.
    let request = |client: usize, k: usize| StepInputs {
        views: vec![],
        state: vec![client as f32, k as f32 / DISTINCT as f32, -1.0],
    };
    let seed = |client: usize, k: usize| (client * 1000 + k) as u64;
    let expected: Vec<Vec<Vec<Vec<f32>>>> = (0..CLIENTS)
        .map(|c| {
            (0..DISTINCT)
                .map(|k| {
                    let mut history = ObsHistory::new(2);
                    history.push(request(c, k));
                    local(&policy, &history, &mut ChaCha8Rng::seed_from_u64(seed(c, k)))
                })
                .collect()
        })
        .collect();
    let server = spawn(policy, mapping.clone(), config(0)).unwrap();
    let url = format!("ws://{}", server.addr);
    let handles: Vec<_> = (0..CLIENTS)
        .map(|c| {
            let (url, mapping, expected) = (url.clone(), mapping.clone(), expected[c].clone());
            std::thread::spawn(move || {
                let mut client = PolicyClient::connect(&url, None).unwrap();
                let mut answered = 0;
                for i in 0..REQUESTS {
                    let k = i % DISTINCT;
                    // A reset before each request: every reply depends on this request only.
                    client.reset().unwrap();
                    let reply = client
                        .infer(&mapping.message(&[request(c, k)], Some(seed(c, k))))
                        .unwrap();
                    // Batched with other clients' requests: the lone reply to float rounding.
                    let difference = max_difference(&reply.actions, &expected[k]);
                    assert!(difference < 1e-5, "client {c} request {i}: {difference}");
                    answered += 1;
                }
                answered
            })
        })
        .collect();
    let answered: usize = handles.into_iter().map(|h| h.join().unwrap()).sum();
    assert_eq!(answered, CLIENTS * REQUESTS);
}

/// The connection limit refuses the next client with a 503 that names it, and frees its slot
/// when a client leaves; a silent connection is dropped after the handshake timeout and an
/// idle one after the idle timeout, while the others are served.
#[test]
fn connections_are_limited_and_silent_or_idle_ones_are_dropped() {
    let (server, mapping, url) = serve_stereo(ServerConfig {
        max_connections: 2,
        handshake_timeout: std::time::Duration::from_millis(500),
        idle_timeout: std::time::Duration::from_secs(1),
        ..config(0)
    });
    let message = mapping.message(&[random_step(&mut ChaCha8Rng::seed_from_u64(4))], Some(1));
    let mut first = PolicyClient::connect(&url, None).unwrap();
    let second = PolicyClient::connect(&url, None).unwrap();
    let refused = PolicyClient::connect(&url, None)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(refused.contains("503"), "a third client: {refused}");
    drop(second);
    std::thread::sleep(std::time::Duration::from_millis(200));
    let mut third = PolicyClient::connect(&url, None).unwrap();
    assert!(third.infer(&message).is_ok());
    drop(third);
    // Its slot is free once the server has seen the close (as for `second` above).
    std::thread::sleep(std::time::Duration::from_millis(200));

    // A socket that never handshakes holds its slot only until the timeout.
    let mut silent = std::net::TcpStream::connect(server.addr).unwrap();
    silent
        .set_read_timeout(Some(std::time::Duration::from_secs(5)))
        .unwrap();
    let started = std::time::Instant::now();
    let mut byte = [0u8; 1];
    let read = silent.read(&mut byte).unwrap_or(0);
    assert_eq!(read, 0, "the server closes a connection that sends nothing");
    assert!(started.elapsed() < std::time::Duration::from_secs(3));

    // An idle websocket gets an error frame naming the timeout; others go on.
    std::thread::sleep(std::time::Duration::from_millis(1300));
    let idle = match first.receive() {
        Err(ServeError::Server(text)) => text,
        other => panic!("expected an idle error frame, got {other:?}"),
    };
    assert!(idle.contains("idle for 1 s"), "{idle}");
    let mut fresh = PolicyClient::connect(&url, None).unwrap();
    assert!(fresh.infer(&message).is_ok());
}

/// Opens a websocket by hand and starts one binary message of 30 MiB, sending 64 KiB every
/// 20 ms until the server closes the connection or `patience` passes; returns the bytes sent.
fn trickle_30_mib_message(addr: std::net::SocketAddr, patience: std::time::Duration) -> usize {
    let started = std::time::Instant::now();
    // A slot may be taken by stalled connections for a while: retry until the handshake is
    // accepted (101).
    let mut tcp = loop {
        let mut tcp = std::net::TcpStream::connect(addr).unwrap();
        tcp.write_all(
            b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
              Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
        )
        .unwrap();
        let mut response = Vec::new();
        let mut byte = [0u8; 1];
        while !response.ends_with(b"\r\n\r\n") && tcp.read(&mut byte).unwrap_or(0) == 1 {
            response.push(byte[0]);
        }
        if response.starts_with(b"HTTP/1.1 101") {
            break tcp;
        }
        assert!(
            started.elapsed() < patience,
            "{}",
            String::from_utf8_lossy(&response)
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    // A final binary frame, masked as clients must, of 30 MiB (64-bit length).
    let mut header = vec![0x82, 0x80 | 127];
    header.extend_from_slice(&(30u64 << 20).to_be_bytes());
    header.extend_from_slice(&[1, 2, 3, 4]);
    tcp.write_all(&header).unwrap();
    let (started, chunk) = (std::time::Instant::now(), vec![0x5a; 64 << 10]);
    let mut sent = 0;
    while started.elapsed() < patience && tcp.write_all(&chunk).is_ok() {
        sent += chunk.len();
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    sent
}

/// Peak resident memory of this process so far (Linux), in MiB.
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    Some(line.split_whitespace().nth(1)?.parse::<f64>().ok()? / 1024.0)
}

/// While 8 well-behaved clients make 100 requests each, other clients send every hostile kind
/// of message, open 200 connections that never handshake, and trickle a handshake byte by
/// byte: every well-behaved reply arrives and equals the local answer, memory stays bounded,
/// and the server serves afterwards. The figures go to stderr.
#[test]
fn well_behaved_clients_are_served_while_others_attack() {
    let (server, mapping, url) = serve_stereo(ServerConfig {
        handshake_timeout: std::time::Duration::from_secs(2),
        idle_timeout: std::time::Duration::from_secs(2),
        ..config(0)
    });
    let addr = server.addr;
    const CLIENTS: usize = 8;
    const REQUESTS: usize = 100;
    let trickled = std::sync::atomic::AtomicUsize::new(0);
    // The largest difference from the lone reply, as f32 bits (ordered as the values are).
    let worst = std::sync::atomic::AtomicU32::new(0);
    let message = mapping.message(&[random_step(&mut ChaCha8Rng::seed_from_u64(5))], Some(3));
    let expected = PolicyClient::connect(&url, None)
        .unwrap()
        .infer(&message)
        .unwrap()
        .actions;
    let good: Vec<PolicyClient> = (0..CLIENTS)
        .map(|_| PolicyClient::connect(&url, None).unwrap())
        .collect();

    let mut hostile: Vec<Vec<u8>> = hostile_cases(&message)
        .into_iter()
        .map(|(_, bytes, _)| bytes)
        .collect();
    hostile.push(vec![0xde, 0xad, 0xbe, 0xef]);
    let served = std::sync::atomic::AtomicUsize::new(0);
    let rejected = std::sync::atomic::AtomicUsize::new(0);
    let refused = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for mut client in good {
            let (message, expected, served) = (&message, &expected, &served);
            let worst = &worst;
            scope.spawn(move || {
                for _ in 0..REQUESTS {
                    // A batched inference rounds differently from a lone one: the same actions
                    // to float rounding. Counted, not asserted here, so that a failure cannot
                    // leave the hostile loop below waiting for requests that never come.
                    let difference = max_difference(&client.infer(message).unwrap().actions, expected);
                    worst.fetch_max(difference.to_bits(), std::sync::atomic::Ordering::Relaxed);
                    served.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            });
        }
        // Hostile messages, each on its own connection, until the good clients are done; a
        // connection refused for want of a slot (the idle ones below hold them) is retried.
        let (url, hostile, rejected, refused, served) = (&url, &hostile, &rejected, &refused, &served);
        scope.spawn(move || {
            let done = || served.load(std::sync::atomic::Ordering::Relaxed) == CLIENTS * REQUESTS;
            for bytes in hostile.iter().cycle() {
                if done() {
                    break;
                }
                let Ok(mut client) = PolicyClient::connect(url, None) else {
                    refused.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    std::thread::sleep(std::time::Duration::from_millis(10));
                    continue;
                };
                client.send_bytes(bytes.clone()).unwrap();
                match client.receive() {
                    Err(ServeError::Server(_)) => {
                        rejected.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    other => panic!("a hostile message got {other:?}"),
                }
            }
        });
        // 200 connections that never handshake: the first ones wait out the handshake
        // timeout in a slot, the rest are refused at once.
        scope.spawn(move || {
            let idle: Vec<std::net::TcpStream> = (0..200)
                .filter_map(|_| std::net::TcpStream::connect(addr).ok())
                .collect();
            std::thread::sleep(std::time::Duration::from_secs(3));
            drop(idle);
        });
        // A 30 MiB message sent slowly: cut off at the idle timeout, long before it is whole.
        let trickled = &trickled;
        scope.spawn(move || {
            let sent = trickle_30_mib_message(addr, std::time::Duration::from_secs(8));
            trickled.store(sent, std::sync::atomic::Ordering::Relaxed);
        });
        // A handshake trickled a byte every 50 ms: dropped at the handshake timeout.
        scope.spawn(move || {
            let mut slow = std::net::TcpStream::connect(addr).unwrap();
            for byte in b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n".iter() {
                if slow.write_all(&[*byte]).is_err() {
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
        });
    });
    let served = served.into_inner();
    let worst = f32::from_bits(worst.into_inner());
    assert!(worst < 1e-4, "a reply differed from the lone one by {worst}");
    let (rejected, refused) = (rejected.into_inner(), refused.into_inner());
    let trickled = trickled.into_inner();
    let peak = peak_rss_mib();
    eprintln!(
        "abuse: {served} well-behaved replies (largest difference from the lone reply {worst:.1e}); {rejected} hostile messages rejected by name; \
         {refused} hostile connections refused while idle ones held the slots; a slow 30 MiB \
         message cut off after {:.1} MiB; peak RSS of the test process {peak:?} MiB",
        trickled as f64 / (1 << 20) as f64
    );
    assert!(
        trickled < 20 << 20,
        "the slow message was not cut off: {trickled} bytes taken"
    );
    assert_eq!(served, CLIENTS * REQUESTS);
    assert!(
        rejected >= hostile.len(),
        "every hostile kind at least once: {rejected}"
    );
    assert!(peak.is_none_or(|p| p < 1024.0), "peak RSS {peak:?} MiB");
    // And it still serves.
    let mut after = PolicyClient::connect(&url, None).unwrap();
    assert_eq!(after.infer(&message).unwrap().actions, expected);
}
