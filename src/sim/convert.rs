//! Conversions between the library's f64 nalgebra types and rapier's f32 glam types.
//!
//! rapier3d 0.36 is single precision with glam maths (`Vec3`, `Quat`, `Pose3`); the rest of
//! the library works in f64 nalgebra ([`crate::math`]). Every crossing goes through here.

use crate::math::{Mat3, Pose, Real, Rot3, Vec3};
use rapier3d::math::{Matrix as GMat3, Pose as GPose, Rotation as GRot, Vector as GVec};

/// f64 vector → rapier vector.
#[inline]
pub fn to_gvec(v: &Vec3) -> GVec {
    GVec::new(v.x as f32, v.y as f32, v.z as f32)
}

/// rapier vector → f64 vector.
#[inline]
pub fn from_gvec(v: GVec) -> Vec3 {
    Vec3::new(v.x as Real, v.y as Real, v.z as Real)
}

/// f64 rotation matrix → rapier quaternion.
pub fn to_grot(r: &Rot3) -> GRot {
    let m = r.matrix();
    let g = GMat3::from_cols(
        GVec::new(m[(0, 0)] as f32, m[(1, 0)] as f32, m[(2, 0)] as f32),
        GVec::new(m[(0, 1)] as f32, m[(1, 1)] as f32, m[(2, 1)] as f32),
        GVec::new(m[(0, 2)] as f32, m[(1, 2)] as f32, m[(2, 2)] as f32),
    );
    GRot::from_mat3(&g).normalize()
}

/// rapier quaternion → f64 rotation matrix (computed in f64 from the normalized quaternion).
pub fn from_grot(q: GRot) -> Rot3 {
    let (x, y, z, w) = (q.x as Real, q.y as Real, q.z as Real, q.w as Real);
    let n = (x * x + y * y + z * z + w * w).sqrt();
    let (x, y, z, w) = if n > 0.0 {
        (x / n, y / n, z / n, w / n)
    } else {
        (0.0, 0.0, 0.0, 1.0)
    };
    let m = Mat3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - z * w),
        2.0 * (x * z + y * w),
        2.0 * (x * y + z * w),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - x * w),
        2.0 * (x * z - y * w),
        2.0 * (y * z + x * w),
        1.0 - 2.0 * (x * x + y * y),
    );
    Rot3::from_matrix_unchecked(m)
}

/// f64 pose → rapier pose.
pub fn to_gpose(p: &Pose) -> GPose {
    GPose::from_parts(to_gvec(&p.translation.vector), to_grot(&p.rotation))
}

/// rapier pose → f64 pose.
pub fn from_gpose(p: &GPose) -> Pose {
    Pose::from_parts(
        nalgebra::Translation3::from(from_gvec(p.translation)),
        from_grot(p.rotation),
    )
}

/// f64 inertia matrix → rapier matrix.
pub fn to_gmat(m: &Mat3) -> GMat3 {
    GMat3::from_cols(
        GVec::new(m[(0, 0)] as f32, m[(1, 0)] as f32, m[(2, 0)] as f32),
        GVec::new(m[(0, 1)] as f32, m[(1, 1)] as f32, m[(2, 1)] as f32),
        GVec::new(m[(0, 2)] as f32, m[(1, 2)] as f32, m[(2, 2)] as f32),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::pose_from_xyz_rpy;

    #[test]
    fn pose_round_trip() {
        let p = pose_from_xyz_rpy([0.3, -0.2, 0.5], [0.4, -1.1, 2.9]);
        let back = from_gpose(&to_gpose(&p));
        assert!((back.translation.vector - p.translation.vector).norm() < 1e-6);
        assert!((back.rotation.matrix() - p.rotation.matrix()).norm() < 1e-6);
    }
}
