//! Batched, differentiable Lie-group maps on candle tensors.
//!
//! Poses are `(B, 4, 4)` homogeneous tensors, twists `(B, 6)` ordered `(ω, v)` like
//! [`crate::kinematics::se3`]. Every function is built from candle tensor ops, so it runs on any
//! device and candle's autograd differentiates it. Branches (small angle, generic, near π) are
//! selected with `where_cond`, and each branch is evaluated on *sanitised* inputs in the rows it
//! does not own, so no unselected branch produces an infinite local derivative (which would turn
//! the masked zero gradient into NaN). Gradients are finite at zero error (θ = 0).

use candle_core::{D, DType, Result, Tensor};
use std::f64::consts::{FRAC_PI_4, PI};

/// `tan(π/8)`: above it `atan(u) = π/4 + atan((u - 1)/(u + 1))`.
const TAN_PI_8: f64 = 0.414_213_562_373_095_03;
/// Taylor terms of `atan` on `|v| ≤ tan(π/8)`: the remainder is below `0.4143⁴¹/41 ≈ 5e-18`.
const ATAN_TERMS: usize = 20;
/// Below `sin²θ = 1e-4` (θ < 0.01 rad, cos θ > 0) the series forms are used.
const SMALL_SIN_SQ: f64 = 1e-4;
/// At and below `cos θ = -0.9` the rotation axis is read from the symmetric part of `R`.
const NEAR_PI_COS: f64 = -0.9;

/// `mask ? a : b` for a `u8` mask of the same shape.
fn select(mask: &Tensor, a: &Tensor, b: &Tensor) -> Result<Tensor> {
    mask.where_cond(a, b)
}

fn full_like(t: &Tensor, v: f64) -> Result<Tensor> {
    t.ones_like()?.affine(0.0, v)
}

/// `atan(u)` for `u ∈ [0, 1]`, built from polynomials (candle has no `atan`).
pub fn atan_unit(u: &Tensor) -> Result<Tensor> {
    let big = u.gt(TAN_PI_8)?;
    let v = select(&big, &((u - 1.0)? / (u + 1.0)?)?, u)?;
    let v2 = v.sqr()?;
    // Horner on Σ (-1)^k v^{2k+1} / (2k+1).
    let mut acc = full_like(
        &v,
        if (ATAN_TERMS - 1) % 2 == 0 { 1.0 } else { -1.0 } / (2 * ATAN_TERMS - 1) as f64,
    )?;
    for k in (0..ATAN_TERMS - 1).rev() {
        let coef = if k % 2 == 0 { 1.0 } else { -1.0 } / (2 * k + 1) as f64;
        acc = (acc * &v2)?.affine(1.0, coef)?;
    }
    let base = select(&big, &full_like(&v, FRAC_PI_4)?, &v.zeros_like()?)?;
    base + (acc * v)?
}

/// `atan2(s, c)` for `s ≥ 0` and `s² + c² = 1` (an angle in `[0, π]`):
/// `2 atan(s/(1+c))` for `c ≥ 0`, `π - 2 atan(s/(1-c))` for `c < 0`; both arguments equal
/// `s/(1+|c|) ∈ [0, 1]`, finite everywhere.
pub fn angle_from_sin_cos(s: &Tensor, c: &Tensor) -> Result<Tensor> {
    let u = (s / (c.abs()? + 1.0)?)?;
    let a = (atan_unit(&u)? * 2.0)?;
    select(&c.ge(0.0)?, &a, &a.affine(-1.0, PI)?)
}

/// The entries `R[:, i, j]` of a `(B, 3, 3)` or `(B, 4, 4)` tensor as `(B,)` tensors.
fn entries3(t: &Tensor) -> Result<[[Tensor; 3]; 3]> {
    let e = |i: usize, j: usize| t.narrow(1, i, 1)?.narrow(2, j, 1)?.flatten_all();
    Ok([
        [e(0, 0)?, e(0, 1)?, e(0, 2)?],
        [e(1, 0)?, e(1, 1)?, e(1, 2)?],
        [e(2, 0)?, e(2, 1)?, e(2, 2)?],
    ])
}

fn cross(a: &[Tensor; 3], b: &[Tensor; 3]) -> Result<[Tensor; 3]> {
    Ok([
        ((&a[1] * &b[2])? - (&a[2] * &b[1])?)?,
        ((&a[2] * &b[0])? - (&a[0] * &b[2])?)?,
        ((&a[0] * &b[1])? - (&a[1] * &b[0])?)?,
    ])
}

/// SE(3) logarithm of `(B, 4, 4)` poses: `(B, 6)` twists `(ω, v)`, `v = J⁻¹(ω) p`
/// (same maps as [`crate::kinematics::se3::log`], `|ω| ≤ π`).
pub fn se3_log(t: &Tensor) -> Result<Tensor> {
    let b = t.dim(0)?;
    let r = entries3(t)?;
    let tr = |i: usize| t.narrow(1, i, 1)?.narrow(2, 3, 1)?.flatten_all();
    let p = [tr(0)?, tr(1)?, tr(2)?];
    let c = ((&r[0][0] + &r[1][1])? + &r[2][2])?
        .affine(0.5, -0.5)?
        .clamp(-1.0, 1.0)?;
    let w = [
        ((&r[2][1] - &r[1][2])? * 0.5)?,
        ((&r[0][2] - &r[2][0])? * 0.5)?,
        ((&r[1][0] - &r[0][1])? * 0.5)?,
    ];
    let ss = ((w[0].sqr()? + w[1].sqr()?)? + w[2].sqr()?)?;
    let one = full_like(&c, 1.0)?;
    let small = (ss.lt(SMALL_SIN_SQ)? * c.gt(0.0)?)?;
    let near_pi = c.le(NEAR_PI_COS)?;
    let c_pos = c.ge(0.0)?;

    // Rows that are not small-angle: s = sin θ and θ from (s, c), on sanitised inputs.
    let s_ns = select(&small, &one, &ss.maximum(1e-30)?)?.sqrt()?;
    let theta = angle_from_sin_cos(&s_ns, &c)?;

    // ω away from π: ω = (θ / sin θ) w, with the series asin(s)/s = 1 + s²/6 + 3s⁴/40 + 5s⁶/112.
    let ss_small = select(&small, &ss, &ss.zeros_like()?)?;
    let series = ss_small
        .affine(5.0 / 112.0, 3.0 / 40.0)?
        .mul(&ss_small)?
        .affine(1.0, 1.0 / 6.0)?
        .mul(&ss_small)?
        .affine(1.0, 1.0)?;
    let scale = select(&small, &series, &(&theta / &s_ns)?)?;

    // ω near π: the axis from the symmetric part, (S - c I)/(1 - c) = a aᵀ.
    let c_pi = select(&near_pi, &c, &full_like(&c, -1.0)?)?;
    let one_minus_c = c_pi.affine(-1.0, 1.0)?;
    let sym = |i: usize, j: usize| -> Result<Tensor> { (&r[i][j] + &r[j][i])? * 0.5 };
    let d: Vec<Tensor> = (0..3)
        .map(|k| (&r[k][k] - &c_pi)? / &one_minus_c)
        .collect::<Result<_>>()?;
    let m0 = (d[0].ge(&d[1])? * d[0].ge(&d[2])?)?;
    let m1 = (m0.eq(0.0)? * d[1].ge(&d[2])?)?;
    let m2 = (m0.eq(0.0)? * m1.eq(0.0)?)?;
    let masks = [m0, m1, m2];
    let mut axis: [Tensor; 3] = [c.zeros_like()?, c.zeros_like()?, c.zeros_like()?];
    for (k, mk) in masks.iter().enumerate() {
        let use_k = (mk * &near_pi)?;
        let dk = select(&use_k, &d[k], &one)?.sqrt()?;
        for (j, a) in axis.iter_mut().enumerate() {
            let num = if j == k {
                (&r[k][k] - &c_pi)?
            } else {
                sym(j, k)?
            };
            let cand = ((num / &one_minus_c)? / &dk)?;
            *a = select(&use_k, &cand, a)?;
        }
    }
    let dot = ((&axis[0] * &w[0])? + (&axis[1] * &w[1])? + (&axis[2] * &w[2])?)?;
    let sign = select(&dot.lt(0.0)?, &full_like(&c, -1.0)?, &one)?;
    let om = |j: usize| {
        select(
            &near_pi,
            &((&axis[j] * &sign)? * &theta)?,
            &(&w[j] * &scale)?,
        )
    };
    let omega = [om(0)?, om(1)?, om(2)?];

    // v = p - ½ ω×p + D ω×(ω×p), D = (1 - (θ/2)cot(θ/2))/θ².
    let theta2_small = ss_small
        .affine(4.0 / 35.0, 8.0 / 45.0)?
        .mul(&ss_small)?
        .affine(1.0, 1.0 / 3.0)?
        .mul(&ss_small)?
        .affine(1.0, 1.0)?
        .mul(&ss_small)?;
    let d_small = theta2_small
        .affine(1.0 / 30240.0, 1.0 / 720.0)?
        .mul(&theta2_small)?
        .affine(1.0, 1.0 / 12.0)?;
    let s_pos = select(&c_pos, &s_ns, &one)?;
    let c_neg = select(&c_pos, &full_like(&c, -1.0)?, &c)?;
    let half_cot = select(
        &c_pos,
        &((&theta * (&c + 1.0)?)? / (&s_pos * 2.0)?)?,
        &((&theta * &s_ns)? / (c_neg.affine(-2.0, 2.0))?)?,
    )?;
    let theta_safe = select(&small, &one, &theta)?;
    let d_big = (half_cot.affine(-1.0, 1.0)? / theta_safe.sqr()?)?;
    let dcoef = select(&small, &d_small, &d_big)?;
    let wp = cross(&omega, &p)?;
    let wwp = cross(&omega, &wp)?;
    let v: Vec<Tensor> = (0..3)
        .map(|j| (&p[j] - (&wp[j] * 0.5)?)? + (&wwp[j] * &dcoef)?)
        .collect::<Result<_>>()?;
    Tensor::stack(&[&omega[0], &omega[1], &omega[2], &v[0], &v[1], &v[2]], 1)?.reshape((b, 6))
}

/// Inverse of rigid `(B, 4, 4)` poses: `(Rᵀ, -Rᵀ p)`.
pub fn pose_inverse(t: &Tensor) -> Result<Tensor> {
    let b = t.dim(0)?;
    let rt = t.narrow(1, 0, 3)?.narrow(2, 0, 3)?.transpose(1, 2)?;
    let p = t.narrow(1, 0, 3)?.narrow(2, 3, 1)?;
    let pinv = rt.matmul(&p.contiguous()?)?.neg()?;
    let top = Tensor::cat(&[&rt.contiguous()?, &pinv], 2)?;
    let bottom = homogeneous_row(b, t.dtype(), t.device())?;
    Tensor::cat(&[&top, &bottom], 1)
}

/// The constant `(B, 1, 4)` row `[0, 0, 0, 1]`.
pub fn homogeneous_row(b: usize, dtype: DType, dev: &candle_core::Device) -> Result<Tensor> {
    Tensor::new(&[0.0f64, 0.0, 0.0, 1.0], dev)?
        .to_dtype(dtype)?
        .reshape((1, 1, 4))?
        .repeat((b, 1, 1))
}

/// The paper's `T_a ⊖ T_b = log(T_b⁻¹ T_a)` for `(B, 4, 4)` tensors, `(B, 6)` result.
pub fn ominus(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    se3_log(&pose_inverse(b)?.matmul(a)?)
}

/// Rotation matrices `(B, 3, 3)` from the continuous 6-D representation `(B, 6)` of Zhou et al.
/// (two columns orthonormalised by Gram–Schmidt), a smooth map for network outputs.
pub fn rotation_from_6d(x: &Tensor) -> Result<Tensor> {
    let a1 = x.narrow(1, 0, 3)?;
    let a2 = x.narrow(1, 3, 3)?;
    let norm =
        |v: &Tensor| -> Result<Tensor> { v.sqr()?.sum_keepdim(1)?.affine(1.0, 1e-12)?.sqrt() };
    let b1 = a1.broadcast_div(&norm(&a1)?)?;
    let proj = (&b1 * &a2)?.sum_keepdim(1)?;
    let u2 = (&a2 - b1.broadcast_mul(&proj)?)?;
    let b2 = u2.broadcast_div(&norm(&u2)?)?;
    let cr = |i: usize| b1.narrow(1, i, 1);
    let dr = |i: usize| b2.narrow(1, i, 1);
    let b3 = Tensor::cat(
        &[
            ((cr(1)? * dr(2)?)? - (cr(2)? * dr(1)?)?)?,
            ((cr(2)? * dr(0)?)? - (cr(0)? * dr(2)?)?)?,
            ((cr(0)? * dr(1)?)? - (cr(1)? * dr(0)?)?)?,
        ],
        1,
    )?;
    Tensor::stack(&[&b1, &b2, &b3], D::Minus1)
}

/// Assembles `(B, 4, 4)` poses from rotations `(B, 3, 3)` and translations `(B, 3)`.
pub fn pose_from_parts(r: &Tensor, p: &Tensor) -> Result<Tensor> {
    let b = r.dim(0)?;
    let top = Tensor::cat(&[r, &p.unsqueeze(2)?], 2)?;
    Tensor::cat(&[&top, &homogeneous_row(b, r.dtype(), r.device())?], 1)
}

/// Poses `(B, 4, 4)` from positions `(B, 3)` and URDF roll-pitch-yaw angles `(B, 3)`,
/// `R = Rz(yaw) Ry(pitch) Rx(roll)`; differentiable in both.
pub fn pose_from_xyz_rpy(xyz: &Tensor, rpy: &Tensor) -> Result<Tensor> {
    let b = xyz.dim(0)?;
    let ang = |i: usize| rpy.narrow(1, i, 1);
    let (r, p, y) = (ang(0)?, ang(1)?, ang(2)?);
    let (sr, cr, sp, cp, sy, cy) = (r.sin()?, r.cos()?, p.sin()?, p.cos()?, y.sin()?, y.cos()?);
    let rows = [
        [
            (&cy * &cp)?,
            ((&cy * &sp)? * &sr - (&sy * &cr)?)?,
            ((&cy * &sp)? * &cr + (&sy * &sr)?)?,
        ],
        [
            (&sy * &cp)?,
            ((&sy * &sp)? * &sr + (&cy * &cr)?)?,
            ((&sy * &sp)? * &cr - (&cy * &sr)?)?,
        ],
        [sp.neg()?, (&cp * &sr)?, (&cp * &cr)?],
    ];
    let flat: Vec<&Tensor> = rows.iter().flatten().collect();
    let rot = Tensor::cat(&flat, 1)?.reshape((b, 3, 3))?;
    pose_from_parts(&rot, xyz)
}
