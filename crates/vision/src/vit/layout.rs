//! Each publisher's key names for the same Vision Transformer, as rewrites to our field paths
//! (which are facebookresearch/dinov2's), and how to tell them apart from a file's keys.

use serde::{Deserialize, Serialize};
use sp_weights::{Join, KeyMap};

use super::PositionResize;

/// Whose state dict a ViT file is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VitLayout {
    /// facebookresearch/dinov2 (`torch.hub`) and timm's `vit_*_dinov2`: `blocks.N.attn.qkv`.
    DinoV2Hub,
    /// Hugging Face `transformers` `Dinov2Model`: `encoder.layer.N.attention.attention.query`.
    DinoV2Hf,
    /// open_clip's `VisionTransformer` (alone or under `visual.` in a whole CLIP model).
    OpenClip,
    /// Hugging Face `SiglipVisionModel` (`vision_model.`; also the whole `SiglipModel`).
    SiglipHf,
}

impl VitLayout {
    pub const ALL: [Self; 4] = [Self::DinoV2Hub, Self::DinoV2Hf, Self::OpenClip, Self::SiglipHf];

    /// The layout whose first block's attention the keys contain.
    pub fn detect(keys: &[String]) -> Option<Self> {
        let has = |key: &str| keys.iter().any(|k| k == key);
        let has_any = |suffix: &str, prefixes: &[&str]| prefixes.iter().any(|p| has(&format!("{p}{suffix}")));
        if has("blocks.0.attn.qkv.weight") {
            Some(Self::DinoV2Hub)
        } else if has_any(
            "encoder.layer.0.attention.attention.query.weight",
            &["", "dinov2."],
        ) {
            Some(Self::DinoV2Hf)
        } else if has("visual.transformer.resblocks.0.attn.in_proj_weight")
            || (has("conv1.weight") && has("transformer.resblocks.0.attn.in_proj_weight"))
        {
            Some(Self::OpenClip)
        } else if has_any("encoder.layers.0.self_attn.q_proj.weight", &["", "vision_model."]) {
            Some(Self::SiglipHf)
        } else {
            None
        }
    }

    /// How the reference code of this layout resizes position embeddings.
    pub fn position_resize(self) -> PositionResize {
        match self {
            Self::DinoV2Hub => PositionResize::ScaleOffset(0.1),
            Self::DinoV2Hf | Self::OpenClip | Self::SiglipHf => PositionResize::ToSize,
        }
    }

    pub fn key_map(self) -> KeyMap<'static> {
        match self {
            Self::DinoV2Hub => KeyMap {
                ignored: &[r"^mask_token$"],
                squeeze: &[r"^(cls_token|pos_embed)$"],
                ..KeyMap::IDENTITY
            },
            Self::DinoV2Hf => KeyMap {
                tower: Some("dinov2."),
                joins: &[Join {
                    pattern: r"^encoder\.layer\.(\d+)\.attention\.attention\.(?P<part>query|key|value)\.(weight|bias)$",
                    order: &["query", "key", "value"],
                    into: "blocks.$1.attn.qkv.$3",
                }],
                squeeze: &[r"^embeddings\.(cls_token|position_embeddings)$"],
                rules: &[
                    (r"^embeddings\.cls_token$", "cls_token"),
                    (r"^embeddings\.position_embeddings$", "pos_embed"),
                    (
                        r"^embeddings\.patch_embeddings\.projection\.",
                        "patch_embed.proj.",
                    ),
                    (
                        r"^encoder\.layer\.(\d+)\.attention\.output\.dense\.",
                        "blocks.$1.attn.proj.",
                    ),
                    (
                        r"^encoder\.layer\.(\d+)\.layer_scale(\d)\.lambda1$",
                        "blocks.$1.ls$2.gamma",
                    ),
                    (r"^encoder\.layer\.(\d+)\.", "blocks.$1."),
                    (r"^layernorm\.", "norm."),
                ],
                ignored: &[r"^embeddings\.mask_token$", r"^classifier\."],
            },
            Self::OpenClip => KeyMap {
                tower: Some("visual."),
                rules: &[
                    (r"^conv1\.", "patch_embed.proj."),
                    (r"^class_embedding$", "cls_token"),
                    (r"^positional_embedding$", "pos_embed"),
                    (r"^ln_pre\.", "norm_pre."),
                    (r"^ln_post\.", "norm."),
                    (
                        r"^transformer\.resblocks\.(\d+)\.attn\.in_proj_(weight|bias)$",
                        "blocks.$1.attn.qkv.$2",
                    ),
                    (
                        r"^transformer\.resblocks\.(\d+)\.attn\.out_proj\.",
                        "blocks.$1.attn.proj.",
                    ),
                    (r"^transformer\.resblocks\.(\d+)\.ln_(\d)\.", "blocks.$1.norm$2."),
                    (
                        r"^transformer\.resblocks\.(\d+)\.mlp\.c_fc\.",
                        "blocks.$1.mlp.fc1.",
                    ),
                    (
                        r"^transformer\.resblocks\.(\d+)\.mlp\.c_proj\.",
                        "blocks.$1.mlp.fc2.",
                    ),
                ],
                // the projection to the joint embedding acts on the pooled token only
                ignored: &[r"^proj$"],
                ..KeyMap::IDENTITY
            },
            Self::SiglipHf => KeyMap {
                tower: Some("vision_model."),
                joins: &[Join {
                    pattern: r"^encoder\.layers\.(\d+)\.self_attn\.(?P<part>q|k|v)_proj\.(weight|bias)$",
                    order: &["q", "k", "v"],
                    into: "blocks.$1.attn.qkv.$3",
                }],
                rules: &[
                    (r"^embeddings\.patch_embedding\.", "patch_embed.proj."),
                    (r"^embeddings\.position_embedding\.weight$", "pos_embed"),
                    (
                        r"^encoder\.layers\.(\d+)\.self_attn\.out_proj\.",
                        "blocks.$1.attn.proj.",
                    ),
                    (r"^encoder\.layers\.(\d+)\.layer_norm(\d)\.", "blocks.$1.norm$2."),
                    (r"^encoder\.layers\.(\d+)\.mlp\.", "blocks.$1.mlp."),
                    (r"^post_layernorm\.", "norm."),
                ],
                // the attention-pooling head makes one vector; we read the patch tokens
                ignored: &[r"^head\."],
                ..KeyMap::IDENTITY
            },
        }
    }
}

impl std::fmt::Display for VitLayout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::DinoV2Hub => "facebookresearch/dinov2",
            Self::DinoV2Hf => "transformers Dinov2Model",
            Self::OpenClip => "open_clip VisionTransformer",
            Self::SiglipHf => "transformers SiglipVisionModel",
        })
    }
}
