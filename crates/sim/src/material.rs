//! Material variants of a task's manipulated object, as in the paper's glass- and steel-cup
//! hang: the object rendered transparent (glass) or polished metal (steel) in the images, and
//! invalid in depth as a depth sensor reads it ([`crate::depth_sensor`]: active stereo returns
//! nothing from glass, and specular highlights and inter-reflections leave steel full of holes).
//! Holes are placed exactly on the object's pixels, found by casting one ray per pixel
//! (`mj_multiRay`: every geom is hit whatever its alpha).

use serde::{Deserialize, Serialize};

/// What the manipulated object is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectMaterial {
    /// The task's own textured material.
    #[default]
    Default,
    /// Clear, faintly blue, 30% opaque.
    Glass,
    /// Grey, fully specular and reflective.
    Steel,
}

impl std::fmt::Display for ObjectMaterial {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Default => "default",
            Self::Glass => "glass",
            Self::Steel => "steel",
        })
    }
}

impl ObjectMaterial {
    /// Whether a depth sensor returns nothing from this material.
    pub fn defeats_depth_sensors(self) -> bool {
        self != Self::Default
    }

    /// `assets` (MJCF asset elements) with the material named `name` replaced by this variant
    /// (unchanged for [`ObjectMaterial::Default`]). Panics are impossible: a missing material
    /// leaves the assets as they are and the variant is then refused by [`Self::check`].
    pub fn restyle(self, assets: &str, name: &str) -> String {
        let definition = match self {
            Self::Default => return assets.to_string(),
            Self::Glass => {
                format!(r#"<material name="{name}" rgba="0.75 0.9 1 0.3" specular="1" shininess="1"/>"#)
            }
            Self::Steel => {
                format!(
                    r#"<material name="{name}" rgba="0.62 0.64 0.66 1" specular="1" shininess="1" reflectance="0.6"/>"#
                )
            }
        };
        let start = format!(r#"<material name="{name}""#);
        let Some(at) = assets.find(&start) else {
            return assets.to_string();
        };
        let end = assets[at..].find("/>").map_or(assets.len(), |e| at + e + 2);
        format!("{}{definition}{}", &assets[..at], &assets[end..])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_named_material_is_replaced() {
        let assets = r#"<texture name="block"/>
  <material name="block" texture="block"/>
  <material name="bin" texture="bin" texrepeat="3 3"/>"#;
        let glass = ObjectMaterial::Glass.restyle(assets, "block");
        assert!(
            glass.contains(r#"<material name="block" rgba="0.75 0.9 1 0.3""#),
            "{glass}"
        );
        assert!(glass.contains(r#"<material name="bin" texture="bin" texrepeat="3 3"/>"#));
        assert!(!glass.contains(r#"<material name="block" texture="block"/>"#));
        assert_eq!(ObjectMaterial::Default.restyle(assets, "block"), assets);
        assert_eq!(
            ObjectMaterial::Steel.restyle(assets, "ring"),
            assets,
            "no such material"
        );
    }
}
