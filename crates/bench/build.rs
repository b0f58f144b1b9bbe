//! The simulation bench links MuJoCo: unit tests of this crate get the rpath to it.
fn main() {
    sp_mujoco_link::rpath();
}
