//! The Unitree Z1 arm (6 revolute joints, 4.42 kg without gripper).

use super::{build, chain, collision, joint, link};
use crate::kinematics::chain::Chain;
use crate::kinematics::model::{Joint, JointKind, Limits, Link, RobotModel, Shape};
use crate::math::Real;
use std::f64::consts::FRAC_PI_2;

/// The Z1 "home" configuration of MuJoCo Menagerie's model \[rad\]: elbow up, flange forward.
/// (`q = 0` is the folded rest pose, on the joint2 and joint3 limits.)
pub const Z1_HOME: [Real; 6] = [0.0, 0.785, -0.261, -0.523, 0.0, 0.0];

/// The vendor's joint velocity limit [rad/s] (written 3.1415 in the description; not π).
#[allow(clippy::approx_constant)]
const VEL: Real = 3.1415;

fn arm_links() -> Vec<Link> {
    let cyl = |radius, length| Shape::Cylinder { radius, length };
    vec![
        link(
            "link00",
            0.47247481,
            [-0.00334984, -0.00013615, 0.02495843],
            [
                0.00037937, -3.5e-07, -1.037e-05, 0.00041521, -9.9e-07, 0.00053066,
            ],
            vec![collision(cyl(0.0325, 0.051), [0.0, 0.0, 0.0255], [0.0; 3])],
        ),
        link(
            "link01",
            0.67332551,
            [2.47e-06, -0.00025198, 0.02317169],
            [0.00128328, -6e-08, -4e-07, 0.00071931, 5e-07, 0.00083936],
            vec![collision(cyl(0.0325, 0.102), [0.0; 3], [0.0; 3])],
        ),
        link(
            "link02",
            1.19132258,
            [-0.11012601, 0.00240029, 0.00158266],
            [
                0.00102138, 0.00062358, 5.13e-06, 0.02429457, -2.1e-06, 0.02466114,
            ],
            vec![
                collision(cyl(0.0325, 0.102), [0.0; 3], [FRAC_PI_2, 0.0, 0.0]),
                collision(
                    cyl(0.0225, 0.235),
                    [-0.1625, 0.0, 0.0],
                    [0.0, FRAC_PI_2, 0.0],
                ),
                collision(cyl(0.0325, 0.051), [-0.35, 0.0, 0.0], [FRAC_PI_2, 0.0, 0.0]),
            ],
        ),
        link(
            "link03",
            0.83940874,
            [0.10609208, -0.00541815, 0.03476383],
            [
                0.00108061,
                -8.669e-05,
                -0.00208102,
                0.00954238,
                -1.332e-05,
                0.00886621,
            ],
            vec![
                collision(cyl(0.02, 0.116), [0.128, 0.0, 0.055], [0.0, FRAC_PI_2, 0.0]),
                collision(
                    cyl(0.0325, 0.059),
                    [0.2205, 0.0, 0.055],
                    [0.0, FRAC_PI_2, FRAC_PI_2],
                ),
            ],
        ),
        link(
            "link04",
            0.56404563,
            [0.04366681, 0.00364738, -0.00170192],
            [
                0.00031576, 8.13e-05, 4.091e-05, 0.00092996, -5.96e-06, 0.00097912,
            ],
            vec![collision(cyl(0.0325, 0.067), [0.072, 0.0, 0.0], [0.0; 3])],
        ),
        link(
            "link05",
            0.38938492,
            [0.03121533, 0.0, 0.00646316],
            [
                0.00017605, 4e-07, 5.689e-05, 0.00055896, -1.3e-07, 0.0005386,
            ],
            vec![],
        ),
        link(
            "link06",
            0.28875807,
            [0.0241569, -0.00017355, -0.00143876],
            [0.00018328, 1.22e-06, 5.4e-07, 0.0001475, 8e-08, 0.0001468],
            vec![collision(
                cyl(0.0325, 0.051),
                [0.0255, 0.0, 0.0],
                [0.0, FRAC_PI_2, 0.0],
            )],
        ),
    ]
}

fn arm_joints() -> Vec<Joint> {
    let r = |name: &str, parent: &str, child: &str, xyz, axis, lo, hi, effort, damp| {
        joint(
            name,
            JointKind::Revolute,
            parent,
            child,
            xyz,
            axis,
            Limits {
                lower: lo,
                upper: hi,
            },
            [effort, VEL],
            [damp, damp],
        )
    };
    vec![
        r(
            "joint1",
            "link00",
            "link01",
            [0.0, 0.0, 0.0585],
            [0.0, 0.0, 1.0],
            -2.6179938779914944,
            2.6179938779914944,
            30.0,
            1.0,
        ),
        r(
            "joint2",
            "link01",
            "link02",
            [0.0, 0.0, 0.045],
            [0.0, 1.0, 0.0],
            0.0,
            2.9670597283903604,
            60.0,
            2.0,
        ),
        r(
            "joint3",
            "link02",
            "link03",
            [-0.35, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            -2.8797932657906435,
            0.0,
            30.0,
            1.0,
        ),
        r(
            "joint4",
            "link03",
            "link04",
            [0.218, 0.0, 0.057],
            [0.0, 1.0, 0.0],
            -1.5184364492350666,
            1.5184364492350666,
            30.0,
            1.0,
        ),
        r(
            "joint5",
            "link04",
            "link05",
            [0.07, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            -1.3439035240356338,
            1.3439035240356338,
            30.0,
            1.0,
        ),
        r(
            "joint6",
            "link05",
            "link06",
            [0.0492, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            -2.792526803190927,
            2.792526803190927,
            30.0,
            1.0,
        ),
    ]
}

/// The Z1 arm without gripper; root `link00`, flange `link06`.
pub fn z1() -> RobotModel {
    build("z1", arm_links(), arm_joints())
}

/// The Z1 with its gripper: `gripperStator` (0.526 kg) fixed 0.051 m along the flange x axis,
/// and `jointGripper` (axis y, [-π/2, 0] rad, 30 N·m) moving `gripperMover` (0.276 kg).
/// The vendor models the gripper's collision with meshes; none are given here.
pub fn z1_with_gripper() -> RobotModel {
    let mut links = arm_links();
    links.push(link(
        "gripperStator",
        0.52603655,
        [0.04764427, -0.00035819, -0.00249162],
        [
            0.00038683, -3.59e-06, 7.662e-05, 0.00068614, 2.09e-06, 0.00066293,
        ],
        vec![],
    ));
    links.push(link(
        "gripperMover",
        0.27621302,
        [0.01320633, 0.00476708, 0.00380534],
        [
            0.00017716, 1.683e-05, -1.786e-05, 0.00026787, 2.62e-06, 0.00035728,
        ],
        vec![],
    ));
    let mut joints = arm_joints();
    joints.push(Joint::fixed(
        "gripperStator",
        "link06",
        "gripperStator",
        crate::math::pose_from_xyz_rpy([0.051, 0.0, 0.0], [0.0; 3]),
    ));
    joints.push(joint(
        "jointGripper",
        JointKind::Revolute,
        "gripperStator",
        "gripperMover",
        [0.049, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        Limits {
            lower: -FRAC_PI_2,
            upper: 0.0,
        },
        [30.0, VEL],
        [1.0, 1.0],
    ));
    build("z1_gripper", links, joints)
}

/// The 6-DoF chain `link00 → link06` of the built-in [`z1`].
pub fn z1_chain() -> Chain {
    chain(&z1(), "link00", "link06")
}
