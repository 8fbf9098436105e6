//! Composing descriptions: an arm's model fixed onto a link of a base's model, as a combined
//! URDF does with its `trunk_arm_joint` (the `[robot]` section's `base` + `arm` form).

use super::model::{Joint, RobotModel};
use crate::error::{Error, Result};
use crate::math::Pose;

impl RobotModel {
    /// `self` with `arm` fixed onto `mount_link` by a fixed joint named `joint_name` whose
    /// origin is `mount` (the arm's root link in the mount link's frame): every link and joint
    /// of both, the base's first. Errors name a mount link the base lacks and any link or joint
    /// name the two share.
    pub fn attach(
        &self,
        arm: &RobotModel,
        mount_link: &str,
        mount: Pose,
        joint_name: &str,
    ) -> Result<RobotModel> {
        let bad = |message: String| Error::InvalidModel {
            model: format!("{} + {}", self.name(), arm.name()),
            message,
        };
        if self.link(mount_link).is_err() {
            return Err(bad(format!(
                "the mount link '{mount_link}' is not a link of '{}' (links: {})",
                self.name(),
                self.links()
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let clashes: Vec<&str> = arm
            .links()
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| self.link(n).is_ok())
            .chain(
                arm.joints()
                    .iter()
                    .map(|j| j.name.as_str())
                    .chain(std::iter::once(joint_name))
                    .filter(|n| self.joint(n).is_some()),
            )
            .collect();
        if !clashes.is_empty() {
            return Err(bad(format!(
                "names used by both descriptions: {}; rename them in one file",
                clashes.join(", ")
            )));
        }
        let mut links = self.links().to_vec();
        links.extend(arm.links().iter().cloned());
        let mut joints = self.joints().to_vec();
        joints.push(Joint::fixed(joint_name, mount_link, arm.root(), mount));
        joints.extend(arm.joints().iter().cloned());
        RobotModel::new(format!("{}_{}", self.name(), arm.name()), links, joints)
    }
}

#[cfg(test)]
mod tests {
    use crate::kinematics::robots::{aliengo, aliengo_z1, arm_mount, z1_with_gripper};

    #[test]
    fn attaching_the_z1_to_the_aliengo_gives_the_built_in_model() {
        let m = aliengo()
            .attach(&z1_with_gripper(), "trunk", arm_mount(), "trunk_arm_joint")
            .unwrap();
        let b = aliengo_z1();
        assert_eq!(m.links(), b.links());
        assert_eq!(m.joints(), b.joints());
    }

    #[test]
    fn a_missing_mount_link_and_a_name_clash_are_errors() {
        let e = aliengo()
            .attach(&z1_with_gripper(), "torso", arm_mount(), "mount")
            .unwrap_err()
            .to_string();
        assert!(e.contains("mount link 'torso'"), "{e}");
        let e = aliengo()
            .attach(&aliengo(), "trunk", arm_mount(), "mount")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("names used by both") && e.contains("FR_hip"),
            "{e}"
        );
    }
}
