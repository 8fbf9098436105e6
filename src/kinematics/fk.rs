//! Forward kinematics of a [`Chain`] by the product of exponentials.

use super::chain::{Chain, LocalAxis};
use super::se3;
use crate::error::Result;
use crate::math::{Mat3, Pose, Real, Rot3, Vec3};

/// `R ← R · Rot(e_k, θ)`: only the two columns orthogonal to `e_k` change,
/// `c_i ← cos θ c_i + sin θ c_j`, `c_j ← -sin θ c_i + cos θ c_j` with `(i, j) = (k+1, k+2) mod 3`.
#[inline(always)]
fn rotate_about_coordinate_axis(r: &mut Mat3, k: usize, theta: Real) {
    let (s, c) = theta.sin_cos();
    let (i, j) = ((k + 1) % 3, (k + 2) % 3);
    let m = r.as_mut_slice(); // column-major
    for row in 0..3 {
        let a = m[3 * i + row];
        let b = m[3 * j + row];
        m[3 * i + row] = c * a + s * b;
        m[3 * j + row] = c * b - s * a;
    }
}

#[inline(always)]
fn compose(r: &mut Mat3, p: &mut Vec3, t: &Pose, pure_translation: bool) {
    *p += *r * t.translation.vector;
    if !pure_translation {
        *r *= t.rotation.matrix();
    }
}

#[inline(always)]
fn to_pose(r: Mat3, p: Vec3) -> Pose {
    Pose::from_parts(
        nalgebra::Translation3::from(p),
        Rot3::from_matrix_unchecked(r),
    )
}

impl Chain {
    /// The FK kernel: walks the joints, calling `at_joint(i, R, p)` with the world pose of joint
    /// frame `G_i` after its motion, and returns the tip pose. Allocation-free.
    #[inline(always)]
    pub(crate) fn walk<F: FnMut(usize, &Mat3, &Vec3)>(&self, q: &[Real], mut at_joint: F) -> Pose {
        let (local, tip) = self.local();
        let mut r = Mat3::identity();
        let mut p = Vec3::zeros();
        for (i, (lj, &qi)) in local.iter().zip(q).enumerate() {
            compose(&mut r, &mut p, &lj.rel, lj.rel_pure_translation);
            match &lj.axis {
                LocalAxis::Coordinate { k, sign } => {
                    rotate_about_coordinate_axis(&mut r, *k, sign * qi)
                }
                LocalAxis::General { a_hat, a_hat2, .. } => {
                    let (s, c) = qi.sin_cos();
                    r *= Mat3::identity() + a_hat * s + a_hat2 * (1.0 - c);
                }
                LocalAxis::Translation { a } => p += r * (a * qi),
            }
            at_joint(i, &r, &p);
        }
        compose(&mut r, &mut p, tip, false);
        to_pose(r, p)
    }

    /// Pose of the tip in the base frame, `T(q) = e^{[S_1] q_1} ⋯ e^{[S_n] q_n} M`.
    ///
    /// Errors if `q` has the wrong length or a non-finite entry.
    ///
    /// ```
    /// # use pfg::kinematics::robots;
    /// let arm = robots::z1_chain();
    /// let t = arm.forward(&[0.0; 6]).unwrap();
    /// // At q = 0 the Z1 flange sits at (-0.0128, 0, 0.1605) above link00.
    /// assert!((t.translation.vector - pfg::math::Vec3::new(-0.0128, 0.0, 0.1605)).norm() < 1e-12);
    /// ```
    pub fn forward(&self, q: &[Real]) -> Result<Pose> {
        self.check_q(q)?;
        Ok(self.forward_unchecked(q))
    }

    /// [`Chain::forward`] without the length and finiteness check: `q` must hold
    /// [`Chain::dof`] entries (a shorter slice leaves the last joints at zero).
    #[inline]
    pub fn forward_unchecked(&self, q: &[Real]) -> Pose {
        self.walk(q, |_, _, _| {})
    }

    /// The literal space-form product `e^{[S_1] q_1} ⋯ e^{[S_n] q_n} M` from the screw axes.
    /// Slower than [`Chain::forward`]; a reference for tests and teaching.
    pub fn forward_poe(&self, q: &[Real]) -> Result<Pose> {
        self.check_q(q)?;
        let mut t = Pose::identity();
        for (s, &qi) in self.screws().iter().zip(q) {
            t *= se3::exp_unit_screw(s, qi);
        }
        Ok(t * self.home())
    }

    /// Poses of every moved link in the base frame, `T_i(q) = e^{[S_1] q_1} ⋯ e^{[S_i] q_i} M_i`
    /// for `i = 1..n`, followed by the tip pose (length `n + 1`).
    pub fn joint_frames(&self, q: &[Real]) -> Result<Vec<Pose>> {
        self.check_q(q)?;
        let (local, _) = self.local();
        let mut out = Vec::with_capacity(self.dof() + 1);
        let tip = self.walk(q, |i, r, p| {
            out.push(to_pose(*r, *p) * local[i].link_offset)
        });
        out.push(tip);
        Ok(out)
    }
}
