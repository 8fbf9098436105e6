//! The rotation group SO(3) and its Lie algebra so(3).
//!
//! An element of so(3) is written as its axis-angle vector `ω ∈ R³` (`θ = |ω|`, axis `ω/θ`).
//! All functions are accurate and finite at `θ = 0` (Taylor expansions below a small-angle
//! threshold) and at `θ = π` (the axis is read from the symmetric part of `R` there).

use crate::math::{Mat3, Real, Rot3, Vec3};

/// Below this angle \[rad\] the closed forms are replaced by their Taylor series.
const SMALL_ANGLE: Real = 1e-4;
/// Above this cosine the axis is read from the skew part of `R`, below it from the symmetric
/// part (`cos θ = -0.9` ⇔ `θ ≈ 2.69 rad`), where the skew part vanishes as `θ → π`.
const SYMMETRIC_BRANCH_COS: Real = -0.9;

/// Skew-symmetric matrix `[ω]` with `[ω] x = ω × x`.
///
/// ```
/// # use pfg::kinematics::so3; use pfg::math::Vec3;
/// let w = Vec3::new(1.0, 2.0, 3.0);
/// let x = Vec3::new(-0.5, 0.1, 4.0);
/// assert!((so3::hat(&w) * x - w.cross(&x)).norm() < 1e-15);
/// ```
#[inline]
pub fn hat(w: &Vec3) -> Mat3 {
    Mat3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Inverse of [`hat`]: reads `ω` from the skew part of `m` (`vee((m - mᵀ)/2)`).
#[inline]
pub fn vee(m: &Mat3) -> Vec3 {
    Vec3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// `(sin θ / θ, (1 - cos θ) / θ²)` for `θ² = theta_sq`, with series near zero.
#[inline]
fn rodrigues_coefficients(theta_sq: Real) -> (Real, Real) {
    if theta_sq < SMALL_ANGLE * SMALL_ANGLE {
        (
            1.0 - theta_sq / 6.0 + theta_sq * theta_sq / 120.0,
            0.5 - theta_sq / 24.0 + theta_sq * theta_sq / 720.0,
        )
    } else {
        let theta = theta_sq.sqrt();
        let (s, c) = theta.sin_cos();
        (s / theta, (1.0 - c) / theta_sq)
    }
}

/// Exponential map so(3) → SO(3) (Rodrigues): `R = I + (sin θ/θ)[ω] + ((1 - cos θ)/θ²)[ω]²`.
///
/// ```
/// # use pfg::kinematics::so3; use pfg::math::Vec3;
/// let r = so3::exp(&Vec3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
/// assert!((r * Vec3::x() - Vec3::y()).norm() < 1e-15);
/// ```
pub fn exp(w: &Vec3) -> Rot3 {
    let (a, b) = rodrigues_coefficients(w.norm_squared());
    let k = hat(w);
    Rot3::from_matrix_unchecked(Mat3::identity() + k * a + k * k * b)
}

/// Logarithm SO(3) → so(3): the axis-angle vector `ω` with `θ = |ω| ∈ [0, π]` and `exp(ω) = R`.
///
/// `θ = atan2(|vee(R)|, (tr R - 1)/2)` is well conditioned everywhere; the axis comes from
/// the skew part for `cos θ > -0.9` and from `(R + Rᵀ)/2 - cos θ I = (1 - cos θ) a aᵀ` beyond.
///
/// ```
/// # use pfg::kinematics::so3; use pfg::math::Vec3;
/// let w = Vec3::new(0.3, -3.0, 0.2).normalize() * 3.14159;
/// assert!((so3::log(&so3::exp(&w)) - w).norm() < 1e-12);
/// ```
pub fn log(r: &Rot3) -> Vec3 {
    log_with_trig(r).0
}

/// [`log`] also returning `(θ, sin θ, cos θ)`, which [`super::se3::log`] reuses.
pub(crate) fn log_with_trig(r: &Rot3) -> (Vec3, Real, Real, Real) {
    let m = r.matrix();
    let cos = ((m.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let skew = vee(m); // = sin θ · a
    let sin = skew.norm();
    let theta = sin.atan2(cos);
    let w = if cos > SYMMETRIC_BRANCH_COS {
        // θ/sin θ, with its series near zero.
        let scale = if theta < SMALL_ANGLE {
            1.0 + theta * theta / 6.0
        } else {
            theta / sin
        };
        skew * scale
    } else {
        let sym = (m + m.transpose()) * 0.5;
        let aat = (sym - Mat3::identity() * cos) / (1.0 - cos);
        let k = (0..3)
            .max_by(|&i, &j| aat[(i, i)].total_cmp(&aat[(j, j)]))
            .unwrap_or(0);
        let mut axis: Vec3 =
            aat.column(k).into_owned() / aat[(k, k)].max(Real::MIN_POSITIVE).sqrt();
        axis.normalize_mut();
        if axis.dot(&skew) < 0.0 {
            axis = -axis;
        }
        axis * theta
    };
    (w, theta, sin, cos)
}

/// `J⁻¹(ω) v = v - ½ ω × v + D ω × (ω × v)` with `D = (1 - (θ/2) cot(θ/2))/θ²`, from the
/// already known `sin θ`, `cos θ`: `(θ/2) cot(θ/2) = θ (1 + cos θ) / (2 sin θ)` for `cos θ ≥ 0`
/// (no cancellation in `1 - cos θ` at small angles) and `θ sin θ / (2 (1 - cos θ))` beyond
/// (no 0/0 at `θ = π`).
pub(crate) fn left_jacobian_inverse_apply(
    w: &Vec3,
    theta: Real,
    sin: Real,
    cos: Real,
    v: &Vec3,
) -> Vec3 {
    let d = if theta < SMALL_ANGLE {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        let half_cot = if cos >= 0.0 {
            theta * (1.0 + cos) / (2.0 * sin)
        } else {
            theta * sin / (2.0 * (1.0 - cos))
        };
        (1.0 - half_cot) / (theta * theta)
    };
    let wv = w.cross(v);
    v - wv * 0.5 + w.cross(&wv) * d
}

/// Left Jacobian of SO(3): `J(ω) = I + ((1 - cos θ)/θ²)[ω] + ((θ - sin θ)/θ³)[ω]²`.
///
/// It maps `v` to the translation of `exp((ω, v))` in SE(3) and relates `d exp(ω)` to a
/// space-frame angular velocity.
pub fn left_jacobian(w: &Vec3) -> Mat3 {
    let t2 = w.norm_squared();
    let (b, c) = if t2 < SMALL_ANGLE * SMALL_ANGLE {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        let (s, co) = t.sin_cos();
        ((1.0 - co) / t2, (t - s) / (t2 * t))
    };
    let k = hat(w);
    Mat3::identity() + k * b + k * k * c
}

/// Inverse of [`left_jacobian`]: `J⁻¹(ω) = I - ½[ω] + ((1 - (θ/2) cot(θ/2))/θ²)[ω]²`,
/// finite for `θ < 2π` (the range of [`log`] is `θ ≤ π`).
pub fn left_jacobian_inverse(w: &Vec3) -> Mat3 {
    let t2 = w.norm_squared();
    let d = if t2 < SMALL_ANGLE * SMALL_ANGLE {
        1.0 / 12.0 + t2 / 720.0
    } else {
        let t = t2.sqrt();
        let half = 0.5 * t;
        (1.0 - half * half.cos() / half.sin()) / t2
    };
    let k = hat(w);
    Mat3::identity() - k * 0.5 + k * k * d
}

/// Geodesic distance on SO(3): the rotation angle of `R_aᵀ R_b`, in `[0, π]` \[rad\].
pub fn geodesic_distance(a: &Rot3, b: &Rot3) -> Real {
    log(&(a.inverse() * b)).norm()
}
