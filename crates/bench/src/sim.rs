//! `stereopolicy bench sim`: how fast the built-in benchmark runs on this machine, per task. Env
//! steps (physics for one control step plus both images of every view) and rendered stereo pairs
//! (observe() alone) per second, one worker; `collect` runs one per core.

use std::time::Instant;

use sp_sim::{Env, EnvConfig, RigConfig, TaskKind};

/// Rate of `f` over `seconds` of wall time (at least one call), in calls per second.
fn rate(seconds: f64, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    let start = Instant::now();
    let mut calls = 0u64;
    while calls == 0 || start.elapsed().as_secs_f64() < seconds {
        f()?;
        calls += 1;
    }
    Ok(calls as f64 / start.elapsed().as_secs_f64())
}

pub fn run(tasks: &[TaskKind], image_size: [usize; 2], wrist: bool, seconds: f64) -> anyhow::Result<()> {
    let env_config = |task: TaskKind| EnvConfig {
        rig: RigConfig {
            image_size,
            ..RigConfig::default()
        },
        wrist,
        ..EnvConfig::new(task)
    };
    let [h, w] = image_size;
    println!(
        "benchmark simulation: one worker, {h}x{w} images, views {:?}, expert actions, {seconds} s per measurement",
        env_config(TaskKind::Reach).views()
    );
    println!(
        "| task | env steps/s (physics + render) | stereo pairs/s (render only) | new episodes/s (compile + settle) |"
    );
    println!("|---|---|---|---|");
    for &task in tasks {
        let config = env_config(task);
        let mut env = Env::new(&config, 0)?;
        if !env.can_render() {
            anyhow::bail!("no EGL renderer on this machine: the benchmark renders every step");
        }
        // Steps are timed alone: a finished episode is replaced outside the clock.
        let (mut seed, mut stepping, mut steps) = (0, 0.0, 0u64);
        while steps == 0 || stepping < seconds {
            let action = env.expert_action();
            let start = Instant::now();
            let done = env.step(&action)?.done;
            stepping += start.elapsed().as_secs_f64();
            steps += 1;
            if done {
                seed += 1;
                env = Env::next(Some(env), &config, seed)?;
            }
        }
        let steps = steps as f64 / stepping;
        let views = config.views().len() as f64;
        let pairs = views * rate(seconds, || Ok(env.observe().map(drop)?))?;
        // As `collect` and `eval` reset: a new scene, the renderer kept.
        let mut slot = Some(env);
        let resets = rate(seconds, || {
            seed += 1;
            slot = Some(Env::next(slot.take(), &config, seed)?);
            Ok(())
        })?;
        println!("| {} | {steps:.0} | {pairs:.0} | {resets:.1} |", task.name());
    }
    aloha(seconds)
}

/// The ALOHA tasks' physics (gym-aloha's models: two ViperX arms, meshes): control steps/s with
/// the arms tracking a slow joint sine, physics steps/s, rendered stereo pairs/s on `top` (and
/// with the wrist pairs), and what 50 episodes of 400 steps cost.
fn aloha(seconds: f64) -> anyhow::Result<()> {
    use sp_sim::aloha::{AlohaEnv, AlohaTask};
    let mut rows = Vec::new();
    for task in AlohaTask::ALL {
        let mut env = match AlohaEnv::new(task, 0) {
            Ok(env) => env,
            Err(e) => {
                println!("\nALOHA: skipped ({e})");
                return Ok(());
            }
        };
        let start = env.qpos();
        let mut t = 0usize;
        let steps = rate(seconds, || {
            let phase = t as f32 * 0.02 * std::f32::consts::TAU * 0.5;
            let action: Vec<f32> = start
                .iter()
                .enumerate()
                .map(|(j, q)| q + 0.2 * (phase + j as f32).sin())
                .collect();
            t += 1;
            if env.step(&action)?.done {
                env.reset(t as u32);
            }
            Ok(())
        })?;
        // the stereo pair on `top`, at gym-aloha's 480x640 and at a quarter of it; then with the
        // wrist pairs (three pairs a step) at the quarter size
        let mut pairs = Vec::new();
        let sizes = [([480, 640], false), ([240, 320], false), ([240, 320], true)];
        for (size, wrist) in sizes {
            let views = sp_sim::aloha::cameras::stereo_views(wrist);
            let mut cameras = sp_sim::render::Cameras::new(env.data().model(), &views, size, false)?;
            if !cameras.can_render() {
                anyhow::bail!("no EGL renderer on this machine: the benchmark renders the ALOHA pair");
            }
            pairs.push(rate(seconds, || Ok(cameras.render(env.data_mut()).map(drop)?))?);
        }
        rows.push((task.name(), steps, steps * env.physics_per_step() as f64, pairs));
    }
    println!("\nALOHA (gym-aloha 0.1.5 models; the stereo pair on `top`, 8 cm)\n");
    println!(
        "| task | control steps/s (50 Hz, physics only) | physics steps/s | stereo pairs/s 480x640 | stereo pairs/s 240x320 | top + wrist pairs (3) per s, 240x320 | 50 episodes of 400 steps with the pair at 240x320, one worker |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (name, steps, physics, pairs) in rows {
        let per_step = 1.0 / steps + 1.0 / pairs[1];
        println!(
            "| {name} | {steps:.0} | {physics:.0} | {:.1} | {:.1} | {:.1} | {:.0} s |",
            pairs[0],
            pairs[1],
            pairs[2],
            50.0 * 400.0 * per_step
        );
    }
    Ok(())
}
