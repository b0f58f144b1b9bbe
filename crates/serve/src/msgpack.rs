//! Whole msgpack messages to and from bytes.

use rmpv::Value;

use crate::WireError;

/// One message: exactly one msgpack value, no trailing bytes.
pub fn decode(bytes: &[u8]) -> Result<Value, WireError> {
    let mut rest = bytes;
    let value = rmpv::decode::read_value(&mut rest).map_err(|e| WireError::Decode(e.to_string()))?;
    if !rest.is_empty() {
        return Err(WireError::Decode(format!(
            "{} bytes follow the first value",
            rest.len()
        )));
    }
    Ok(value)
}

pub fn encode(value: &Value) -> Vec<u8> {
    let mut bytes = Vec::new();
    // Writing into a Vec cannot fail.
    let _ = rmpv::encode::write_value(&mut bytes, value);
    bytes
}

/// The value under string key `key` of a msgpack map (`None` for a missing key or a non-map).
pub fn get<'a>(map: &'a Value, key: &str) -> Option<&'a Value> {
    map.as_map()?
        .iter()
        .find(|(k, _)| k.as_str() == Some(key))
        .map(|(_, v)| v)
}
