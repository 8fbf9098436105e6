//! Watching a trained policy: `num_envs` envs run it deterministically for a while (under a
//! fixed velocity command if asked), a row of tracking errors every 0.5 s goes to the caller,
//! and env 0 can be recorded as a GIF or PNG frames.

use super::run_dir::{check_config_matches_checkpoint, io, loco_manip_config};
use crate::error::{Error, Result};
use crate::math::Real;
use crate::rl::{DeployedPolicy, Step, VecEnv, load_run};
use crate::task::{HOLD_FOREVER, LocoManip, VelocityCommand, eval::velocity_errors};
use std::path::{Path, PathBuf};

/// What to play.
#[derive(Clone, Debug)]
pub struct PlayOptions {
    /// Simulated seconds (> 0).
    pub seconds: Real,
    /// Parallel envs (≥ 1); the rows average over them, the recording shows env 0.
    pub num_envs: usize,
    /// A velocity command `(v_x, v_y, ω_z)` held by every env (also after a reset); `None`:
    /// the env's random commands.
    pub command: Option<VelocityCommand>,
    /// The env seed; `None`: the run's seed + 99 (episodes it did not train on).
    pub seed: Option<u64>,
    /// Drive the simulator from this exported ONNX file (`pfg export`) through the deployed
    /// controller ([`crate::task::Controller`]: the file's network, its action map, the IK prior
    /// beside it) instead of the checkpoint; `None`: the checkpoint (feature `onnx` for a file).
    pub onnx: Option<PathBuf>,
}

/// What `play` records of env 0 (default: nothing, at 12.5 fps when asked).
#[derive(Clone, Debug)]
pub struct Recording {
    /// An animated GIF (written to `<path>.tmp`, renamed when finished).
    pub gif: Option<PathBuf>,
    /// A folder for one PNG per recorded frame.
    pub frames: Option<PathBuf>,
    /// Frames per second of simulated time, in (0, 100].
    pub fps: f64,
}

impl Default for Recording {
    fn default() -> Self {
        Recording {
            gif: None,
            frames: None,
            fps: 12.5,
        }
    }
}

/// One row of the tracking table, every 0.5 s of simulated time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlayRow {
    /// Simulated time \[s\].
    pub time: Real,
    /// Env 0's command.
    pub command: VelocityCommand,
    /// Env 0's body-frame `(v_x, v_y, ω_z)` \[m/s, rad/s\].
    pub velocity: [Real; 3],
    /// Mean over the envs of the planar linear velocity error \[m/s\].
    pub linear_error: Real,
    /// Mean over the envs of the yaw-rate error \[rad/s\].
    pub angular_error: Real,
    /// Mean over the envs of the EE's distance to its reference \[m\].
    pub ee_error: Real,
    /// Envs whose reference is feasible (FS).
    pub feasible: usize,
    /// Falls so far, all envs.
    pub falls: usize,
}

/// What a play did.
#[derive(Clone, Debug, PartialEq)]
pub struct PlaySummary {
    /// Iterations the policy was trained for.
    pub iteration: usize,
    /// Env steps the policy was trained for.
    pub env_steps: usize,
    /// Control steps played.
    pub steps: usize,
    /// Control period \[s\].
    pub control_dt: Real,
    /// Falls, all envs.
    pub falls: usize,
    /// GIF frames written (0 without a GIF).
    pub gif_frames: usize,
    /// Control steps between recorded frames.
    pub frame_every: usize,
    /// PNG frames written.
    pub png_frames: usize,
    /// The recording's size in pixels.
    pub frame_size: (u32, u32),
}

/// Plays the policy of run folder `run`; `on_row` receives a [`PlayRow`] every 0.5 s.
pub fn play(
    run: &Path,
    options: &PlayOptions,
    recording: &Recording,
    mut on_row: impl FnMut(&PlayRow),
) -> Result<PlaySummary> {
    let cfg = loco_manip_config(run)?;
    if !(recording.fps > 0.0 && recording.fps <= 100.0) {
        return Err(Error::InvalidArgument {
            what: "--fps".into(),
            message: format!("{}: outside (0, 100]", recording.fps),
        });
    }
    let (seconds, num_envs) = (options.seconds, options.num_envs);
    if !(seconds > 0.0 && seconds.is_finite()) || num_envs == 0 {
        return Err(Error::InvalidArgument {
            what: "play".into(),
            message: format!("--seconds {seconds} and --num-envs {num_envs} must be > 0"),
        });
    }
    let fixed = options.command;
    if let Some(c) = fixed
        && !(c.vx.is_finite() && c.vy.is_finite() && c.wz.is_finite())
    {
        return Err(Error::NonFinite {
            what: "--command vx,vy,wz".into(),
            value: format!("{},{},{}", c.vx, c.vy, c.wz),
        });
    }
    let mut env_cfg = cfg.env.clone();
    if fixed.is_some() {
        env_cfg.commands.resample_s = HOLD_FOREVER;
    }
    let mut env = LocoManip::for_robot(env_cfg, num_envs, &cfg.robot)?;
    let saved = load_run(run, env.spec())?;
    check_config_matches_checkpoint(run, &cfg, &saved)?;
    let mut driver = match &options.onnx {
        None => Driver::Native(DeployedPolicy::new(
            &saved.ppo,
            num_envs,
            env.spec().actor_obs,
        )),
        Some(path) => onnx_driver(path, &env, num_envs)?,
    };
    let mut obs = env.reset(options.seed.unwrap_or(cfg.runner.seed.wrapping_add(99)))?;
    driver.restart(&env, &(0..num_envs).collect::<Vec<_>>())?;
    if let Some(cmd) = fixed {
        for i in 0..num_envs {
            env.set_command(i, cmd, HOLD_FOREVER);
        }
        obs = env.observations()?;
    }
    let cdt = env.sim().options().sim.control_dt();
    let steps = (seconds / cdt).round() as usize;
    let mut falls = 0;
    let every = ((1.0 / (recording.fps * cdt)).round() as usize).max(1);
    let view = crate::render::View::default();
    let mut gif = match &recording.gif {
        Some(path) => Some(crate::render::GifWriter::create(
            path,
            view.size,
            (1000.0 * every as f64 * cdt).round() as u32,
        )?),
        None => None,
    };
    if let Some(dir) = &recording.frames {
        io(dir, std::fs::create_dir_all(dir))?;
    }
    let mut frame_index = 0usize;
    let mut record = |env: &LocoManip, t: f64, falls: usize| -> Result<()> {
        if gif.is_none() && recording.frames.is_none() {
            return Ok(());
        }
        let mut scene = crate::render::env_scene(env, 0);
        scene
            .hud
            .insert(0, format!("t = {t:5.2} s   falls {falls}"));
        let cam = crate::render::follow_camera(env, 0, &view);
        if let Some(g) = gif.as_mut() {
            g.frame(&cam, &scene)?;
        }
        if let Some(dir) = &recording.frames {
            crate::render::write_png(
                &dir.join(format!("frame_{frame_index:04}.png")),
                &cam,
                &scene,
            )?;
        }
        frame_index += 1;
        Ok(())
    };
    record(&env, 0.0, 0)?;
    for k in 0..steps {
        let step = driver.step(&mut env, &obs.actor)?;
        let ended: Vec<usize> = (0..num_envs)
            .filter(|&i| step.terminated[i] || step.truncated[i])
            .collect();
        falls += (0..num_envs).filter(|&i| step.terminated[i]).count();
        driver.restart(&env, &ended)?;
        obs = step.obs;
        if let (Some(cmd), false) = (fixed, ended.is_empty()) {
            // A reset draws a new random command; keep the requested one.
            for &i in &ended {
                env.set_command(i, cmd, HOLD_FOREVER);
            }
            obs = env.observations()?;
        }
        if (k + 1) % every == 0 {
            record(&env, (k + 1) as f64 * cdt, falls)?;
        }
        if (k + 1) % 25 == 0 {
            let (mut lv, mut av, mut ee, mut fs) = (0.0, 0.0, 0.0, 0);
            for i in 0..num_envs {
                let r = env.sim().readout(i);
                let (el, ea) = velocity_errors(r, &env.command(i));
                lv += el;
                av += ea;
                let (t, f) = env.ee_target(i);
                ee += (t.translation.vector - r.ee_pose.translation.vector).norm();
                fs += usize::from(f);
            }
            let m = num_envs as f64;
            let r = env.sim().readout(0);
            on_row(&PlayRow {
                time: (k + 1) as f64 * cdt,
                command: env.command(0),
                velocity: [
                    r.trunk_lin_vel_body.x,
                    r.trunk_lin_vel_body.y,
                    r.trunk_ang_vel_body.z,
                ],
                linear_error: lv / m,
                angular_error: av / m,
                ee_error: ee / m,
                feasible: fs,
                falls,
            });
        }
    }
    let gif_frames = match gif {
        Some(g) => g.finish()?,
        None => 0,
    };
    Ok(PlaySummary {
        iteration: saved.iteration,
        env_steps: saved.env_steps,
        steps,
        control_dt: cdt,
        falls,
        gif_frames,
        frame_every: every,
        png_frames: if recording.frames.is_some() {
            frame_index
        } else {
            0
        },
        frame_size: view.size,
    })
}

/// What acts in `play`: the checkpoint's policy through the env's action map, or an exported
/// file through the deployed controller.
enum Driver<'a> {
    Native(DeployedPolicy<'a>),
    #[cfg(feature = "onnx")]
    Onnx(Box<crate::task::Controller<crate::rl::onnx_runtime::OnnxPolicy>>),
}

impl Driver<'_> {
    /// One control step from the actor observations.
    fn step(&mut self, env: &mut LocoManip, actor: &[crate::math::NnReal]) -> Result<Step> {
        match self {
            Driver::Native(p) => {
                let a = p.act(actor)?;
                env.step(&a)
            }
            #[cfg(feature = "onnx")]
            Driver::Onnx(c) => {
                let targets = c.pd_targets(actor)?;
                let step = env.step_with_targets(&targets, c.last_actions())?;
                Ok(step)
            }
        }
    }

    /// After a step (or the reset, `ended` = every env): the ended envs restart, and under the
    /// IK prior the prior follows every env's trunk and reference, as the env's own does.
    fn restart(&mut self, env: &LocoManip, ended: &[usize]) -> Result<()> {
        match self {
            Driver::Native(p) => {
                p.reset_envs(ended);
                Ok(())
            }
            #[cfg(feature = "onnx")]
            Driver::Onnx(c) => {
                let arm = c.action_map().arm_joints.clone();
                for &i in ended {
                    let q = &env.sim().readout(i).q;
                    let q_arm: Vec<crate::math::Real> = arm.iter().map(|&j| q[j]).collect();
                    c.reset_env(i, &q_arm)?;
                }
                let n = env.spec().num_envs;
                let trunks: Vec<_> = (0..n).map(|i| env.sim().readout(i).trunk_pose).collect();
                let refs: Vec<_> = (0..n).map(|i| env.ee_target(i).0).collect();
                c.update_prior(&trunks, &refs)
            }
        }
    }
}

#[cfg(feature = "onnx")]
fn onnx_driver<'a>(path: &Path, env: &LocoManip, num_envs: usize) -> Result<Driver<'a>> {
    let policy = crate::rl::onnx_runtime::OnnxPolicy::load(path, num_envs)?;
    let what = path.display().to_string();
    let map = super::export::action_map_from_metadata(policy.metadata(), &what)?;
    if map != *env.action_map() {
        return Err(Error::InvalidArgument {
            what,
            message: "its action map differs from the run's (another run's file, or the run's \
                      config changed since the export): export it again"
                .into(),
        });
    }
    if policy.actor_dim() != env.spec().actor_obs {
        return Err(Error::Shape {
            what: format!("{what} observations"),
            expected: format!("the run's {}", env.spec().actor_obs),
            got: policy.actor_dim().to_string(),
        });
    }
    let prior = match env.soft_model() {
        Some(soft) if map.mode == crate::task::ArmAction::IkResidual => {
            let q0: Vec<crate::math::Real> =
                map.arm_joints.iter().map(|&j| map.q_nominal[j]).collect();
            Some(crate::task::IkPrior::new(soft.clone(), num_envs, &q0)?)
        }
        _ => None,
    };
    Ok(Driver::Onnx(Box::new(crate::task::Controller::new(
        policy, map, num_envs, prior,
    )?)))
}

#[cfg(not(feature = "onnx"))]
fn onnx_driver<'a>(path: &Path, _env: &LocoManip, _num_envs: usize) -> Result<Driver<'a>> {
    Err(Error::InvalidArgument {
        what: path.display().to_string(),
        message: "this pfg was built without the `onnx` feature, which runs exported files".into(),
    })
}
