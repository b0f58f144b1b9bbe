//! For tests that render: on a machine without EGL they fail, naming the fix, unless
//! `STEREOPOLICY_SKIP_WITHOUT_EGL=1` says that skipping is fine (a developer's machine without
//! the Mesa packages). CI never sets it, so a missing renderer cannot pass as green.

use crate::Env;

/// The variable that allows a rendering test to skip.
pub const SKIP_WITHOUT_EGL: &str = "STEREOPOLICY_SKIP_WITHOUT_EGL";

/// True when `env` renders. Otherwise false (the test returns early) if the variable allows a
/// skip, and a panic that names the packages to install if it does not.
pub fn renders_or_skip(env: &Env) -> bool {
    if env.can_render() {
        return true;
    }
    if std::env::var(SKIP_WITHOUT_EGL).is_ok_and(|v| v == "1") {
        eprintln!("SKIPPED: no EGL renderer on this machine ({SKIP_WITHOUT_EGL}=1)");
        return false;
    }
    panic!(
        "no EGL renderer on this machine: install libegl1 libegl-mesa0 libgl1-mesa-dri \
         (tools/setup.sh does), or set {SKIP_WITHOUT_EGL}=1 to skip rendering tests"
    );
}
