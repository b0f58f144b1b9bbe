//! Tensor rewrites that key renames cannot express, applied to the checkpoint before loading:
//! tensors a publisher stores apart that our module holds as one (Hugging Face's separate
//! query, key and value projections into one `qkv`), and leading unit dimensions that one
//! publisher keeps and another does not (`cls_token` (1, 1, d) vs `class_embedding` (d)).

use std::borrow::Cow;
use std::collections::BTreeMap;

use safetensors::SafeTensors;
use safetensors::tensor::{Dtype, TensorView};

/// Joins the tensors whose keys match `pattern` into one, along dimension 0, in the order of
/// `order`. The pattern's named group `part` tells the parts apart; the joined tensor takes the
/// key `into` (the pattern's other groups as `$1`, `$2`, ...; renames apply to it afterwards).
///
/// `Join { pattern: r"^(.+)\.(?P<part>query|key|value)\.(weight|bias)$", order: &["query",
/// "key", "value"], into: "$1.qkv.$3" }` joins `a.query.weight`, `a.key.weight`,
/// `a.value.weight` into `a.qkv.weight`.
#[derive(Debug, Clone, Copy)]
pub struct Join<'a> {
    pub pattern: &'a str,
    pub order: &'a [&'a str],
    pub into: &'a str,
}

struct Owned {
    dtype: Dtype,
    shape: Vec<usize>,
    data: Vec<u8>,
}

/// The checkpoint with only the `tower`'s keys (if it has any), `joins` applied and the leading unit dimensions of keys matching
/// `squeeze` removed, as safetensors bytes; an error names the key that does not fit.
pub(crate) fn rewrite(
    bytes: &[u8],
    tower: Option<&str>,
    joins: &[Join<'_>],
    squeeze: &[regex::Regex],
) -> Result<Vec<u8>, String> {
    let file = SafeTensors::deserialize(bytes).map_err(|e| format!("not a safetensors file: {e}"))?;
    let mut entries = file.tensors();
    if let Some(tower) = tower.filter(|t| entries.iter().any(|(key, _)| key.starts_with(t))) {
        entries = entries
            .into_iter()
            .filter_map(|(key, view)| Some((key.strip_prefix(tower)?.to_string(), view)))
            .collect();
    }
    let mut tensors: BTreeMap<String, Owned> = BTreeMap::new();
    // joined key -> (part name -> source key)
    let mut groups: BTreeMap<String, (usize, BTreeMap<String, String>)> = BTreeMap::new();
    let patterns = joins
        .iter()
        .map(|j| regex::Regex::new(j.pattern).map_err(|e| format!("bad join pattern: {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    for (key, view) in entries {
        let matched = patterns
            .iter()
            .enumerate()
            .find_map(|(i, re)| re.captures(&key).map(|c| (i, c)));
        if let Some((i, caps)) = matched {
            let part = caps
                .name("part")
                .ok_or_else(|| format!("join pattern {} has no group named `part`", joins[i].pattern))?
                .as_str()
                .to_string();
            let mut into = String::new();
            caps.expand(joins[i].into, &mut into);
            groups
                .entry(into)
                .or_insert_with(|| (i, BTreeMap::new()))
                .1
                .insert(part, key.clone());
        }
        tensors.insert(
            key,
            Owned {
                dtype: view.dtype(),
                shape: view.shape().to_vec(),
                data: view.data().to_vec(),
            },
        );
    }
    for (into, (i, parts)) in groups {
        let order = joins[i].order;
        let mut joined: Option<Owned> = None;
        for name in order {
            let key = parts.get(*name).ok_or_else(|| {
                format!(
                    "`{into}` needs the part `{name}`, which is missing (found {:?})",
                    parts.values().collect::<Vec<_>>()
                )
            })?;
            let part = tensors
                .remove(key)
                .unwrap_or_else(|| unreachable!("{key} was read above"));
            joined = Some(match joined {
                None => part,
                Some(mut acc) => {
                    if acc.dtype != part.dtype || acc.shape[1..] != part.shape[1..] {
                        return Err(format!(
                            "cannot join `{key}` ({:?} {:?}) to the parts before it ({:?} {:?})",
                            part.dtype, part.shape, acc.dtype, acc.shape
                        ));
                    }
                    acc.shape[0] += part.shape[0];
                    acc.data.extend_from_slice(&part.data);
                    acc
                }
            });
        }
        if let Some(joined) = joined {
            tensors.insert(into, joined);
        }
    }
    for (key, tensor) in tensors.iter_mut() {
        if squeeze.iter().any(|re| re.is_match(key)) {
            while tensor.shape.len() > 1 && tensor.shape[0] == 1 {
                tensor.shape.remove(0);
            }
        }
    }
    let views = tensors
        .iter()
        .map(|(key, t)| {
            TensorView::new(t.dtype, t.shape.clone(), &t.data)
                .map(|view| (key.clone(), view))
                .map_err(|e| format!("`{key}`: {e}"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    safetensors::serialize(views, None).map_err(|e| format!("rewriting the checkpoint: {e}"))
}

/// The bytes of `source`, read once.
pub(crate) fn source_bytes(source: &crate::WeightSource) -> Result<Cow<'_, [u8]>, String> {
    match source {
        crate::WeightSource::File(path) => std::fs::read(path)
            .map(Cow::Owned)
            .map_err(|e| format!("reading: {e}")),
        crate::WeightSource::Bytes(bytes) => Ok(Cow::Borrowed(bytes)),
    }
}
