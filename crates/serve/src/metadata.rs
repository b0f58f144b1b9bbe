//! What the server tells a client on connect (the openpi metadata frame).

use rmpv::Value;
use sp_policy::DiffusionPolicy;

use crate::mapping::{ObservationMapping, STATE_KEY};

/// The metadata map: policy name and variant, dimensions, horizon, the scheduler, the request
/// keys to send with image sizes, and the full policy configuration as JSON.
pub fn metadata(policy: &DiffusionPolicy, mapping: &ObservationMapping) -> Value {
    let config = policy.config();
    let s = |v: &str| Value::from(v);
    let n = |v: usize| Value::from(v as u64);
    let [h, w] = mapping.image_size;
    let scheduler = format!(
        "{:?}-{}",
        config.scheduler.kind, config.scheduler.inference_steps
    )
    .to_lowercase();
    Value::Map(vec![
        (s("policy"), s("stereopolicy")),
        (s("variant"), s(&format!("{:?}", policy.variant()).to_lowercase())),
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
        (
            s("config"),
            s(&serde_json::to_string(config).unwrap_or_default()),
        ),
    ])
}
