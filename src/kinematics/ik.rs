//! Damped least-squares inverse kinematics: the paper's Algorithm 1.
//!
//! For the target `ᴮT_t` and the warm start `q ← ^{ideal}q_{t-1}`, at most `max_iterations` times:
//!
//! 1. `ᴮT = FK(q)`, `e = ᴮT_t ⊖ ᴮT = log(ᴮT⁻¹ ᴮT_t)` (a body-frame twist, `(ω, v)`);
//! 2. `E = ½ eᵀ W_e e`; if `E ≤ tolerance` return `(q, true)`;
//! 3. zero the column `i` of the body Jacobian `J` of every joint at a limit;
//! 4. `D = Jᵀ W_e J + ½ (eᵀ W_e e + δ) I`, `g = Jᵀ W_e e`, `q ← q + D⁻¹ g`;
//!
//! and when no iterate met the tolerance return `(q_real, false)`.
//!
//! Implementation notes. The step is computed as `D⁻¹ g = J̃ᵀ (J̃ J̃ᵀ + λ I₆)⁻¹ ẽ` with
//! `J̃ = W_e^{½} J`, `ẽ = W_e^{½} e`, `λ = ½(eᵀW_e e + δ)` — the push-through identity
//! `(AB + λI)⁻¹A = A(BA + λI)⁻¹`, exact for any `n`, which turns the `n×n` solve into a 6×6
//! Cholesky on the stack (`tests/ik.rs` checks it against the literal `n×n` formula). After each
//! step `q` is clamped into the limits (option [`IkOptions::clamp_to_limits`]) so that the
//! returned solution lies in `Θ_arm`; a joint then "reaches its limit" when it sits on a bound.

use super::chain::{Chain, MAX_DOF};
use super::se3;
use crate::error::{Error, Result};
use crate::math::{Mat6, Pose, Real, Twist};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// What Algorithm 1 does with the Jacobian column of a joint sitting on a limit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitColumns {
    /// Zero the column of every joint at a limit (the paper's Algorithm 1; the default). Such a
    /// joint then stays on its bound for the rest of the solve.
    Zero,
    /// Zero the column only where the error gradient `(JᵀW_e e)_i` points out of the joint's
    /// range (the binding set of projected Newton methods), so joints can leave a bound and the
    /// iteration converges to a KKT point of the box-constrained problem. Not in the paper.
    ZeroIfOutward,
    /// Never zero columns (plain damped least squares with clamping).
    Keep,
}

/// Options of the DLS solver. Defaults reproduce Algorithm 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IkOptions {
    /// Maximum iterations (FK evaluations) per solve. Default 10 (Algorithm 1, line 2).
    pub max_iterations: usize,
    /// Success threshold on `E = ½ eᵀ W_e e`. Default 0.001 (Algorithm 1, line 6). With unit
    /// weights this is `|e| ≤ 0.0447` (about 4.5 cm or 2.6° in exponential coordinates).
    pub tolerance: Real,
    /// Diagonal of the twist-error weight `W_e`, ordered `(ω_x, ω_y, ω_z, v_x, v_y, v_z)`.
    /// Default all ones (the paper gives no values). Entries must be `≥ 0`.
    pub weights: [Real; 6],
    /// The damping offset `δ` of `D = JᵀW_eJ + ½(eᵀW_e e + δ)I`. Default 0.002, so the damping
    /// never drops below 0.001 (the constant of Unitree's Z1 controller).
    pub delta: Real,
    /// Factor `c` of the error term in the damping `λ = c · ½eᵀW_e e + ½δ`. Default 1 (the
    /// paper's `½(eᵀW_e e + δ)`); 0 gives plain Levenberg–Marquardt damping `½δ`, which
    /// converges faster to a residual minimum when the target is out of reach.
    pub error_damping: Real,
    /// Treatment of joints at a limit. Default [`LimitColumns::Zero`] (the paper).
    pub limit_columns: LimitColumns,
    /// Clamp `q` into the joint limits after every step. Default `true`.
    pub clamp_to_limits: bool,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            max_iterations: 10,
            tolerance: 1e-3,
            weights: [1.0; 6],
            delta: 2e-3,
            error_damping: 1.0,
            limit_columns: LimitColumns::Zero,
            clamp_to_limits: true,
        }
    }
}

impl IkOptions {
    /// Checks the options: finite, non-negative weights with at least one positive, a positive
    /// tolerance and `δ > 0` (the damped matrix must stay invertible).
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, message: String| {
            Err(Error::InvalidArgument {
                what: format!("IkOptions.{what}"),
                message,
            })
        };
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return bad(
                "tolerance",
                format!("must be finite and > 0, got {}", self.tolerance),
            );
        }
        if !(self.delta.is_finite() && self.delta > 0.0) {
            return bad(
                "delta",
                format!("must be finite and > 0, got {}", self.delta),
            );
        }
        if !(self.error_damping.is_finite() && self.error_damping >= 0.0) {
            return bad(
                "error_damping",
                format!("must be finite and >= 0, got {}", self.error_damping),
            );
        }
        if self.weights.iter().any(|w| !(w.is_finite() && *w >= 0.0))
            || self.weights.iter().all(|w| *w == 0.0)
        {
            return bad(
                "weights",
                format!(
                    "must be finite, >= 0 and not all zero, got {:?}",
                    self.weights
                ),
            );
        }
        Ok(())
    }
}

/// Diagnostics of one solve.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IkReport {
    /// Whether an iterate met the tolerance (`b_t` of Algorithm 1).
    pub success: bool,
    /// Steps taken before the accepted iterate (0 when the warm start already met the tolerance);
    /// `max_iterations` on failure.
    pub iterations: usize,
    /// `E = ½ eᵀ W_e e` at the accepted iterate, or at the last evaluated one on failure.
    pub cost: Real,
    /// Euclidean distance between target and reached positions \[m\] (same iterate as `cost`).
    pub position_error: Real,
    /// SO(3) geodesic distance between target and reached orientations \[rad\].
    pub rotation_error: Real,
}

/// Result of [`solve`]: the joint vector and its diagnostics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IkSolution {
    /// `^{ideal}q_t`: the solution on success, `q_real` on failure (Algorithm 1, line 16).
    pub q: Vec<Real>,
    /// Diagnostics.
    pub report: IkReport,
}

impl IkSolution {
    /// Shorthand for `report.success`.
    pub fn success(&self) -> bool {
        self.report.success
    }
}

/// Solves one target. `target` is the desired tip pose in the chain's base frame, `q_warm` the
/// warm start (`^{ideal}q_{t-1}`), `q_real` the measured joints returned on failure.
///
/// ```
/// # use pfg::kinematics::{ik, robots};
/// let arm = robots::z1_chain();
/// let q_goal = [0.3, 1.2, -1.0, 0.2, -0.4, 0.5];
/// let target = arm.forward(&q_goal).unwrap();
/// let warm = [0.32, 1.17, -0.98, 0.22, -0.43, 0.52];
/// let sol = ik::solve(&arm, &target, &warm, &warm, &ik::IkOptions::default()).unwrap();
/// assert!(sol.success());
/// assert!(sol.report.position_error < 0.05);
/// ```
pub fn solve(
    chain: &Chain,
    target: &Pose,
    q_warm: &[Real],
    q_real: &[Real],
    options: &IkOptions,
) -> Result<IkSolution> {
    let mut q = vec![0.0; chain.dof()];
    let report = solve_into(chain, target, q_warm, q_real, options, &mut q)?;
    Ok(IkSolution { q, report })
}

/// [`solve`] writing `^{ideal}q_t` into `q_out` (length `n`); allocation-free.
pub fn solve_into(
    chain: &Chain,
    target: &Pose,
    q_warm: &[Real],
    q_real: &[Real],
    options: &IkOptions,
    q_out: &mut [Real],
) -> Result<IkReport> {
    options.validate()?;
    check_inputs(
        chain,
        std::slice::from_ref(target),
        q_warm,
        q_real,
        q_out.len(),
    )?;
    Ok(kernel(chain, target, q_warm, Some(q_real), options, q_out))
}

/// Solves `N` independent problems in parallel with rayon. `targets` has `N` poses; `q_warm`,
/// `q_real` and `q_out` are row-major `(N, n)` buffers. Every problem is solved by the same
/// sequential kernel, so the output does not depend on the thread count.
pub fn solve_batch(
    chain: &Chain,
    targets: &[Pose],
    q_warm: &[Real],
    q_real: &[Real],
    options: &IkOptions,
    q_out: &mut [Real],
) -> Result<Vec<IkReport>> {
    options.validate()?;
    check_inputs(chain, targets, q_warm, q_real, q_out.len())?;
    Ok(run_batch(
        chain,
        targets,
        q_warm,
        Some(q_real),
        options,
        q_out,
    ))
}

/// The parallel loop behind [`solve_batch`] and [`minimize_batch`]: one sequential kernel call
/// per problem, so results do not depend on the thread count.
fn run_batch(
    chain: &Chain,
    targets: &[Pose],
    q_start: &[Real],
    q_real: Option<&[Real]>,
    options: &IkOptions,
    q_out: &mut [Real],
) -> Vec<IkReport> {
    let n = chain.dof();
    if n == 0 {
        let real: Option<&[Real]> = q_real.map(|_| &[][..]);
        return targets
            .iter()
            .map(|t| kernel(chain, t, &[], real, options, &mut []))
            .collect();
    }
    let mut reports = vec![IkReport::default(); targets.len()];
    q_out
        .par_chunks_mut(n)
        .zip(reports.par_iter_mut())
        .enumerate()
        .with_min_len(16)
        .for_each(|(k, (out, rep))| {
            let rows = k * n..(k + 1) * n;
            *rep = kernel(
                chain,
                &targets[k],
                &q_start[rows.clone()],
                q_real.map(|r| &r[rows]),
                options,
                out,
            );
        });
    reports
}

fn check_inputs(
    chain: &Chain,
    targets: &[Pose],
    q_warm: &[Real],
    q_real: &[Real],
    out_len: usize,
) -> Result<()> {
    let n = chain.dof();
    let want = targets.len() * n;
    for (what, len) in [
        ("q_warm", q_warm.len()),
        ("q_real", q_real.len()),
        ("q_out", out_len),
    ] {
        if len != want {
            return Err(Error::Shape {
                what: format!("IK {what}"),
                expected: format!("{} x {n} = {want} entries", targets.len()),
                got: format!("{len} entries"),
            });
        }
    }
    if let Some(i) = q_warm.iter().chain(q_real).position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            what: format!("IK joint input (flat index {i})"),
            value: "NaN/inf".into(),
        });
    }
    if let Some(i) = targets
        .iter()
        .position(|t| t.to_homogeneous().iter().any(|v| !v.is_finite()))
    {
        return Err(Error::NonFinite {
            what: format!("IK target pose {i}"),
            value: format!("{}", targets[i]),
        });
    }
    Ok(())
}

/// Runs the Algorithm-1 iteration as a minimiser of `½ eᵀ W_e e` over the joint box: no early
/// success exit, all `max_iterations` steps unless a step changes no joint by more than `1e-12`,
/// and the **final iterate** written to `q_out` (never `q_real`). The report describes that
/// iterate (`success` is whether its cost meets `tolerance`). Used by the soft feasibility term,
/// whose gradient relies on `q_out` being a converged minimiser.
pub fn minimize_into(
    chain: &Chain,
    target: &Pose,
    q_start: &[Real],
    options: &IkOptions,
    q_out: &mut [Real],
) -> Result<IkReport> {
    options.validate()?;
    check_inputs(
        chain,
        std::slice::from_ref(target),
        q_start,
        q_start,
        q_out.len(),
    )?;
    Ok(kernel(chain, target, q_start, None, options, q_out))
}

/// [`minimize_into`] for `N` problems in parallel; `q_start`, `q_out` are `(N, n)`.
pub fn minimize_batch(
    chain: &Chain,
    targets: &[Pose],
    q_start: &[Real],
    options: &IkOptions,
    q_out: &mut [Real],
) -> Result<Vec<IkReport>> {
    options.validate()?;
    check_inputs(chain, targets, q_start, q_start, q_out.len())?;
    Ok(run_batch(chain, targets, q_start, None, options, q_out))
}

fn evaluate(
    chain: &Chain,
    target: &Pose,
    q: &[Real],
    sqrt_w: &Twist,
    iterations: usize,
    tolerance: Real,
) -> IkReport {
    let t = chain.forward_unchecked(q);
    let e = se3::ominus(target, &t);
    let cost = 0.5 * e.component_mul(sqrt_w).norm_squared();
    IkReport {
        success: cost <= tolerance,
        iterations,
        cost,
        position_error: (target.translation.vector - t.translation.vector).norm(),
        rotation_error: se3::angular(&e).norm(),
    }
}

/// The sequential solver behind every entry point; all buffers live on the stack. With
/// `q_real` it is Algorithm 1 (early success, `q_real` on failure); without, the minimiser form.
fn kernel(
    chain: &Chain,
    target: &Pose,
    q_warm: &[Real],
    q_real: Option<&[Real]>,
    o: &IkOptions,
    q_out: &mut [Real],
) -> IkReport {
    let n = chain.dof();
    let limits = chain.joints();
    let mut q = [0.0; MAX_DOF];
    q[..n].copy_from_slice(q_warm);
    if o.clamp_to_limits {
        for (qi, j) in q[..n].iter_mut().zip(limits) {
            *qi = j.limits.clamp(*qi);
        }
    }
    let sqrt_w = Twist::from_iterator(o.weights.iter().map(|w| w.sqrt()));
    let mut cols = [Twist::zeros(); MAX_DOF];
    let mut report = IkReport::default();
    for k in 0..o.max_iterations {
        let t = chain.forward_body_jacobian_into(&q[..n], &mut cols);
        let e = se3::ominus(target, &t);
        let e_w = e.component_mul(&sqrt_w); // ẽ = W½ e
        let cost = 0.5 * e_w.norm_squared();
        report = IkReport {
            success: false,
            iterations: k,
            cost,
            position_error: (target.translation.vector - t.translation.vector).norm(),
            rotation_error: se3::angular(&e).norm(),
        };
        if q_real.is_some() && cost <= o.tolerance {
            report.success = true;
            q_out.copy_from_slice(&q[..n]);
            return report;
        }
        if q_real.is_none() {
            // Minimiser mode: the exact residual Jacobian ∂e/∂q = -J_l(e)⁻¹ J_b (Gauss–Newton on
            // ½eᵀWe itself), so fixed points are true stationary points even when e ≠ 0.
            let jl_inv = se3::left_jacobian_inverse(&e);
            for c in cols[..n].iter_mut() {
                *c = jl_inv * *c;
            }
        }
        for c in cols[..n].iter_mut() {
            c.component_mul_assign(&sqrt_w); // J̃ = W½ J
        }
        let lambda = o.error_damping * cost + 0.5 * o.delta; // ½(eᵀW e + δ) by default
        let at_lower = |i: usize| q[i] <= limits[i].limits.lower;
        let at_upper = |i: usize| q[i] >= limits[i].limits.upper;
        let mut dq = [0.0; MAX_DOF];
        match o.limit_columns {
            LimitColumns::Zero => {
                for (i, c) in cols[..n].iter_mut().enumerate() {
                    if at_lower(i) || at_upper(i) {
                        *c = Twist::zeros();
                    }
                }
                damped_step(&cols[..n], &e_w, lambda, &mut dq[..n]);
            }
            LimitColumns::Keep => damped_step(&cols[..n], &e_w, lambda, &mut dq[..n]),
            LimitColumns::ZeroIfOutward => {
                // Binding set of projected Newton methods: a joint on a bound is frozen when the
                // descent direction g_i = (J̃ᵀẽ)_i points out of its range.
                for (i, c) in cols[..n].iter_mut().enumerate() {
                    let g = c.dot(&e_w);
                    if (at_lower(i) && g <= 0.0) || (at_upper(i) && g >= 0.0) {
                        *c = Twist::zeros();
                    }
                }
                damped_step(&cols[..n], &e_w, lambda, &mut dq[..n]);
            }
        }
        let mut moved: Real = 0.0;
        for i in 0..n {
            let before = q[i];
            q[i] += dq[i];
            if o.clamp_to_limits {
                q[i] = limits[i].limits.clamp(q[i]);
            }
            moved = moved.max((q[i] - before).abs());
        }
        if q_real.is_none() && moved < 1e-12 {
            q_out.copy_from_slice(&q[..n]);
            return evaluate(chain, target, &q[..n], &sqrt_w, k + 1, o.tolerance);
        }
    }
    match q_real {
        Some(real) => {
            report.iterations = o.max_iterations;
            q_out.copy_from_slice(real);
            report
        }
        None => {
            q_out.copy_from_slice(&q[..n]);
            evaluate(
                chain,
                target,
                &q[..n],
                &sqrt_w,
                o.max_iterations,
                o.tolerance,
            )
        }
    }
}

/// `dq = J̃ᵀ (J̃ J̃ᵀ + λ I)⁻¹ ẽ`, equal to `(J̃ᵀJ̃ + λI)⁻¹ J̃ᵀ ẽ` (push-through identity).
#[inline]
fn damped_step(cols: &[Twist], e_w: &Twist, lambda: Real, dq: &mut [Real]) {
    // A = J̃ J̃ᵀ + λ I, lower triangle only (symmetric positive definite for λ > 0).
    let mut a = [[0.0; 6]; 6];
    for (r, row) in a.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate().take(r + 1) {
            *v = cols.iter().map(|col| col[r] * col[c]).sum::<Real>();
        }
        row[r] += lambda;
    }
    let mut u = [e_w[0], e_w[1], e_w[2], e_w[3], e_w[4], e_w[5]];
    if !cholesky_solve_6(&mut a, &mut u) {
        u = [0.0; 6]; // only reachable with non-finite inputs
    }
    for (d, c) in dq.iter_mut().zip(cols) {
        *d = c[0] * u[0] + c[1] * u[1] + c[2] * u[2] + c[3] * u[3] + c[4] * u[4] + c[5] * u[5];
    }
}

/// Solves `A x = b` in place for a symmetric positive-definite 6×6 `A` given by its lower
/// triangle: `A = L Lᵀ` (Cholesky–Banachiewicz), then `L y = b`, `Lᵀ x = y`. Returns `false`
/// if a pivot is not positive. Fixed bounds let the compiler unroll it; it is several times
/// faster than the generic decomposition for this size.
#[inline]
#[allow(clippy::needless_range_loop)] // index loops mirror the textbook recurrences
fn cholesky_solve_6(a: &mut [[Real; 6]; 6], b: &mut [Real; 6]) -> bool {
    for i in 0..6 {
        for j in 0..=i {
            let mut sum = a[i][j];
            for k in 0..j {
                sum -= a[i][k] * a[j][k];
            }
            if i == j {
                if sum.is_nan() || sum <= 0.0 {
                    return false;
                }
                a[i][i] = sum.sqrt();
            } else {
                a[i][j] = sum / a[j][j];
            }
        }
    }
    for i in 0..6 {
        let mut sum = b[i];
        for k in 0..i {
            sum -= a[i][k] * b[k];
        }
        b[i] = sum / a[i][i];
    }
    for i in (0..6).rev() {
        let mut sum = b[i];
        for k in i + 1..6 {
            sum -= a[k][i] * b[k];
        }
        b[i] = sum / a[i][i];
    }
    true
}

/// One Algorithm-1 update `Δq = D⁻¹ g` for a body Jacobian `j` (6×n, limit columns already
/// zeroed as wanted) and an error twist `e = T_target ⊖ T`, computed by the solver's 6×6 kernel.
pub fn dls_step(
    j: &crate::math::Jacobian,
    e: &Twist,
    weights: &[Real; 6],
    delta: Real,
) -> Result<Vec<Real>> {
    let n = j.ncols();
    if n > MAX_DOF {
        return Err(Error::TooManyJoints {
            chain: "dls_step Jacobian".into(),
            dof: n,
            max: MAX_DOF,
        });
    }
    let sqrt_w = Twist::from_iterator(weights.iter().map(|w| w.sqrt()));
    let mut cols = [Twist::zeros(); MAX_DOF];
    for (c, jc) in cols.iter_mut().zip(j.column_iter()) {
        *c = jc.component_mul(&sqrt_w);
    }
    let e_w = e.component_mul(&sqrt_w);
    let mut dq = vec![0.0; n];
    damped_step(
        &cols[..n],
        &e_w,
        0.5 * e_w.norm_squared() + 0.5 * delta,
        &mut dq,
    );
    Ok(dq)
}

/// The literal `n×n` form of one Algorithm-1 step, `(JᵀWJ + ½(eᵀWe + δ)I)⁻¹ JᵀW e`, with
/// dynamically sized matrices. Slow; used by the tests to check the fast kernel.
pub fn reference_step(
    j: &crate::math::Jacobian,
    e: &Twist,
    weights: &[Real; 6],
    delta: Real,
) -> Vec<Real> {
    let w = Mat6::from_diagonal(&Twist::from_column_slice(weights));
    let n = j.ncols();
    let jt = j.transpose();
    let d = &jt * w * j
        + nalgebra::DMatrix::identity(n, n) * (0.5 * ((e.transpose() * w * e)[(0, 0)] + delta));
    let g = &jt * w * e;
    match d.lu().solve(&g) {
        Some(x) => x.iter().copied().collect(),
        None => vec![Real::NAN; n],
    }
}
