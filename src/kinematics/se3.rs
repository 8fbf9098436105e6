//! The rigid-motion group SE(3), its Lie algebra se(3), and the paper's pose operators.
//!
//! **Twist ordering, used everywhere in `pfg`: angular first, `ξ = (ω, v) ∈ R⁶`.**
//! Rows 0..3 of a twist, a Jacobian or an adjoint are angular, rows 3..6 linear
//! (the Modern Robotics / Lynch & Park convention for products of exponentials).
//!
//! The paper's operators (Sec. III-B, eq. (3)–(4)):
//! - `T_a ⊖ T_b = log(T_b⁻¹ T_a) ∈ R⁶` ([`ominus`]): the body-frame twist that moves `T_b` onto `T_a`;
//! - `T ⊕ ξ = T · exp(ξ)` ([`oplus`]), so `T_b ⊕ (T_a ⊖ T_b) = T_a`.

use super::so3;
use crate::math::{Mat3, Mat4, Mat6, Pose, Real, Rot3, Twist, Vec3};
use nalgebra as na;

/// Angular part `ω` of a twist.
#[inline]
pub fn angular(xi: &Twist) -> Vec3 {
    Vec3::new(xi[0], xi[1], xi[2])
}

/// Linear part `v` of a twist.
#[inline]
pub fn linear(xi: &Twist) -> Vec3 {
    Vec3::new(xi[3], xi[4], xi[5])
}

/// Assembles a twist from its angular and linear parts.
#[inline]
pub fn twist(w: &Vec3, v: &Vec3) -> Twist {
    Twist::new(w.x, w.y, w.z, v.x, v.y, v.z)
}

/// The 4×4 matrix `[ξ] = [[ω], v; 0, 0]` of se(3).
pub fn hat(xi: &Twist) -> Mat4 {
    let mut m = Mat4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&so3::hat(&angular(xi)));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&linear(xi));
    m
}

/// Inverse of [`hat`].
pub fn vee(m: &Mat4) -> Twist {
    let w = so3::vee(&m.fixed_view::<3, 3>(0, 0).into_owned());
    twist(&w, &Vec3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]))
}

/// Exponential map se(3) → SE(3): `exp(ξ) = (exp(ω), J(ω) v)` with `J` the SO(3) left Jacobian.
///
/// ```
/// # use pfg::kinematics::se3; use pfg::math::Twist;
/// let xi = Twist::new(0.1, -0.2, 0.3, 1.0, 2.0, -0.5);
/// assert!((se3::log(&se3::exp(&xi)) - xi).norm() < 1e-12);
/// ```
pub fn exp(xi: &Twist) -> Pose {
    let w = angular(xi);
    let p = so3::left_jacobian(&w) * linear(xi);
    Pose::from_parts(na::Translation3::from(p), so3::exp(&w))
}

/// Logarithm SE(3) → se(3): `log(T) = (ω, J⁻¹(ω) p)` with `ω = log(R)`, `|ω| ≤ π`.
pub fn log(t: &Pose) -> Twist {
    let (w, theta, sin, cos) = so3::log_with_trig(&t.rotation);
    let v = so3::left_jacobian_inverse_apply(&w, theta, sin, cos, &t.translation.vector);
    twist(&w, &v)
}

/// `exp(S θ)` for a joint screw `S = (ω, v)` with `|ω| = 1` (revolute) or `ω = 0, |v| = 1`
/// (prismatic); skips the normalisation that [`exp`] needs for general twists.
///
/// `R = I + sin θ [ω] + (1 - cos θ)[ω]²`, `p = (I θ + (1 - cos θ)[ω] + (θ - sin θ)[ω]²) v`.
#[inline]
pub fn exp_unit_screw(s: &Twist, theta: Real) -> Pose {
    let w = angular(s);
    let v = linear(s);
    if w.x == 0.0 && w.y == 0.0 && w.z == 0.0 {
        return Pose::from_parts(na::Translation3::from(v * theta), Rot3::identity());
    }
    let (sn, cs) = theta.sin_cos();
    let k = so3::hat(&w);
    let k2 = k * k;
    let r = Mat3::identity() + k * sn + k2 * (1.0 - cs);
    let p = v * theta + k * v * (1.0 - cs) + k2 * v * (theta - sn);
    Pose::from_parts(na::Translation3::from(p), Rot3::from_matrix_unchecked(r))
}

/// Adjoint matrix `Ad_T = [[R, 0], [[p] R, R]]`, so that `Ad_T ξ` expresses in frame `a` a
/// twist given in frame `b` (for `T = T_ab`).
pub fn adjoint(t: &Pose) -> Mat6 {
    let r = t.rotation.matrix();
    let pr = so3::hat(&t.translation.vector) * r;
    let mut m = Mat6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&pr);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(r);
    m
}

/// `Ad_T ξ = (R ω, p × R ω + R v)` without forming the 6×6 matrix.
#[inline]
pub fn adjoint_apply(t: &Pose, xi: &Twist) -> Twist {
    let rw = t.rotation * angular(xi);
    let rv = t.rotation * linear(xi);
    twist(&rw, &(t.translation.vector.cross(&rw) + rv))
}

/// `Ad_{T⁻¹} ξ = (Rᵀ ω, Rᵀ (v - p × ω))` without inverting `T`.
#[inline]
pub fn adjoint_inverse_apply(t: &Pose, xi: &Twist) -> Twist {
    let w = angular(xi);
    let v = linear(xi);
    let rt_w = t.rotation.inverse_transform_vector(&w);
    let rt_v = t
        .rotation
        .inverse_transform_vector(&(v - t.translation.vector.cross(&w)));
    twist(&rt_w, &rt_v)
}

/// Small adjoint (Lie bracket matrix) `ad_ξ = [[ω], 0; [v], [ω]]`, `ad_ξ η = [ξ, η]`.
pub fn ad(xi: &Twist) -> Mat6 {
    let wh = so3::hat(&angular(xi));
    let mut m = Mat6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&wh);
    m.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&so3::hat(&linear(xi)));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&wh);
    m
}

/// The paper's pose difference `T_a ⊖ T_b = log(T_b⁻¹ T_a)`: the twist, in the body frame of
/// `T_b`, whose exponential carries `T_b` onto `T_a`.
#[inline]
pub fn ominus(a: &Pose, b: &Pose) -> Twist {
    log(&(b.inverse() * a))
}

/// The paper's pose composition `T ⊕ ξ = T · exp(ξ)` (a body-frame increment).
#[inline]
pub fn oplus(t: &Pose, xi: &Twist) -> Pose {
    t * exp(xi)
}

/// Converts a pose to its homogeneous 4×4 matrix.
pub fn to_matrix(t: &Pose) -> Mat4 {
    t.to_homogeneous()
}

/// The rotation part of `T_a ⊖ T_b` as an angle (SO(3) geodesic distance) \[rad\] and the
/// Euclidean distance of the origins \[m\].
pub fn pose_distance(a: &Pose, b: &Pose) -> (Real, Real) {
    (
        so3::geodesic_distance(&a.rotation, &b.rotation),
        (a.translation.vector - b.translation.vector).norm(),
    )
}

/// Left Jacobian of SE(3), `J_l(ξ) = [[J(ω), 0], [Q(ω, v), J(ω)]]` for `ξ = (ω, v)`, with `J` the
/// SO(3) left Jacobian and Barfoot's `Q` (*State Estimation for Robotics*, eq. 7.86):
///
/// `Q = ½[v] + a([ω][v] + [v][ω] + [ω][v][ω]) + b([ω]²[v] + [v][ω]² - 3[ω][v][ω])
///      + d([ω][v][ω]² + [ω]²[v][ω])`,
/// `a = (θ - sin θ)/θ³`, `b = (θ²/2 + cos θ - 1)/θ⁴`, `d = (2θ - 3 sin θ + θ cos θ)/(2θ⁵)`.
///
/// It relates left perturbations: `log(exp(ε) exp(ξ)) ≈ ξ + J_l(ξ)⁻¹ ε`.
pub fn left_jacobian(xi: &Twist) -> Mat6 {
    let w = angular(xi);
    let v = linear(xi);
    let t2 = w.norm_squared();
    let (a, b, d) = if t2 < 0.09 {
        // The closed forms cancel badly below θ ≈ 0.3; their series to θ⁶ are exact to 1e-12 there.
        let t4 = t2 * t2;
        let t6 = t4 * t2;
        (
            1.0 / 6.0 - t2 / 120.0 + t4 / 5040.0 - t6 / 362880.0,
            1.0 / 24.0 - t2 / 720.0 + t4 / 40320.0 - t6 / 3628800.0,
            1.0 / 120.0 - t2 / 2520.0 + t4 / 120960.0 - t6 / 9979200.0,
        )
    } else {
        let t = t2.sqrt();
        let (s, co) = t.sin_cos();
        (
            (t - s) / (t2 * t),
            (0.5 * t2 + co - 1.0) / (t2 * t2),
            (2.0 * t - 3.0 * s + t * co) / (2.0 * t2 * t2 * t),
        )
    };
    let wh = so3::hat(&w);
    let vh = so3::hat(&v);
    let wvw = wh * vh * wh;
    let q = vh * 0.5
        + (wh * vh + vh * wh + wvw) * a
        + (wh * wh * vh + vh * wh * wh - wvw * 3.0) * b
        + (wvw * wh + wh * wvw) * d;
    let j = so3::left_jacobian(&w);
    let mut m = Mat6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&j);
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&q);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&j);
    m
}

/// Inverse of [`left_jacobian`]: `[[J⁻¹, 0], [-J⁻¹ Q J⁻¹, J⁻¹]]`.
pub fn left_jacobian_inverse(xi: &Twist) -> Mat6 {
    let m = left_jacobian(xi);
    let ji = so3::left_jacobian_inverse(&angular(xi));
    let q = m.fixed_view::<3, 3>(3, 0).into_owned();
    let mut out = Mat6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&ji);
    out.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-(ji * q * ji)));
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&ji);
    out
}
