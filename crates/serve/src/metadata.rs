//! What the server tells a client on connect (the openpi metadata frame).

use rmpv::Value;
use sp_policy::DiffusionPolicy;

use crate::WireError;
use crate::mapping::{ObservationMapping, STATE_KEY};

/// The metadata map: policy name and variant, dimensions, horizon, the scheduler, the request
/// keys to send with image sizes, the full policy configuration as JSON, and (when the views
/// were trained on mapped cameras) `training_cameras`, the checkpoint's stereo mapping as JSON.
pub fn metadata(policy: &DiffusionPolicy, mapping: &ObservationMapping) -> Value {
    let config = policy.config();
    let s = |v: &str| Value::from(v);
    let n = |v: usize| Value::from(v as u64);
    let [h, w] = mapping.image_size;
    let scheduler = config.scheduler.label();
    let mut fields = vec![
        (s("policy"), s("stereopolicy")),
        (
            s("variant"),
            s(serde_json::to_value(policy.variant())
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default()
                .as_str()),
        ),
        (s("stereo_pairs"), Value::Boolean(mapping.stereo)),
        (s("depth"), Value::Boolean(mapping.depth)),
        (s("action_dim"), n(config.action_dim)),
        (s("action_horizon"), n(config.action_steps)),
        (s("prediction_horizon"), n(config.horizon)),
        (s("obs_steps"), n(config.obs_steps)),
        (s("state_key"), s(STATE_KEY)),
        (s("state_dim"), n(config.state_dim)),
        (
            s("cameras"),
            Value::Array(mapping.cameras.iter().map(|c| s(c)).collect()),
        ),
        (
            s("image_keys"),
            Value::Array(
                mapping
                    .expected_keys()
                    .iter()
                    .filter(|k| k.as_str() != STATE_KEY)
                    .map(|k| s(k))
                    .collect(),
            ),
        ),
        (s("image_size"), Value::Array(vec![n(h), n(w)])),
        (s("scheduler"), s(&scheduler)),
        (s("config"), s(&serde_json::to_string(config).unwrap_or_default())),
    ];
    if !mapping.training_cameras.is_empty() {
        fields.push((
            s("training_cameras"),
            s(&serde_json::to_string(&mapping.training_cameras).unwrap_or_default()),
        ));
    }
    Value::Map(fields)
}

/// What a client needs from the metadata: the mapping to write requests with, and To.
pub fn client_mapping(meta: &Value) -> Result<(ObservationMapping, usize), WireError> {
    let field = |key: &str| {
        crate::msgpack::get(meta, key).ok_or_else(|| WireError::Key {
            key: key.into(),
            reason: "is missing from the server's metadata".into(),
        })
    };
    let number = |key: &str| -> Result<usize, WireError> {
        field(key)?
            .as_u64()
            .map(|n| n as usize)
            .ok_or_else(|| WireError::Key {
                key: key.into(),
                reason: "is not a number".into(),
            })
    };
    let list = |key: &str| -> Result<Vec<Value>, WireError> {
        field(key)?.as_array().cloned().ok_or_else(|| WireError::Key {
            key: key.into(),
            reason: "is not a list".into(),
        })
    };
    let cameras = list("cameras")?
        .iter()
        .filter_map(|v| v.as_str().map(str::to_string))
        .collect();
    let size: Vec<usize> = list("image_size")?
        .iter()
        .filter_map(|v| v.as_u64().map(|n| n as usize))
        .collect();
    let [h, w] = size[..] else {
        return Err(WireError::Key {
            key: "image_size".into(),
            reason: format!("is {size:?}, expected [H, W]"),
        });
    };
    let mapping = ObservationMapping {
        cameras,
        image_size: [h, w],
        stereo: field("stereo_pairs")?.as_bool().unwrap_or(false),
        // Servers from before depth policies send no `depth`: their policies read none.
        depth: crate::msgpack::get(meta, "depth")
            .and_then(Value::as_bool)
            .unwrap_or(false),
        state_dim: number("state_dim")?,
        training_cameras: match crate::msgpack::get(meta, "training_cameras") {
            None => Default::default(),
            Some(value) => value
                .as_str()
                .and_then(|json| serde_json::from_str(json).ok())
                .ok_or_else(|| WireError::Key {
                    key: "training_cameras".into(),
                    reason: "is not a stereo mapping as JSON".into(),
                })?,
        },
    };
    Ok((mapping, number("obs_steps")?))
}
