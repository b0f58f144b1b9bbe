//! NumPy arrays on the wire, as openpi's `msgpack_numpy` writes them.
//!
//! An array is a msgpack map `{b"__ndarray__": True, b"data": <C-order bytes>, b"dtype": "<f4",
//! b"shape": [..]}` and a NumPy scalar `{b"__npgeneric__": True, b"data": <value>, b"dtype": ..}`.
//! The four keys are msgpack BINARY, not strings: the Python decoder looks them up as `bytes`
//! and leaves a map with string keys undecoded. We write binary keys and, to be lenient, also
//! read string ones.

use rmpv::Value;

use crate::WireError;

/// Element types we read and write; `dtype.str` spellings of NumPy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    U8,
    I32,
    I64,
    F32,
    F64,
    Bool,
}

impl Dtype {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Self::U8 | Self::Bool => 1,
            Self::I32 | Self::F32 => 4,
            Self::I64 | Self::F64 => 8,
        }
    }

    /// NumPy's `dtype.str` of the little-endian type ("|u1" for bytes).
    pub fn numpy_str(self) -> &'static str {
        match self {
            Self::U8 => "|u1",
            Self::Bool => "|b1",
            Self::I32 => "<i4",
            Self::I64 => "<i8",
            Self::F32 => "<f4",
            Self::F64 => "<f8",
        }
    }

    /// Parses a `dtype.str`; returns the type and whether its bytes are big-endian.
    fn parse(s: &str) -> Option<(Self, bool)> {
        let (order, code) = s.split_at_checked(1)?;
        let big = match order {
            "<" | "|" | "=" => false,
            ">" => true,
            _ => return None,
        };
        let dtype = match code {
            "u1" => Self::U8,
            "b1" => Self::Bool,
            "i4" => Self::I32,
            "i8" => Self::I64,
            "f4" => Self::F32,
            "f8" => Self::F64,
            _ => return None,
        };
        Some((dtype, big && dtype.size() > 1))
    }
}

/// A dense C-order array: little-endian `data` of `shape.product()` elements.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

/// The largest size of one dimension accepted from the wire (an image side, a frame count, a
/// vector length): far above any camera, far below what overflows a size computation.
pub const MAX_DIM: usize = 1 << 16;

const NDARRAY: &[u8] = b"__ndarray__";
const NPGENERIC: &[u8] = b"__npgeneric__";

fn bin(key: &[u8]) -> Value {
    Value::Binary(key.to_vec())
}

/// The value under `key` (binary or string) of a msgpack map.
fn lookup<'a>(map: &'a [(Value, Value)], key: &[u8]) -> Option<&'a Value> {
    map.iter()
        .find(|(k, _)| match k {
            Value::Binary(b) => b.as_slice() == key,
            Value::String(s) => s.as_bytes() == key,
            _ => false,
        })
        .map(|(_, v)| v)
}

impl NdArray {
    pub fn from_f32(shape: Vec<usize>, values: &[f32]) -> Self {
        Self {
            dtype: Dtype::F32,
            shape,
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }

    pub fn from_u8(shape: Vec<usize>, values: Vec<u8>) -> Self {
        Self {
            dtype: Dtype::U8,
            shape,
            data: values,
        }
    }

    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The msgpack-numpy map, with binary keys.
    pub fn to_value(&self) -> Value {
        Value::Map(vec![
            (bin(NDARRAY), Value::Boolean(true)),
            (bin(b"data"), Value::Binary(self.data.clone())),
            (bin(b"dtype"), Value::from(self.dtype.numpy_str())),
            (
                bin(b"shape"),
                Value::Array(self.shape.iter().map(|&d| Value::from(d as u64)).collect()),
            ),
        ])
    }

    /// Reads an array or a NumPy scalar (as shape `[]`) from `value`; `Ok(None)` when the value
    /// is not an encoded array at all. `key` names the value in errors.
    pub fn from_value(value: &Value, key: &str) -> Result<Option<Self>, WireError> {
        let Value::Map(map) = value else {
            return Ok(None);
        };
        let bad = |reason: String| WireError::Array {
            key: key.to_string(),
            reason,
        };
        let dtype_of = || -> Result<(Dtype, bool), WireError> {
            let dtype = lookup(map, b"dtype")
                .and_then(Value::as_str)
                .ok_or_else(|| bad("has no string `dtype`".into()))?;
            Dtype::parse(dtype).ok_or_else(|| {
                bad(format!(
                    "has dtype {dtype:?}; supported: |u1 |b1 <i4 <i8 <f4 <f8 (either byte order)"
                ))
            })
        };
        if lookup(map, NDARRAY).is_some() {
            let (dtype, big_endian) = dtype_of()?;
            let Some(Value::Binary(data)) = lookup(map, b"data") else {
                return Err(bad("has no binary `data`".into()));
            };
            let shape = match lookup(map, b"shape") {
                Some(Value::Array(dims)) => dims
                    .iter()
                    .map(|d| d.as_u64().and_then(|d| usize::try_from(d).ok()))
                    .collect::<Option<Vec<usize>>>()
                    .ok_or_else(|| bad("has a `shape` that is not a list of sizes".into()))?,
                _ => return Err(bad("has no `shape` list".into())),
            };
            if let Some(d) = shape.iter().find(|&&d| d > MAX_DIM) {
                return Err(bad(format!(
                    "has a dimension of {d} in shape {shape:?}; at most {MAX_DIM} per dimension"
                )));
            }
            let expected = shape
                .iter()
                .try_fold(dtype.size(), |bytes, &d| bytes.checked_mul(d))
                .ok_or_else(|| bad(format!("has shape {shape:?}, whose size overflows")))?;
            if data.len() != expected {
                return Err(bad(format!(
                    "has {} data bytes; shape {shape:?} of {} needs {expected}",
                    data.len(),
                    dtype.numpy_str()
                )));
            }
            let mut data = data.clone();
            if big_endian {
                data.chunks_mut(dtype.size()).for_each(<[u8]>::reverse);
            }
            return Ok(Some(Self { dtype, shape, data }));
        }
        if lookup(map, NPGENERIC).is_some() {
            let (dtype, _) = dtype_of()?;
            let value = lookup(map, b"data").ok_or_else(|| bad("has no `data`".into()))?;
            let data = match (dtype, value) {
                (Dtype::F32, v) => (v.as_f64().ok_or_else(|| bad("data is not a number".into()))? as f32)
                    .to_le_bytes()
                    .to_vec(),
                (Dtype::F64, v) => v
                    .as_f64()
                    .ok_or_else(|| bad("data is not a number".into()))?
                    .to_le_bytes()
                    .to_vec(),
                (Dtype::Bool, Value::Boolean(b)) => vec![u8::from(*b)],
                (Dtype::U8, v) => vec![v.as_u64().ok_or_else(|| bad("data is not an integer".into()))? as u8],
                (Dtype::I32, v) => (v.as_i64().ok_or_else(|| bad("data is not an integer".into()))? as i32)
                    .to_le_bytes()
                    .to_vec(),
                (Dtype::I64, v) => v
                    .as_i64()
                    .ok_or_else(|| bad("data is not an integer".into()))?
                    .to_le_bytes()
                    .to_vec(),
                (Dtype::Bool, _) => return Err(bad("data is not a boolean".into())),
            };
            return Ok(Some(Self {
                dtype,
                shape: Vec::new(),
                data,
            }));
        }
        Ok(None)
    }

    /// The elements as f32 (floats and integers alike); `None` for bool and u8 arrays, which
    /// carry images and flags rather than quantities.
    pub fn to_f32(&self) -> Option<Vec<f32>> {
        let chunks = self.data.chunks_exact(self.dtype.size());
        Some(match self.dtype {
            Dtype::F32 => chunks
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F64 => chunks
                .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32)
                .collect(),
            Dtype::I32 => chunks
                .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32)
                .collect(),
            Dtype::I64 => chunks
                .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32)
                .collect(),
            Dtype::U8 | Dtype::Bool => return None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_written_as_binary() {
        let mut bytes = Vec::new();
        let value = NdArray::from_u8(vec![1], vec![7]).to_value();
        rmpv::encode::write_value(&mut bytes, &value).unwrap_or_default();
        // fixmap of 4, then bin8 of length 11: "__ndarray__"
        assert_eq!(&bytes[..3], &[0x84, 0xc4, 11]);
        assert_eq!(&bytes[3..14], b"__ndarray__");
    }

    #[test]
    fn big_endian_floats_are_swapped() -> Result<(), WireError> {
        let value = Value::Map(vec![
            (bin(NDARRAY), Value::Boolean(true)),
            (bin(b"data"), Value::Binary(1.5f32.to_be_bytes().to_vec())),
            (bin(b"dtype"), Value::from(">f4")),
            (bin(b"shape"), Value::Array(vec![Value::from(1)])),
        ]);
        let array = NdArray::from_value(&value, "x")?.ok_or(WireError::Message("not an array".into()))?;
        assert_eq!(array.to_f32(), Some(vec![1.5]));
        Ok(())
    }

    fn array(shape: &[u64], data: Vec<u8>) -> Value {
        Value::Map(vec![
            (bin(NDARRAY), Value::Boolean(true)),
            (bin(b"data"), Value::Binary(data)),
            (bin(b"dtype"), Value::from("|u1")),
            (
                bin(b"shape"),
                Value::Array(shape.iter().map(|&d| Value::from(d)).collect()),
            ),
        ])
    }

    /// Shapes whose element count wraps around in 64 bits, or whose dimensions no camera has,
    /// are refused by name before anything is allocated or indexed.
    #[test]
    fn overflowing_and_huge_shapes_are_refused_by_name() {
        for (shape, data) in [
            (vec![1 << 32, 1 << 32, 3], vec![]),
            (vec![1 << 16, 1 << 16, 1 << 16, 1 << 16, 3], vec![]),
            (vec![20, 922_337_203_685_477_581, 3], vec![0; 12]),
            (vec![u64::MAX, 2], vec![]),
            (vec![1 << 17, 1, 3], vec![0; 3 << 17]),
        ] {
            let err = NdArray::from_value(&array(&shape, data), "observation.images.front_left")
                .unwrap_err()
                .to_string();
            assert!(err.contains("observation.images.front_left"), "{err}");
            assert!(
                err.contains("overflows") || err.contains("per dimension"),
                "{err}"
            );
        }
        let fine = NdArray::from_value(&array(&[2, 2, 3], vec![0; 12]), "x").unwrap();
        assert_eq!(fine.map(|a| a.len()), Some(12));
    }

    #[test]
    fn a_short_buffer_is_refused_by_name() {
        let value = Value::Map(vec![
            (bin(NDARRAY), Value::Boolean(true)),
            (bin(b"data"), Value::Binary(vec![0; 5])),
            (bin(b"dtype"), Value::from("<f4")),
            (bin(b"shape"), Value::Array(vec![Value::from(2)])),
        ]);
        let error = NdArray::from_value(&value, "observation.state")
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("observation.state") && error.contains("needs 8"),
            "{error}"
        );
    }
}
