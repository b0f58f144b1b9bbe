//! The decoder and the request mapping never panic, whatever a client sends: seeded random
//! messages (random bytes; random msgpack trees biased toward the keys, dtypes and shapes the
//! mapping reads, consistent and not) for a bounded time. A panic names the seed and iteration
//! that reproduce it.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::{Duration, Instant};

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rmpv::Value;
use sp_serve::{NdArray, ObservationMapping, msgpack};

/// How long each harness runs (both run in every `cargo test`).
const BUDGET: Duration = Duration::from_secs(3);

const KEYS: [&str; 10] = [
    "observation.images.front_left",
    "observation.images.front_right",
    "observation.images.front",
    "observation/images/front_left",
    "observation.state",
    "observation",
    "images",
    "state",
    "seed",
    "reset",
];
const DTYPES: [&str; 9] = ["|u1", "|b1", "<i4", "<i8", "<f4", "<f8", ">f4", "<f2", "U3"];

fn mapping() -> ObservationMapping {
    ObservationMapping {
        cameras: vec!["front".into()],
        image_size: [8, 8],
        stereo: true,
        depth: false,
        state_dim: 3,
        training_cameras: Default::default(),
    }
}

/// A dimension: mostly small, often 3 (channels), sometimes 0, a power of two whose products
/// wrap around in 64 bits, or anything.
fn dim(rng: &mut ChaCha8Rng) -> u64 {
    match rng.random_range(0..10) {
        0 => 0,
        1 | 2 => 3,
        3 => rng.random::<u64>(),
        4 | 5 => 1 << rng.random_range(16..48),
        _ => rng.random_range(1..12),
    }
}

/// A msgpack-numpy array whose data may or may not fit its shape.
fn array(rng: &mut ChaCha8Rng) -> Value {
    let rank = rng.random_range(0..6);
    let shape: Vec<u64> = (0..rank).map(|_| dim(rng)).collect();
    let dtype = DTYPES[rng.random_range(0..DTYPES.len())];
    let fitting = shape
        .iter()
        .try_fold(1u64, |n, &d| n.checked_mul(d))
        .filter(|&n| n <= 4096);
    let len = match (fitting, rng.random_bool(0.7)) {
        (Some(n), true) => n as usize * if dtype.ends_with('4') { 4 } else { 1 },
        // A shape too big to fit: often no data at all, what a wrapped product equals.
        (None, _) if rng.random_bool(0.5) => 0,
        _ => rng.random_range(0..64),
    };
    let mut data = vec![0u8; len];
    rng.fill_bytes(&mut data);
    let mut key = |k: &str| {
        if rng.random_bool(0.9) {
            Value::Binary(k.as_bytes().to_vec())
        } else {
            Value::from(k)
        }
    };
    let mut entries = vec![
        (key("__ndarray__"), Value::Boolean(true)),
        (key("data"), Value::Binary(data)),
        (key("dtype"), Value::from(dtype)),
        (
            key("shape"),
            Value::Array(shape.into_iter().map(Value::from).collect()),
        ),
    ];
    if rng.random_bool(0.1) {
        entries.remove(rng.random_range(0..entries.len()));
    }
    Value::Map(entries)
}

/// A request shaped like the real ones: the image keys and the state of the mapping's view,
/// each present or not, arrays of any shape and dtype.
fn request(rng: &mut ChaCha8Rng) -> Value {
    let mut entries = Vec::new();
    for key in &KEYS[..5] {
        if rng.random_bool(0.7) {
            entries.push((Value::from(*key), array(rng)));
        }
    }
    if rng.random_bool(0.3) {
        entries.push((Value::from("seed"), value(rng, 0)));
    }
    Value::Map(entries)
}

/// A random tree of depth at most `depth`.
fn value(rng: &mut ChaCha8Rng, depth: usize) -> Value {
    match rng.random_range(0..if depth == 0 { 6 } else { 9 }) {
        0 => Value::Nil,
        1 => Value::Boolean(rng.random()),
        2 => Value::from(rng.random::<i64>()),
        3 => Value::F64(f64::from_bits(rng.random())),
        4 => Value::from(KEYS[rng.random_range(0..KEYS.len())]),
        5 => array(rng),
        6 => Value::Array(
            (0..rng.random_range(0..4))
                .map(|_| value(rng, depth - 1))
                .collect(),
        ),
        _ => Value::Map(
            (0..rng.random_range(0..5))
                .map(|_| {
                    (
                        Value::from(KEYS[rng.random_range(0..KEYS.len())]),
                        value(rng, depth - 1),
                    )
                })
                .collect(),
        ),
    }
}

/// Runs `case` on seeded inputs until the budget is spent; a panic fails with its seed.
fn fuzz(name: &str, seed: u64, mut case: impl FnMut(&mut ChaCha8Rng)) -> usize {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let start = Instant::now();
    let mut iterations = 0;
    while start.elapsed() < BUDGET {
        let position = rng.get_word_pos();
        if catch_unwind(AssertUnwindSafe(|| case(&mut rng))).is_err() {
            panic!("{name}: panicked at iteration {iterations} (seed {seed}, word position {position})");
        }
        iterations += 1;
    }
    eprintln!("{name}: {iterations} inputs in {BUDGET:?}, no panic");
    iterations
}

#[test]
fn random_messages_never_panic_the_mapping() {
    let mapping = mapping();
    let n = fuzz("mapping", 1, |rng| {
        let message = if rng.random_bool(0.5) {
            request(rng)
        } else {
            value(rng, 4)
        };
        let _ = NdArray::from_value(&message, "k");
        let _ = mapping.parse(&message);
        // And through the wire format, as the server reads it.
        let _ = msgpack::decode(&msgpack::encode(&message)).map(|v| mapping.parse(&v));
    });
    assert!(n > 100, "only {n} inputs in the budget");
}

#[test]
fn random_bytes_never_panic_the_decoder() {
    let mapping = mapping();
    let n = fuzz("decoder", 2, |rng| {
        let mut bytes = vec![0u8; rng.random_range(0..256)];
        rng.fill_bytes(&mut bytes);
        // Half of the inputs start like a map, so the decoder gets past the first byte.
        if rng.random_bool(0.5) && !bytes.is_empty() {
            bytes[0] = 0x80 | (bytes[0] & 0x0f);
        }
        if let Ok(value) = msgpack::decode(&bytes) {
            let _ = mapping.parse(&value);
        }
    });
    assert!(n > 100, "only {n} inputs in the budget");
}
