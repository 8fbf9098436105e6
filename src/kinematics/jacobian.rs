//! Analytic space and body Jacobians of a [`Chain`].
//!
//! Space Jacobian (Modern Robotics eq. 5.11): `J_s,1 = S_1`,
//! `J_s,i = Ad_{e^{[S_1] q_1} ⋯ e^{[S_{i-1}] q_{i-1}}} S_i`, so that the spatial twist of the tip is
//! `V_s = J_s(q) q̇`. Body Jacobian: `J_b = Ad_{T(q)⁻¹} J_s`, with `V_b = J_b(q) q̇` the tip twist in
//! the tip frame. Rows are ordered `(ω, v)` like every twist of the crate.

use super::chain::{Chain, LocalAxis, MAX_DOF};
use super::se3;
use crate::error::{Error, Result};
use crate::math::{Jacobian, Pose, Real, Twist, Vec3};

impl Chain {
    /// Tip pose and space Jacobian columns in one pass, written into `cols[..n]`; no allocation.
    /// `q` and `cols` must have at least [`Chain::dof`] entries. Column `i` is the screw of joint
    /// `i` moved by the joints before it: `(ω_i, p_i × ω_i)` for a revolute joint through `p_i`
    /// with world axis `ω_i`, `(0, d_i)` for a prismatic joint along `d_i`.
    #[inline]
    pub fn forward_space_jacobian_into(&self, q: &[Real], cols: &mut [Twist]) -> Pose {
        let (local, _) = self.local();
        self.walk(q, |i, r, p| {
            cols[i] = match &local[i].axis {
                LocalAxis::Coordinate { k, sign } => {
                    let w = r.column(*k) * *sign;
                    se3::twist(&w, &p.cross(&w))
                }
                LocalAxis::General { a, .. } => {
                    let w = r * a;
                    se3::twist(&w, &p.cross(&w))
                }
                LocalAxis::Translation { a } => se3::twist(&Vec3::zeros(), &(r * a)),
            };
        })
    }

    /// Tip pose and body Jacobian columns in one pass, written into `cols[..n]`; no allocation.
    #[inline]
    pub fn forward_body_jacobian_into(&self, q: &[Real], cols: &mut [Twist]) -> Pose {
        let t = self.forward_space_jacobian_into(q, cols);
        for c in cols.iter_mut().take(self.dof()) {
            *c = se3::adjoint_inverse_apply(&t, c);
        }
        t
    }

    /// The 6×n space Jacobian `J_s(q)`.
    ///
    /// ```
    /// # use pfg::kinematics::robots;
    /// let arm = robots::z1_chain();
    /// let j = arm.space_jacobian(&[0.1, 0.5, -0.7, 0.2, 0.3, -0.1]).unwrap();
    /// // The first column is the first screw axis itself.
    /// assert_eq!(j.column(0), arm.screws()[0]);
    /// ```
    pub fn space_jacobian(&self, q: &[Real]) -> Result<Jacobian> {
        self.jacobian_with(q, Chain::forward_space_jacobian_into)
    }

    /// The 6×n body Jacobian `J_b(q) = Ad_{T(q)⁻¹} J_s(q)`.
    pub fn body_jacobian(&self, q: &[Real]) -> Result<Jacobian> {
        self.jacobian_with(q, Chain::forward_body_jacobian_into)
    }

    fn jacobian_with(
        &self,
        q: &[Real],
        f: fn(&Chain, &[Real], &mut [Twist]) -> Pose,
    ) -> Result<Jacobian> {
        self.check_q(q)?;
        if self.dof() > MAX_DOF {
            return Err(Error::TooManyJoints {
                chain: self.tip_link().into(),
                dof: self.dof(),
                max: MAX_DOF,
            });
        }
        let mut cols = [Twist::zeros(); MAX_DOF];
        f(self, q, &mut cols);
        Ok(Jacobian::from_columns(&cols[..self.dof()]))
    }
}
