//! Points binaries and tests of this crate at the MuJoCo library that tools/setup_mujoco.sh
//! unpacked (rpath), and says how to get it when it is missing.
fn main() {
    sp_mujoco_link::rpath();
}
