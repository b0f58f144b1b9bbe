//! Offscreen rendering of the stereo cameras (EGL; Mesa's llvmpipe on CPU-only machines), and
//! depth and segmentation by ray casting (`mj_multiRay`), which is also the fallback when EGL is
//! missing.

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;

use sp_data::lerobot::Side;
use sp_data::lerobot::keys::camera_name;

use crate::rig::StereoPair;
use crate::{Data, SimError};

pub use sp_data::Image;

/// One stereo view at one instant. Depth (left camera, z-depth in metres) when asked for.
#[derive(Debug, Clone)]
pub struct StereoFrame {
    pub left: Image,
    pub right: Image,
    pub depth: Option<Vec<f32>>,
}

/// The renderer and the camera ids of each stereo view.
pub struct Cameras {
    renderer: Option<MjRenderer>,
    /// (left id, right id) per view.
    ids: Vec<(usize, usize)>,
    size: [usize; 2],
    depth: bool,
}

impl std::fmt::Debug for Cameras {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cameras")
            .field("ids", &self.ids)
            .field("size", &self.size)
            .finish()
    }
}

/// Written while a GL context is created or destroyed, read while one renders. Creating a
/// MuJoCo render context (re)loads process-wide GL function pointers, so a thread rendering at
/// that moment can call through a half-loaded table: the sim tests, which open renderers while
/// others render, died with SIGSEGV about one run in four without this. Renderers still render
/// in parallel with each other.
static GL: std::sync::RwLock<()> = std::sync::RwLock::new(());

/// Points EGL at Mesa unless the user chose a vendor, so pixels are the same on machines with
/// and without a GPU. Runs once, before this process's first EGL call.
fn prefer_mesa() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    const MESA: &str = "/usr/share/glvnd/egl_vendor.d/50_mesa.json";
    ONCE.call_once(|| {
        if std::env::var_os("__EGL_VENDOR_LIBRARY_FILENAMES").is_none() && std::path::Path::new(MESA).exists()
        {
            // `set_var` is unsafe in edition 2024 because another thread may read the
            // environment at the same time. Every renderer is created after this `call_once`
            // returns, so no EGL or Mesa code (which reads the environment) runs yet.
            #[allow(unsafe_code)]
            unsafe {
                std::env::set_var("__EGL_VENDOR_LIBRARY_FILENAMES", MESA);
            }
        }
    });
}

impl Drop for Cameras {
    fn drop(&mut self) {
        let _destroying = GL.write().unwrap_or_else(|p| p.into_inner());
        drop(self.renderer.take());
    }
}

impl Cameras {
    /// `views`: camera name prefixes (`<view>_left`, `<view>_right`). Without EGL the renderer is
    /// absent and [`Cameras::render`] fails with [`SimError::NoRenderer`].
    pub fn new(model: &MjModel, views: &[&str], size: [usize; 2], depth: bool) -> Result<Self, SimError> {
        let id = |name: String| {
            model
                .name_to_id(MjtObjBase::mjOBJ_CAMERA, &name)
                .ok_or(SimError::MissingCamera(name))
        };
        let ids = views
            .iter()
            .map(|v| Ok((id(camera_name(v, Side::Left))?, id(camera_name(v, Side::Right))?)))
            .collect::<Result<Vec<_>, SimError>>()?;
        prefer_mesa();
        let renderer = {
            let _creating = GL.write().unwrap_or_else(|p| p.into_inner());
            MjRenderer::builder()
                .width(size[1] as u32)
                .height(size[0] as u32)
                .rgb(true)
                .depth(depth)
                .build(model)
                .ok()
        };
        Ok(Self {
            renderer,
            ids,
            size,
            depth,
        })
    }

    /// Whether images can be rendered (EGL found).
    pub fn can_render(&self) -> bool {
        self.renderer.is_some()
    }

    /// Every view's pair at the data's current state.
    pub fn render(&mut self, data: &mut Data) -> Result<Vec<StereoFrame>, SimError> {
        let ids = self.ids.clone();
        ids.iter()
            .map(|&(l, r)| {
                let (left, depth) = self.shoot(data, l, self.depth)?;
                let (right, _) = self.shoot(data, r, false)?;
                Ok(StereoFrame { left, right, depth })
            })
            .collect()
    }

    /// One image of the camera named `name` (any camera of the model, at this renderer's size).
    pub fn render_camera(&mut self, data: &mut Data, name: &str) -> Result<Image, SimError> {
        let id = data
            .model()
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, name)
            .ok_or_else(|| SimError::MissingCamera(name.to_string()))?;
        Ok(self.shoot(data, id, false)?.0)
    }

    /// Camera `camera`'s RGB image (and z-depth when `depth`).
    fn shoot(
        &mut self,
        data: &mut Data,
        camera: usize,
        depth: bool,
    ) -> Result<(Image, Option<Vec<f32>>), SimError> {
        let _rendering = GL.read().unwrap_or_else(|p| p.into_inner());
        let renderer = self.renderer.as_mut().ok_or(SimError::NoRenderer)?;
        let [h, w] = self.size;
        renderer.set_camera(MjvCamera::new_fixed(camera));
        renderer
            .sync_data(data)
            .map_err(|e| SimError::Render(e.to_string()))?;
        renderer.render().map_err(|e| SimError::Render(e.to_string()))?;
        let rgb = renderer.rgb_flat().ok_or(SimError::NoRenderer)?.to_vec();
        let depth = depth
            .then(|| renderer.depth_flat().map(<[f32]>::to_vec))
            .flatten();
        Ok((
            Image {
                width: w,
                height: h,
                rgb,
            },
            depth,
        ))
    }
}

/// Z-depth (metres; `f32::INFINITY` where nothing is hit) and geom id (-1: none) per pixel of
/// the left camera of `pair`, by casting one ray per pixel centre.
pub fn ray_depth_and_segmentation(data: &mut Data, pair: &StereoPair) -> (Vec<f32>, Vec<i32>) {
    let k = pair.intrinsics;
    let directions: Vec<[f64; 3]> = (0..k.height)
        .flat_map(|v| (0..k.width).map(move |u| (u, v)))
        .map(|(u, v)| pair.left.ray(&k, u as f64 + 0.5, v as f64 + 0.5))
        .collect();
    // Directions have unit length along the optical axis, so distances are z-depths.
    let (geoms, distances) = data.multi_ray(&pair.left.position, &directions, None, true, None, 1e3, None);
    let depth = geoms
        .iter()
        .zip(&distances)
        .map(|(g, &d)| {
            if g.is_some() && d >= 0.0 {
                d as f32
            } else {
                f32::INFINITY
            }
        })
        .collect();
    let segmentation = geoms.iter().map(|g| g.map_or(-1, |g| g as i32)).collect();
    (depth, segmentation)
}
