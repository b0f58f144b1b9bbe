//! The feature keys of LeRobot datasets and of our stereo convention, in one place: every
//! reader, writer, server mapping and recorder spells a key through these.
//!
//! A stereo view `<view>` is two camera features, `observation.images.<view>_left` and
//! `observation.images.<view>_right`; a monocular camera is `observation.images.<camera>`;
//! depth aligned with the left camera is `observation.depth.<view>_left`.

use serde::{Deserialize, Serialize};

pub const IMAGE_PREFIX: &str = "observation.images.";
/// Depth streams: 16-bit PNG images of millimetres, shape [H, W, 1].
pub const DEPTH_PREFIX: &str = "observation.depth.";
pub const STATE: &str = "observation.state";
pub const ACTION: &str = "action";

/// One camera of a stereo pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// `left` / `right`, as key suffixes and MuJoCo camera names spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Left => "left",
            Self::Right => "right",
        }
    }

    /// The other camera of the pair.
    pub fn other(self) -> Self {
        match self {
            Self::Left => Self::Right,
            Self::Right => Self::Left,
        }
    }
}

/// `<view>_<side>`: the camera's name within its rig.
pub fn camera_name(view: &str, side: Side) -> String {
    format!("{view}_{}", side.name())
}

/// `observation.images.<view>_<side>`
pub fn image_key(view: &str, side: Side) -> String {
    format!("{IMAGE_PREFIX}{}", camera_name(view, side))
}

/// `observation.images.<camera>`: a monocular camera, or a side-by-side stereo frame.
pub fn camera_key(camera: &str) -> String {
    format!("{IMAGE_PREFIX}{camera}")
}

/// `observation.depth.<view>_left`: depth aligned with the left camera.
pub fn depth_key(view: &str) -> String {
    format!("{DEPTH_PREFIX}{}", camera_name(view, Side::Left))
}

/// The `<view>` of a left-camera key `observation.images.<view>_left`.
pub fn stereo_view(key: &str) -> Option<&str> {
    key.strip_prefix(IMAGE_PREFIX)?.strip_suffix("_left")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        assert_eq!(image_key("front", Side::Right), "observation.images.front_right");
        assert_eq!(depth_key("front"), "observation.depth.front_left");
        assert_eq!(stereo_view(&image_key("wrist", Side::Left)), Some("wrist"));
        assert_eq!(stereo_view(&image_key("wrist", Side::Right)), None);
        assert_eq!(stereo_view(STATE), None);
    }
}
