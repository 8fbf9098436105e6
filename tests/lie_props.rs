//! Property tests of so(3)/SO(3) and se(3)/SE(3): exp/log round trips both ways, the adjoint
//! identities, and the paper's ⊕/⊖ operators; plus the edge cases θ = 0 and θ = π.

use approx::assert_relative_eq;
use pfg::kinematics::{se3, so3};
use pfg::math::{Pose, Twist, Vec3};
use proptest::prelude::*;
use std::f64::consts::PI;

fn vec3(max: f64) -> impl Strategy<Value = Vec3> {
    (-max..max, -max..max, -max..max).prop_map(|(a, b, c)| Vec3::new(a, b, c))
}

/// Rotation vectors with angle strictly below π (where log is the inverse of exp).
fn rotvec() -> impl Strategy<Value = Vec3> {
    (vec3(1.0), 0.0..(PI - 1e-6)).prop_filter_map("non-zero axis", |(a, t)| {
        (a.norm() > 1e-3).then(|| a.normalize() * t)
    })
}

fn twist() -> impl Strategy<Value = Twist> {
    (rotvec(), vec3(2.0)).prop_map(|(w, v)| se3::twist(&w, &v))
}

fn pose() -> impl Strategy<Value = Pose> {
    twist().prop_map(|x| se3::exp(&x))
}

proptest! {
    /// `ad_ξ η` is the Lie bracket: `hat(ad_ξ η) = hat(ξ) hat(η) − hat(η) hat(ξ)`.
    #[test]
    fn se3_ad_is_the_lie_bracket(x in twist(), y in twist()) {
        let lhs = se3::hat(&(se3::ad(&x) * y));
        let rhs = se3::hat(&x) * se3::hat(&y) - se3::hat(&y) * se3::hat(&x);
        prop_assert!((lhs - rhs).amax() < 1e-9 * (1.0 + rhs.amax()));
    }

    #[test]
    fn so3_log_exp_is_identity(w in rotvec()) {
        prop_assert!((so3::log(&so3::exp(&w)) - w).norm() < 1e-9);
    }

    #[test]
    fn so3_exp_log_is_identity(w in rotvec()) {
        let r = so3::exp(&w);
        prop_assert!((so3::exp(&so3::log(&r)).matrix() - r.matrix()).amax() < 1e-12);
    }

    #[test]
    fn so3_exp_is_orthonormal(w in vec3(10.0)) {
        let r = so3::exp(&w);
        prop_assert!((r.matrix().transpose() * r.matrix() - pfg::math::Mat3::identity()).amax() < 1e-12);
        prop_assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn so3_left_jacobian_inverse(w in rotvec()) {
        let prod = so3::left_jacobian(&w) * so3::left_jacobian_inverse(&w);
        prop_assert!((prod - pfg::math::Mat3::identity()).amax() < 1e-9);
    }

    #[test]
    fn se3_log_exp_is_identity(x in twist()) {
        prop_assert!((se3::log(&se3::exp(&x)) - x).norm() < 1e-8);
    }

    #[test]
    fn se3_exp_log_is_identity(t in pose()) {
        let back = se3::exp(&se3::log(&t));
        prop_assert!((back.to_homogeneous() - t.to_homogeneous()).amax() < 1e-11);
    }

    #[test]
    fn se3_hat_vee_round_trip(x in twist()) {
        prop_assert_eq!(se3::vee(&se3::hat(&x)), x);
    }

    /// `T exp(ξ) T⁻¹ = exp(Ad_T ξ)`.
    #[test]
    fn adjoint_conjugation_identity(t in pose(), x in twist()) {
        let lhs = t * se3::exp(&x) * t.inverse();
        let rhs = se3::exp(&(se3::adjoint(&t) * x));
        prop_assert!((lhs.to_homogeneous() - rhs.to_homogeneous()).amax() < 1e-10);
    }

    /// `Ad_{AB} = Ad_A Ad_B`, `Ad_{T⁻¹} = Ad_T⁻¹`, and the matrix-free forms agree.
    #[test]
    fn adjoint_homomorphism(a in pose(), b in pose(), x in twist()) {
        prop_assert!((se3::adjoint(&(a * b)) - se3::adjoint(&a) * se3::adjoint(&b)).amax() < 1e-10);
        prop_assert!((se3::adjoint(&a.inverse()) * se3::adjoint(&a) - pfg::math::Mat6::identity()).amax() < 1e-10);
        prop_assert!((se3::adjoint_apply(&a, &x) - se3::adjoint(&a) * x).amax() < 1e-12);
        prop_assert!((se3::adjoint_inverse_apply(&a, &x) - se3::adjoint(&a.inverse()) * x).amax() < 1e-11);
    }

    /// `T_b ⊕ (T_a ⊖ T_b) = T_a` and `(T ⊕ ξ) ⊖ T = ξ`.
    #[test]
    fn oplus_ominus_are_inverse(a in pose(), b in pose(), x in twist()) {
        let back = se3::oplus(&b, &se3::ominus(&a, &b));
        prop_assert!((back.to_homogeneous() - a.to_homogeneous()).amax() < 1e-10);
        prop_assert!((se3::ominus(&se3::oplus(&a, &x), &a) - x).norm() < 1e-8);
    }

    #[test]
    fn unit_screw_exp_matches_general_exp(w in vec3(1.0), p in vec3(1.0), theta in -6.0..6.0f64) {
        prop_assume!(w.norm() > 1e-3);
        let w = w.normalize();
        let s = se3::twist(&w, &(-w.cross(&p)));
        let a = se3::exp_unit_screw(&s, theta);
        let b = se3::exp(&(s * theta));
        prop_assert!((a.to_homogeneous() - b.to_homogeneous()).amax() < 1e-12);
    }
}

#[test]
fn exp_and_log_are_exact_at_zero() {
    let r = so3::exp(&Vec3::zeros());
    assert_eq!(*r.matrix(), pfg::math::Mat3::identity());
    assert_eq!(so3::log(&r), Vec3::zeros());
    assert_eq!(se3::log(&Pose::identity()), Twist::zeros());
    // Tiny angles: first-order accurate, no 0/0.
    let w = Vec3::new(1e-12, -2e-12, 3e-12);
    assert_relative_eq!(so3::log(&so3::exp(&w)), w, max_relative = 1e-9);
    let x = se3::twist(&w, &Vec3::new(0.1, 0.2, 0.3));
    assert_relative_eq!(se3::log(&se3::exp(&x)), x, max_relative = 1e-9);
}

#[test]
fn log_is_accurate_at_and_near_pi() {
    for axis in [
        Vec3::x(),
        Vec3::y(),
        Vec3::z(),
        Vec3::new(1.0, -2.0, 0.5).normalize(),
        Vec3::new(-0.3, 0.1, -0.9).normalize(),
    ] {
        for theta in [PI, PI - 1e-9, PI - 1e-6, PI - 1e-3, 3.0] {
            let w = axis * theta;
            let back = so3::log(&so3::exp(&w));
            assert!(back.iter().all(|v| v.is_finite()));
            // At exactly π, ω and -ω give the same rotation.
            let err = (back - w).norm().min(if theta == PI {
                (back + w).norm()
            } else {
                f64::INFINITY
            });
            assert!(
                err < 1e-7,
                "axis {axis:?} θ {theta}: log gave {back:?}, error {err:e}"
            );
            let x = se3::twist(&w, &Vec3::new(0.3, -0.2, 0.1));
            let t = se3::exp(&x);
            let back_t = se3::exp(&se3::log(&t));
            assert!((back_t.to_homogeneous() - t.to_homogeneous()).amax() < 1e-9);
        }
    }
}

#[test]
fn geodesic_distance_of_known_rotation() {
    let a = so3::exp(&Vec3::new(0.0, 0.0, 0.4));
    let b = so3::exp(&Vec3::new(0.0, 0.0, -0.7));
    assert_relative_eq!(so3::geodesic_distance(&a, &b), 1.1, epsilon = 1e-12);
}

#[test]
fn se3_log_is_accurate_across_small_angles() {
    for theta in [1e-10, 1e-8, 1e-6, 9.9e-5, 1.01e-4, 1e-3, 1e-2, 0.1] {
        for axis in [Vec3::x(), Vec3::new(0.3, -0.5, 0.8).normalize()] {
            let x = se3::twist(&(axis * theta), &Vec3::new(0.7, -1.2, 0.4));
            let back = se3::log(&se3::exp(&x));
            assert!(
                (back - x).norm() < 1e-12,
                "θ {theta}: error {:e}",
                (back - x).norm()
            );
        }
    }
}

proptest! {
    /// `log(exp(ε) exp(ξ)) - ξ ≈ J_l(ξ)⁻¹ ε` to second order, checked by central differences.
    #[test]
    fn se3_left_jacobian_inverse_matches_finite_differences(x in twist(), k in 0usize..6) {
        let x = if k == 0 { x * 1e-4 } else { x };
        let h = 1e-6;
        let mut e = Twist::zeros();
        e[k] = h;
        let fd = (se3::log(&(se3::exp(&e) * se3::exp(&x))) - se3::log(&(se3::exp(&(-e)) * se3::exp(&x)))) / (2.0 * h);
        let col = se3::left_jacobian_inverse(&x).column(k).into_owned();
        prop_assert!((fd - col).amax() < 1e-6 * (1.0 + col.amax()), "fd {fd:?} vs {col:?}");
        prop_assert!((se3::left_jacobian(&x) * se3::left_jacobian_inverse(&x) - pfg::math::Mat6::identity()).amax() < 1e-9);
    }
}

fn inertial() -> impl Strategy<Value = pfg::kinematics::Inertial> {
    // A box of random mass and sides, rotated by a random pose, so the inertia is a general
    // positive-definite matrix about a general COM.
    (
        0.1f64..10.0,
        vec3(0.5),
        (0.05f64..1.0, 0.05f64..1.0, 0.05f64..1.0),
        pose(),
    )
        .prop_map(|(m, c, (a, b, h), p)| {
            let i = pfg::math::Mat3::from_diagonal(&Vec3::new(
                m * (b * b + h * h) / 12.0,
                m * (a * a + h * h) / 12.0,
                m * (a * a + b * b) / 12.0,
            ));
            pfg::kinematics::Inertial {
                mass: m,
                com: c,
                inertia: i,
            }
            .transformed(&p)
        })
}

proptest! {
    #[test]
    fn inertial_without_undoes_combine(a in inertial(), b in inertial()) {
        // (a ∪ b) \ b = a, and (a \ b) ∪ b = a where a \ b is a body.
        let ab = a.combine(&b);
        let back = ab.without(&b).expect("a remains");
        prop_assert!((back.mass - a.mass).abs() < 1e-9);
        prop_assert!((back.com - a.com).norm() < 1e-9);
        prop_assert!((back.inertia - a.inertia).amax() < 1e-9 * (1.0 + a.inertia.amax()));
        if let Some(rest) = ab.without(&a) {
            let again = rest.combine(&a);
            prop_assert!((again.inertia - ab.inertia).amax() < 1e-9 * (1.0 + ab.inertia.amax()));
        }
    }
}

#[test]
fn inertial_without_refuses_what_is_not_a_body() {
    let a = pfg::kinematics::Inertial {
        mass: 1.0,
        com: Vec3::zeros(),
        inertia: pfg::math::Mat3::identity() * 0.01,
    };
    // All the mass, or a part far out whose parallel-axis term exceeds the whole inertia.
    assert!(a.without(&a).is_none());
    let far = pfg::kinematics::Inertial {
        mass: 0.5,
        com: Vec3::new(2.0, 0.0, 0.0),
        inertia: pfg::math::Mat3::identity() * 1e-4,
    };
    assert!(a.without(&far).is_none());
}

/// `pose_distance` is the rotation angle between the two frames and the distance of their
/// origins: a 0.3 rad turn about z and a 3-4-0 m offset give (0.3, 5), in either order.
#[test]
fn pose_distance_is_the_geodesic_angle_and_the_origin_distance() {
    let a = pfg::math::pose_from_xyz_rpy([1.0, 2.0, 0.5], [0.2, -0.1, 0.4]);
    let turn = pfg::math::pose_from_xyz_rpy([0.0; 3], [0.0, 0.0, 0.3]);
    let b = Pose::translation(3.0, 4.0, 0.0) * a * turn;
    let (angle, dist) = se3::pose_distance(&a, &b);
    assert_relative_eq!(angle, 0.3, epsilon = 1e-12);
    assert_relative_eq!(dist, 5.0, epsilon = 1e-12);
    let (angle2, dist2) = se3::pose_distance(&b, &a);
    assert_relative_eq!(angle2, angle, epsilon = 1e-12);
    assert_relative_eq!(dist2, dist, epsilon = 1e-12);
}
