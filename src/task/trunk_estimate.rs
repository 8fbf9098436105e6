//! The trunk's pose in its {Proj} frame as the robot itself can know it: roll and pitch from
//! its (noisy, delayed) attitude readings, yaw 0 by the frame's definition, and the height from
//! leg kinematics — the trunk sits above its lowest feet. The actor's observation has no trunk
//! height (Table I), so this is what a deployed robot without an external height estimate
//! uses; the IK prior from the actor's view ([`super::PriorView::Actor`]) is solved from it.

use crate::math::{Pose, Real, Vec3};
use crate::sim::SimRobot;

/// `ᴾT_trunk` estimated from `roll`, `pitch` \[rad\] (x-y-z Euler angles, as
/// [`crate::sim::Readout`]'s) and the joint positions `q` (actuated-joint order): rotation
/// `R = R_y(pitch) R_x(roll)`, translation `(0, 0, ĥ)` with `ĥ = r − ½ (z₁ + z₂)`, `z₁ ≤ z₂` the
/// two lowest foot-sphere centres in the gravity-aligned trunk frame (`R p`, `p` from leg FK) and `r`
/// their radius: the height at which the two lowest feet (a trot's stance pair) touch flat
/// ground. Exact for a robot standing on flat ground with two or more feet down.
pub fn estimated_trunk_in_proj(robot: &SimRobot, roll: Real, pitch: Real, q: &[Real]) -> Pose {
    let rotation = nalgebra::Rotation3::from_euler_angles(roll, pitch, 0.0);
    let poses = robot.body_poses(q);
    let mut feet: Vec<(Real, Real)> = robot
        .feet
        .iter()
        .map(|f| {
            let p = poses[f.body] * nalgebra::Point3::from(f.center);
            ((rotation * p.coords).z, f.radius)
        })
        .collect();
    feet.sort_by(|a, b| a.0.total_cmp(&b.0));
    let height = match feet.as_slice() {
        [] => 0.0,
        [(z, r)] => r - z,
        [(z1, r1), (z2, r2), ..] => 0.5 * (r1 + r2) - 0.5 * (z1 + z2),
    };
    Pose::from_parts(
        nalgebra::Translation3::from(Vec3::new(0.0, 0.0, height)),
        rotation,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{BatchSim, BatchSimOptions};
    use crate::task::planner::proj_frame;

    #[test]
    fn the_estimate_is_the_exact_proj_pose_of_a_robot_standing_level_or_tilted() {
        let robot = SimRobot::aliengo_z1();
        let options = BatchSimOptions::default();
        let sim = BatchSim::new(robot.clone(), options.clone()).unwrap();
        let s = sim.nominal_state();
        // The nominal state: level, the feet `drop_height` above the ground.
        let mut exact = proj_frame(&s.trunk_pose).inverse() * s.trunk_pose;
        exact.translation.vector.z -= options.drop_height;
        let (roll, pitch, _) = s.trunk_pose.rotation.euler_angles();
        let est = estimated_trunk_in_proj(&robot, roll, pitch, &s.q);
        assert!(
            (est.translation.vector - exact.translation.vector).norm() < 1e-9,
            "{:?} vs {:?}",
            est.translation,
            exact.translation
        );
        assert!(est.rotation.angle_to(&exact.rotation) < 1e-12);
        // Tilted by a pitch with the two front feet on the ground (rotated about the line
        // through them): the estimate follows the two lowest feet.
        let pitch = 0.15;
        let est = estimated_trunk_in_proj(&robot, 0.0, pitch, &s.q);
        let poses = robot.body_poses(&s.q);
        let r = nalgebra::Rotation3::from_euler_angles(0.0, pitch, 0.0);
        let mut z: Vec<Real> = robot
            .feet
            .iter()
            .map(|f| (r * (poses[f.body] * nalgebra::Point3::from(f.center)).coords).z)
            .collect();
        z.sort_by(|a, b| a.total_cmp(b));
        let radius = robot.feet[0].radius;
        assert!((est.translation.z - (radius - 0.5 * (z[0] + z[1]))).abs() < 1e-12);
        assert!(
            est.translation.z > exact.translation.z,
            "pitched forward, the rear rises"
        );
    }
}
