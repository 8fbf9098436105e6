//! The Unitree Aliengo quadruped: trunk plus four hip–thigh–calf legs (24.94 kg).

use super::{build, chain, collision, joint, link};
use crate::kinematics::chain::Chain;
use crate::kinematics::model::{Joint, JointKind, Limits, Link, RobotModel, Shape};
use crate::math::{Real, Vec3, pose_from_xyz_rpy};
use std::f64::consts::FRAC_PI_2;

/// A leg of the quadruped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Leg {
    /// Front right.
    FR,
    /// Front left.
    FL,
    /// Rear right.
    RR,
    /// Rear left.
    RL,
}

/// The legs in the vendor's joint order.
pub const LEGS: [Leg; 4] = [Leg::FR, Leg::FL, Leg::RR, Leg::RL];

/// Standing configuration of one leg `[hip, thigh, calf]` \[rad\] (the vendor MJCF `home`
/// keyframe, trunk at 0.42 m).
pub const ALIENGO_STAND: [Real; 3] = [0.0, 0.8, -1.5];

impl Leg {
    /// `"FR"`, `"FL"`, `"RR"` or `"RL"`.
    pub fn prefix(self) -> &'static str {
        match self {
            Leg::FR => "FR",
            Leg::FL => "FL",
            Leg::RR => "RR",
            Leg::RL => "RL",
        }
    }

    /// `+1` for front legs, `-1` for rear legs.
    pub fn fore_sign(self) -> Real {
        if matches!(self, Leg::FR | Leg::FL) {
            1.0
        } else {
            -1.0
        }
    }

    /// `+1` for left legs, `-1` for right legs.
    pub fn side_sign(self) -> Real {
        if matches!(self, Leg::FL | Leg::RL) {
            1.0
        } else {
            -1.0
        }
    }

    /// Name of the foot link, e.g. `"FR_foot"`.
    pub fn foot_link(self) -> String {
        format!("{}_foot", self.prefix())
    }
}

const HIP_X: Real = 0.2407;
const HIP_Y: Real = 0.051;
const THIGH_Y: Real = 0.0868;
const SEGMENT: Real = 0.25;
const HIP_LIMIT: Real = 1.2217304763960306;
const CALF_LIMITS: Limits = Limits {
    lower: -2.775073510670984,
    upper: -0.6457718232379019,
};
const HIP_THIGH_EFFORT_VEL: [Real; 2] = [35.278, 20.0];
const CALF_EFFORT_VEL: [Real; 2] = [44.4, 15.89];

fn leg(l: Leg, links: &mut Vec<Link>, joints: &mut Vec<Joint>) {
    let (f, s) = (l.fore_sign(), l.side_sign());
    let n = |part: &str| format!("{}_{part}", l.prefix());
    links.push(link(
        &n("hip"),
        1.993,
        [-f * 0.022191, s * 0.015144, -1.5e-05],
        [
            0.002446735,
            -f * s * 0.00059805,
            f * 1.945e-06,
            0.003925876,
            s * 1.284e-06,
            0.004148145,
        ],
        vec![collision(
            Shape::Cylinder {
                radius: 0.046,
                length: 0.0418,
            },
            [0.0, s * 0.083, 0.0],
            [FRAC_PI_2, 0.0, 0.0],
        )],
    ));
    links.push(link(
        &n("hip_rotor"),
        0.146,
        [0.0; 3],
        [0.000138702, 0.0, 0.0, 8.3352e-05, 0.0, 8.3352e-05],
        vec![],
    ));
    links.push(link(
        &n("thigh"),
        0.639,
        [-0.005607, -s * 0.003877, -0.048199],
        [
            0.004173855,
            s * 1.0284e-05,
            -0.000318874,
            0.004343802,
            s * 0.000109233,
            0.000340136,
        ],
        vec![collision(
            Shape::Box {
                size: Vec3::new(SEGMENT, 0.0374, 0.043),
            },
            [0.0, 0.0, -0.125],
            [0.0, FRAC_PI_2, 0.0],
        )],
    ));
    links.push(link(
        &n("thigh_rotor"),
        0.146,
        [0.0; 3],
        [8.3352e-05, 0.0, 0.0, 0.000138702, 0.0, 8.3352e-05],
        vec![],
    ));
    links.push(link(
        &n("calf"),
        0.207,
        [0.002781, 6.3e-05, -0.142518],
        [
            0.002129279,
            3.9e-08,
            5.757e-06,
            0.002141463,
            -5.16e-07,
            3.7583e-05,
        ],
        vec![collision(
            Shape::Box {
                size: Vec3::new(SEGMENT, 0.0208, 0.016),
            },
            [0.0, 0.0, -0.125],
            [0.0, FRAC_PI_2, 0.0],
        )],
    ));
    links.push(link(
        &n("calf_rotor"),
        0.132,
        [0.0; 3],
        [0.000145463, 0.0, 0.0, 0.000133031, 0.0, 0.000145463],
        vec![],
    ));
    links.push(link(
        &n("foot"),
        0.06,
        [0.0; 3],
        [1.6854e-05, 0.0, 0.0, 1.6854e-05, 0.0, 1.6854e-05],
        vec![collision(
            Shape::Sphere { radius: 0.0265 },
            [0.0; 3],
            [0.0; 3],
        )],
    ));

    let fixed = |name: &str, parent: &str, xyz| {
        Joint::fixed(
            &n(name),
            &n(parent),
            &n(name),
            pose_from_xyz_rpy(xyz, [0.0; 3]),
        )
    };
    joints.push(joint(
        &n("hip_joint"),
        JointKind::Revolute,
        "trunk",
        &n("hip"),
        [f * HIP_X, s * HIP_Y, 0.0],
        [1.0, 0.0, 0.0],
        Limits {
            lower: -HIP_LIMIT,
            upper: HIP_LIMIT,
        },
        HIP_THIGH_EFFORT_VEL,
        [0.0, 0.0],
    ));
    joints.push(Joint::fixed(
        &n("hip_rotor_joint"),
        "trunk",
        &n("hip_rotor"),
        pose_from_xyz_rpy([f * 0.139985, s * HIP_Y, 0.0], [0.0; 3]),
    ));
    joints.push(joint(
        &n("thigh_joint"),
        JointKind::Continuous,
        &n("hip"),
        &n("thigh"),
        [0.0, s * THIGH_Y, 0.0],
        [0.0, 1.0, 0.0],
        Limits::UNBOUNDED,
        HIP_THIGH_EFFORT_VEL,
        [0.0, 0.0],
    ));
    let mut thigh_rotor = fixed("thigh_rotor", "hip", [0.0, s * 0.0298, 0.0]);
    thigh_rotor.name = n("thigh_rotor_joint");
    joints.push(thigh_rotor);
    joints.push(joint(
        &n("calf_joint"),
        JointKind::Revolute,
        &n("thigh"),
        &n("calf"),
        [0.0, 0.0, -SEGMENT],
        [0.0, 1.0, 0.0],
        CALF_LIMITS,
        CALF_EFFORT_VEL,
        [0.0, 0.0],
    ));
    let mut calf_rotor = fixed("calf_rotor", "thigh", [0.0, -s * 0.0997, 0.0]);
    calf_rotor.name = n("calf_rotor_joint");
    joints.push(calf_rotor);
    let mut foot = fixed("foot", "calf", [0.0, 0.0, -SEGMENT]);
    foot.name = n("foot_fixed");
    joints.push(foot);
}

/// The Aliengo; root `trunk` (11.644 kg, collision box 0.647 × 0.15 × 0.112 m).
pub fn aliengo() -> RobotModel {
    let mut links = vec![
        link(
            "trunk",
            11.644,
            [0.008811, 0.003839, 0.000273],
            [
                0.051944892,
                0.001703617,
                0.000235941,
                0.24693924,
                0.000119783,
                0.270948307,
            ],
            vec![collision(
                Shape::Box {
                    size: Vec3::new(0.647, 0.15, 0.112),
                },
                [0.0; 3],
                [0.0; 3],
            )],
        ),
        link(
            "imu_link",
            0.001,
            [0.0; 3],
            [0.0001, 0.0, 0.0, 0.000001, 0.0, 0.0001],
            vec![],
        ),
    ];
    let mut joints = vec![Joint::fixed(
        "imu_joint",
        "trunk",
        "imu_link",
        pose_from_xyz_rpy([0.0; 3], [0.0; 3]),
    )];
    for l in LEGS {
        leg(l, &mut links, &mut joints);
    }
    build("aliengo", links, joints)
}

/// The 3-DoF chain `trunk → <leg>_foot` of the built-in [`aliengo`] (hip, thigh, calf).
pub fn leg_chain(leg: Leg) -> Chain {
    chain(&aliengo(), "trunk", &leg.foot_link())
}
