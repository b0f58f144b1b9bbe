//! Stereo pairs in other people's datasets. LeRobot has no notion of stereo, and "left/right" in
//! a key can as well mean two wrist cameras, so pairs are never guessed from names: a mapping
//! names them, view by view, and the dataset is read as if it were written in our convention
//! (`observation.images.<view>_left` / `_right`). A side-by-side frame (both images in one, left
//! half first) is split at half width. A view given `left` alone is one camera (`<view>_left`
//! without `_right`): what a monocular baseline reads, e.g. RGB-DP on LeRobot's own
//! `observation.images.top` of the ALOHA datasets. Calibration comes from the feature's
//! `info.stereo` when the dataset has it, else from the mapping; without either the pair is
//! uncalibrated (methods that need the rig's geometry say so).
//!
//! In a recipe file, one table per view:
//!
//! ```toml
//! [stereo.head]
//! left = "observation.images.cam_left_high"
//! right = "observation.images.cam_right_high"
//! baseline_m = 0.06                       # optional
//! intrinsics = [380.0, 380.0, 320.0, 240.0] # optional: fx, fy, cx, cy of each camera
//! ```
//!
//! or on the command line, `--stereo view=head,left=...,right=...` (`view` defaults to `front`),
//! `--stereo side-by-side=observation.images.head`, `--stereo view=top,left=observation.images.top`
//! (one camera).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::lerobot::Side;
use crate::lerobot::keys::image_key;
use crate::{CameraSpec, DataError, Episode, Image, StereoCalibration};

/// How one view's pair is stored in the source dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StereoSource {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub left: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub right: Option<String>,
    /// One camera feature holding left and right side by side.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub side_by_side: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_m: Option<f64>,
    /// fx, fy, cx, cy in pixels of each (split) camera.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<[f64; 4]>,
}

/// Stereo views by name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct StereoMapping(pub BTreeMap<String, StereoSource>);

/// Where a view's images come from.
enum Frames<'a> {
    Pair {
        left: &'a str,
        right: &'a str,
    },
    SideBySide(&'a str),
    /// One camera: the view's left image, no right.
    Single(&'a str),
}

impl StereoSource {
    fn frames(&self, view: &str) -> Result<Frames<'_>, String> {
        match (&self.left, &self.right, &self.side_by_side) {
            (Some(left), Some(right), None) => Ok(Frames::Pair { left, right }),
            (None, None, Some(key)) => Ok(Frames::SideBySide(key)),
            (Some(_), None, None) if self.baseline_m.is_some() => Err(format!(
                "stereo view `{view}`: `left` alone is one camera, which has no `baseline_m`"
            )),
            (Some(left), None, None) => Ok(Frames::Single(left)),
            _ => {
                let given: Vec<&str> = [
                    ("left", &self.left),
                    ("right", &self.right),
                    ("side-by-side", &self.side_by_side),
                ]
                .into_iter()
                .filter_map(|(name, key)| key.as_ref().map(|_| name))
                .collect();
                Err(format!(
                    "stereo view `{view}`: give `left` and `right`, `side-by-side`, or `left` alone (one camera); got {given:?}"
                ))
            }
        }
    }
}

impl StereoMapping {
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The mapping of `--stereo` flags, one per view ([`Self::add_flag`]).
    pub fn from_flags(flags: &[String]) -> Result<Self, String> {
        let mut mapping = Self::default();
        for flag in flags {
            mapping.add_flag(flag)?;
        }
        Ok(mapping)
    }

    /// Adds one `--stereo` flag: `key=value` pairs separated by commas, keys `view` (default
    /// `front`), `left`, `right`, `side-by-side`, `baseline_m`, `intrinsics` (`fx:fy:cx:cy`).
    pub fn add_flag(&mut self, flag: &str) -> Result<(), String> {
        let mut view = "front".to_string();
        let mut source = StereoSource {
            left: None,
            right: None,
            side_by_side: None,
            baseline_m: None,
            intrinsics: None,
        };
        for part in flag.split(',').filter(|p| !p.is_empty()) {
            let (key, value) = part
                .split_once('=')
                .ok_or_else(|| format!("--stereo {flag:?}: `{part}` is not key=value"))?;
            let number = |v: &str| {
                v.parse::<f64>()
                    .map_err(|_| format!("--stereo {flag:?}: `{v}` is not a number"))
            };
            match key {
                "view" => view = value.to_string(),
                "left" => source.left = Some(value.to_string()),
                "right" => source.right = Some(value.to_string()),
                "side-by-side" | "side_by_side" => source.side_by_side = Some(value.to_string()),
                "baseline_m" | "baseline" => source.baseline_m = Some(number(value)?),
                "intrinsics" => {
                    let values = value.split(':').map(number).collect::<Result<Vec<_>, _>>()?;
                    source.intrinsics = Some(
                        values
                            .try_into()
                            .map_err(|_| format!("--stereo {flag:?}: intrinsics are fx:fy:cx:cy"))?,
                    );
                }
                other => {
                    return Err(format!(
                        "--stereo {flag:?}: unknown key `{other}` (view, left, right, side-by-side, baseline_m, intrinsics)"
                    ));
                }
            }
        }
        source.frames(&view)?;
        if self.0.insert(view.clone(), source).is_some() {
            return Err(format!("--stereo: view `{view}` is given twice"));
        }
        Ok(())
    }

    /// The source camera keys to read, in view order.
    pub fn source_keys(&self) -> Result<Vec<String>, String> {
        let mut keys = Vec::new();
        for (view, source) in &self.0 {
            match source.frames(view)? {
                Frames::Pair { left, right } => keys.extend([left.to_string(), right.to_string()]),
                Frames::SideBySide(key) | Frames::Single(key) => keys.push(key.to_string()),
            }
        }
        if let Some(key) = keys
            .iter()
            .enumerate()
            .find_map(|(i, k)| keys[..i].contains(k).then_some(k))
        {
            return Err(format!(
                "stereo mapping names `{key}` twice: each camera feature is one image of one pair"
            ));
        }
        Ok(keys)
    }

    /// Rewrites `cameras` (read in [`Self::source_keys`] order) and every frame's images into
    /// the mapped views' `<view>_left` / `_right` cameras (`_left` alone for a one-camera view).
    pub fn apply(&self, cameras: &mut Vec<CameraSpec>, episodes: &mut [Episode]) -> Result<(), DataError> {
        let mut mapped = Vec::new();
        // (source camera index, left half / right half / whole) for each mapped camera.
        let mut picks: Vec<(usize, Half)> = Vec::new();
        let index = |key: &str| {
            cameras.iter().position(|c| c.key == key).ok_or_else(|| {
                DataError::Invalid(format!(
                    "stereo mapping names `{key}`, which is not an RGB camera of the dataset"
                ))
            })
        };
        for (view, source) in &self.0 {
            let frames = source.frames(view).map_err(DataError::Invalid)?;
            // (camera index, part of its frame) of the view's left and, for a pair, right image
            let (sides, size): (Vec<(usize, Half)>, [usize; 2]) = match frames {
                Frames::Pair { left, right } => {
                    let (l, r) = (index(left)?, index(right)?);
                    if cameras[l].size != cameras[r].size {
                        return Err(DataError::Invalid(format!(
                            "stereo view `{view}`: `{left}` is {:?} and `{right}` is {:?}; a pair's images must be the same size",
                            cameras[l].size, cameras[r].size
                        )));
                    }
                    (vec![(l, Half::Whole), (r, Half::Whole)], cameras[l].size)
                }
                Frames::SideBySide(key) => {
                    let i = index(key)?;
                    let [h, w] = cameras[i].size;
                    if w % 2 != 0 || w == 0 {
                        return Err(DataError::Invalid(format!(
                            "stereo view `{view}`: side-by-side frames of `{key}` are {w} wide, not an even width"
                        )));
                    }
                    (vec![(i, Half::Left), (i, Half::Right)], [h, w / 2])
                }
                Frames::Single(key) => {
                    let i = index(key)?;
                    (vec![(i, Half::Whole)], cameras[i].size)
                }
            };
            for (side, pick) in [Side::Left, Side::Right].into_iter().zip(sides) {
                let found = cameras[pick.0].calibration.clone();
                let calibration = found.or_else(|| given_calibration(view, side, source));
                mapped.push(CameraSpec {
                    key: image_key(view, side),
                    size,
                    calibration,
                    storage: cameras[pick.0].storage,
                });
                picks.push(pick);
            }
        }
        for episode in episodes.iter_mut() {
            for frame in &mut episode.frames {
                frame.images = picks.iter().map(|&(i, half)| half.of(&frame.images[i])).collect();
            }
        }
        *cameras = mapped;
        Ok(())
    }
}

#[derive(Debug, Clone, Copy)]
enum Half {
    Whole,
    Left,
    Right,
}

impl Half {
    fn of(self, image: &Image) -> Image {
        let half = image.width / 2;
        let (from, width) = match self {
            Self::Whole => return image.clone(),
            Self::Left => (0, half),
            Self::Right => (half, half),
        };
        let mut rgb = Vec::with_capacity(image.height * width * 3);
        for row in image.rgb.chunks_exact(image.width * 3) {
            rgb.extend_from_slice(&row[from * 3..(from + width) * 3]);
        }
        Image {
            width,
            height: image.height,
            rgb,
        }
    }
}

/// The calibration a mapping gives for one camera (both baseline and intrinsics needed).
fn given_calibration(view: &str, side: Side, source: &StereoSource) -> Option<StereoCalibration> {
    let (baseline_m, intrinsics) = (source.baseline_m?, source.intrinsics?);
    let mut left_from_right = [[0.0; 4]; 4];
    for (i, row) in left_from_right.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    left_from_right[0][3] = baseline_m;
    Some(StereoCalibration {
        view: view.to_string(),
        side,
        pair: image_key(view, side.other()),
        baseline_m,
        intrinsics,
        left_from_right,
        world_from_camera: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Frame;

    fn image(width: usize, height: usize, seed: u8) -> Image {
        Image {
            width,
            height,
            rgb: (0..width * height * 3)
                .map(|i| (i as u8).wrapping_mul(seed))
                .collect(),
        }
    }

    /// An episode of one frame holding `images`.
    fn one_frame(images: Vec<Image>) -> Vec<Episode> {
        vec![Episode {
            task: "t".into(),
            frames: vec![Frame {
                images,
                depths: Vec::new(),
                state: Vec::new(),
                action: Vec::new(),
                timestamp: 0.0,
            }],
        }]
    }

    fn camera(key: &str, size: [usize; 2]) -> CameraSpec {
        CameraSpec {
            key: key.into(),
            size,
            calibration: None,
            storage: Default::default(),
        }
    }

    #[test]
    fn flags_name_pairs_and_bad_flags_are_refused() {
        let mut m = StereoMapping::default();
        m.add_flag("left=observation.images.cam_left_high,right=observation.images.cam_right_high,baseline_m=0.06,intrinsics=300:300:160:120")
            .expect("pair");
        m.add_flag("view=head,side-by-side=observation.images.head")
            .expect("side by side");
        assert_eq!(
            m.source_keys().expect("keys"),
            [
                "observation.images.cam_left_high",
                "observation.images.cam_right_high",
                "observation.images.head"
            ]
        );
        assert!(
            m.add_flag("right=a")
                .unwrap_err()
                .contains("give `left` and `right`")
        );
        assert!(
            m.add_flag("view=top,left=a,baseline_m=0.1")
                .unwrap_err()
                .contains("one camera, which has no `baseline_m`")
        );
        assert!(
            m.add_flag("left=a,right=b")
                .unwrap_err()
                .contains("view `front` is given twice")
        );
        assert!(
            m.add_flag("view=x,left=a,right=b,fx=3")
                .unwrap_err()
                .contains("unknown key `fx`")
        );
        let mut twice = StereoMapping::default();
        twice.add_flag("left=a,right=a").expect("parsed");
        assert!(twice.source_keys().unwrap_err().contains("names `a` twice"));
    }

    #[test]
    fn a_pair_of_two_sizes_or_a_key_that_is_no_camera_is_refused() {
        let mut m = StereoMapping::default();
        m.add_flag("left=observation.images.l,right=observation.images.r")
            .expect("pair");
        let mut sizes = vec![
            camera("observation.images.l", [2, 3]),
            camera("observation.images.r", [4, 6]),
        ];
        let e = m.apply(&mut sizes, &mut []).unwrap_err().to_string();
        assert!(e.contains("must be the same size"), "{e}");
        let mut missing = vec![camera("observation.images.l", [2, 3])];
        let e = m.apply(&mut missing, &mut []).unwrap_err().to_string();
        assert!(
            e.contains("`observation.images.r`, which is not an RGB camera"),
            "{e}"
        );
    }

    /// LeRobot's ALOHA datasets: `top` read as the one camera of view `top`, the stereo pair
    /// beside it left out.
    #[test]
    fn a_left_camera_alone_is_a_view_of_one_camera() {
        let mut m = StereoMapping::default();
        m.add_flag("view=top,left=observation.images.top")
            .expect("one camera");
        assert_eq!(m.source_keys().expect("keys"), ["observation.images.top"]);
        let mut cameras = vec![
            camera("observation.images.top", [2, 3]),
            camera("observation.images.top_left", [2, 3]),
        ];
        let (top, pair_left) = (image(3, 2, 3), image(3, 2, 5));
        let mut episodes = one_frame(vec![top.clone(), pair_left]);
        m.apply(&mut cameras, &mut episodes).expect("apply");
        let keys: Vec<&str> = cameras.iter().map(|c| c.key.as_str()).collect();
        assert_eq!(keys, ["observation.images.top_left"]);
        assert_eq!(episodes[0].frames[0].images, [top]);
    }

    #[test]
    fn pairs_are_renamed_and_side_by_side_frames_split_at_half_width() {
        let mut m = StereoMapping::default();
        m.add_flag("view=front,left=observation.images.l,right=observation.images.r,baseline_m=0.05,intrinsics=1:1:0:0")
            .expect("pair");
        m.add_flag("view=head,side-by-side=observation.images.sbs")
            .expect("sbs");
        // Source order follows the views' names: front's two cameras, then head's one.
        let mut cameras = vec![
            camera("observation.images.l", [2, 3]),
            camera("observation.images.r", [2, 3]),
            camera("observation.images.sbs", [2, 8]),
        ];
        let (l, r, sbs) = (image(3, 2, 3), image(3, 2, 5), image(8, 2, 7));
        let mut episodes = one_frame(vec![l.clone(), r.clone(), sbs.clone()]);
        m.apply(&mut cameras, &mut episodes).expect("apply");
        let keys: Vec<&str> = cameras.iter().map(|c| c.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "observation.images.front_left",
                "observation.images.front_right",
                "observation.images.head_left",
                "observation.images.head_right"
            ]
        );
        assert_eq!(cameras[2].size, [2, 4]);
        assert_eq!(cameras[1].calibration.as_ref().map(|c| c.baseline_m), Some(0.05));
        assert!(
            cameras[2].calibration.is_none(),
            "no calibration given: uncalibrated"
        );
        let images = &episodes[0].frames[0].images;
        assert_eq!((&images[0], &images[1]), (&l, &r));
        // Row 0 of the side-by-side frame: pixels 0..4 left, 4..8 right.
        assert_eq!(images[2].rgb[..12], sbs.rgb[..12]);
        assert_eq!(images[3].rgb[..12], sbs.rgb[12..24]);
        assert_eq!(images[3].rgb[12..24], sbs.rgb[36..48]);
    }
}
