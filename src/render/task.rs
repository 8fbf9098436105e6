//! The scene of one loco-manipulation env: robot, EE target frame, planned EE path, velocity
//! command arrow, and a text line of the tracking state.

use super::camera::Camera;
use super::scene::{
    Primitive, Rgb, Scene, arrow, frame_axes, ground_tiles, polyline, robot_primitives,
};
use crate::math::{Real, Vec3};
use crate::task::LocoManip;

/// How the follow camera frames an env.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Image size \[px\] (default 480 × 360).
    pub size: (u32, u32),
    /// Direction from the robot to the eye, rad from world +x (default −2.4: behind and to the
    /// right of a robot walking along +x).
    pub azimuth: Real,
    /// Eye elevation above the horizon \[rad\] (default 0.42).
    pub elevation: Real,
    /// Eye distance \[m\] (default 2.4).
    pub distance: Real,
}

impl Default for View {
    fn default() -> Self {
        View {
            size: (480, 360),
            azimuth: -2.4,
            elevation: 0.42,
            distance: 2.4,
        }
    }
}

/// The camera following env `i`'s trunk (its x, y; a fixed look-at height of 0.3 m).
pub fn follow_camera(env: &LocoManip, i: usize, view: &View) -> Camera {
    let t = env.sim().readout(i).trunk_pose.translation.vector;
    Camera::follow(
        Vec3::new(t.x, t.y, 0.3),
        view.azimuth,
        view.elevation,
        view.distance,
        view.size,
    )
}

/// Env `i` as a scene: the robot's collision shapes, the EE target frame (thick axes, a red
/// ball where FS = 0), the planned EE path to the end of the current trajectory (magenta), the
/// velocity command `(v_x, v_y)` as a green arrow on the ground from under the trunk (1 m per
/// m/s, in the heading frame) and the measured velocity as a dark one, and a HUD line.
pub fn env_scene(env: &LocoManip, i: usize) -> Scene {
    let r = env.sim().readout(i);
    let trunk = r.trunk_pose;
    let t = trunk.translation.vector;
    let mut scene = Scene {
        ground: ground_tiles(&t, 3.5, 0.5),
        solids: robot_primitives(env.sim().robot(), &trunk, &r.q),
        ..Default::default()
    };
    let (target, feasible) = env.ee_target(i);
    scene
        .overlay
        .extend(polyline(&env.ee_plan(i, 24), Rgb(200, 40, 200), 2));
    scene.overlay.extend(frame_axes(&target, 0.12, 3));
    scene.overlay.extend(frame_axes(&r.ee_pose, 0.06, 1));
    if !feasible {
        scene.overlay.push(Primitive::Ball {
            center: target.translation.vector,
            radius: 0.025,
            color: Rgb(220, 30, 30),
        });
    }
    let c = env.command(i);
    let yaw = r.trunk_pose.rotation.euler_angles().2;
    let heading = nalgebra::Rotation3::from_axis_angle(&Vec3::z_axis(), yaw);
    let base = Vec3::new(t.x, t.y, 0.005);
    scene.overlay.extend(arrow(
        &base,
        &(base + heading * Vec3::new(c.vx, c.vy, 0.0)),
        Rgb(20, 160, 60),
        4,
    ));
    let v = r.trunk_lin_vel;
    scene.overlay.extend(arrow(
        &base,
        &(base + Vec3::new(v.x, v.y, 0.0)),
        Rgb(40, 40, 40),
        2,
    ));
    let err = (target.translation.vector - r.ee_pose.translation.vector).norm();
    let vb = r.trunk_lin_vel_body;
    scene.hud.push(format!(
        "command   vx {:+.2}  vy {:+.2} m/s  wz {:+.2} rad/s",
        c.vx, c.vy, c.wz
    ));
    scene.hud.push(format!(
        "measured  vx {:+.2}  vy {:+.2} m/s  wz {:+.2} rad/s",
        vb.x, vb.y, r.trunk_ang_vel_body.z
    ));
    scene.hud.push(format!(
        "EE position error {err:.3} m   {}",
        if feasible {
            "target feasible (FS = 1)"
        } else {
            "target infeasible (FS = 0)"
        }
    ));
    scene
}
