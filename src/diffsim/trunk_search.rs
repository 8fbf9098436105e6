//! The trunk pose that makes a target feasible: L-BFGS (argmin) on `−log F_soft` over the
//! trunk's height, roll and pitch, the rest of the pose held.
//!
//! # Problem
//!
//! For a world target `ᵂT` and a start trunk pose with position `(x, y, z₀)` and yaw `ψ`,
//!
//! `min_{z, φ, θ} c(z, φ, θ) = −log F_soft(T(x, y, z, φ, θ, ψ), ᵂT) = (√(ρ² + κ²) − κ) / σ`
//!
//! subject to box bounds on `z`, `φ` (roll) and `θ` (pitch). The bounds are kept by the
//! reparametrisation `z = lo + (hi − lo)·s(u)`, `s(u) = 1 / (1 + e^{−u})`, so the solver runs
//! unconstrained in `u ∈ ℝ³` with `∂c/∂u = ∂c/∂z · (hi − lo)·s(u)(1 − s(u))`. `∂c/∂z` (and
//! roll, pitch) comes from candle's autograd through [`lie::pose_from_xyz_rpy`] and the
//! envelope-theorem gradient of [`SoftFeasibility::evaluate`].
//!
//! The gradient is the envelope-theorem one of [`SoftFeasibility`], exact where the inner
//! minimiser's final iterate is a stationary point of the box-constrained problem, at any
//! distance from the reachable set. Where it is not (a *stall*, see [`SoftFeasibility`]: a
//! joint on a bound, freed by its inward gradient, pushed outward by the coupled LM step and
//! clamped back, while the other joints stop with a nonzero gradient) it departs from the
//! difference quotient of the cost; stalls need joints on their bounds, so they are met away
//! from the reachable set. The direction still descends in practice, and the Moré–Thuente line
//! search checks every step against the cost itself.
//!
//! The solver stops at `target_cost`: by default the cost at `ρ² = 2·10⁻³`, where the paper's
//! binary IK check (`½ρ² ≤ 10⁻³`) starts to pass, or when L-BFGS's gradient or cost tolerance is
//! met, or after `max_iterations`. An observer records every iterate, so the path is returned.

use super::lie;
use super::{SoftFeasibility, poses_to_tensor};
use crate::error::{Error, Result};
use crate::math::{Pose, Real};
use argmin::core::observers::{Observe, ObserverMode};
use argmin::core::{CostFunction, Executor, Gradient, IterState, KV, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use candle_core::{DType, Device, Tensor, Var};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::sync::{Arc, Mutex};

/// Bounds and stopping rules of [`feasible_trunk_pose`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrunkSearchOptions {
    /// Trunk height bounds \[m\] (default [0.20, 0.50], the Aliengo's crouch to full stance).
    pub height: [Real; 2],
    /// Roll bounds \[rad\] (default ±0.4).
    pub roll: [Real; 2],
    /// Pitch bounds \[rad\], nose down positive (default [−0.3, 0.8]).
    pub pitch: [Real; 2],
    /// Most L-BFGS iterations (default 60).
    pub max_iterations: u64,
    /// L-BFGS memory (default 5).
    pub memory: usize,
    /// Stop once `−log F_soft` is at most this (default `None`: the cost at `ρ² = 2·10⁻³`).
    pub target_cost: Option<Real>,
}

impl Default for TrunkSearchOptions {
    fn default() -> Self {
        TrunkSearchOptions {
            height: [0.20, 0.50],
            roll: [-0.4, 0.4],
            pitch: [-0.3, 0.8],
            max_iterations: 60,
            memory: 5,
            target_cost: None,
        }
    }
}

impl TrunkSearchOptions {
    /// `(height, roll, pitch)` of the solver's unconstrained parameters `u`:
    /// `lo + (hi − lo) / (1 + e^{−u})` per bound (for observers of [`TrunkSearchState`]).
    pub fn decode(&self, u: &[Real]) -> [Real; 3] {
        let mut v = [0.0; 3];
        for (k, [lo, hi]) in [self.height, self.roll, self.pitch].into_iter().enumerate() {
            v[k] = lo + (hi - lo) * sigmoid(u.get(k).copied().unwrap_or(0.0));
        }
        v
    }
}

/// One iterate of the search.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrunkSearchPoint {
    /// Trunk height \[m\].
    pub height: Real,
    /// Roll \[rad\].
    pub roll: Real,
    /// Pitch \[rad\].
    pub pitch: Real,
    /// `−log F_soft` there.
    pub cost: Real,
}

impl TrunkSearchPoint {
    /// `F_soft = exp(−cost)`.
    pub fn f_soft(&self) -> Real {
        (-self.cost).exp()
    }
}

/// What [`feasible_trunk_pose`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct TrunkSearch {
    /// The best trunk pose (world frame).
    pub trunk: Pose,
    /// Its height, roll, pitch and cost.
    pub best: TrunkSearchPoint,
    /// The start and every accepted iterate, in order.
    pub path: Vec<TrunkSearchPoint>,
    /// The arm minimiser `q*` at the best pose.
    pub q_arm: Vec<Real>,
    /// L-BFGS iterations run.
    pub iterations: u64,
    /// Why the solver stopped (argmin's termination reason).
    pub termination: String,
}

fn sigmoid(u: Real) -> Real {
    1.0 / (1.0 + (-u).exp())
}

/// `u` with `lo + (hi − lo) s(u) = v` (`v` pulled 0.1 % inside the bounds first).
fn logit(v: Real, [lo, hi]: [Real; 2]) -> Real {
    let s = ((v - lo) / (hi - lo)).clamp(1e-3, 1.0 - 1e-3);
    (s / (1.0 - s)).ln()
}

struct Problem<'a> {
    sf: &'a SoftFeasibility,
    target: Pose,
    xy: [Real; 2],
    yaw: Real,
    bounds: [[Real; 2]; 3],
    /// The warm start of the inner minimiser, the same for every evaluation.
    warm: Vec<Real>,
    /// The last evaluation: `(v, cost, gradient, q*)`.
    cache: RefCell<Option<CachedEvaluation>>,
}

/// `(height, roll, pitch)`, the cost, its gradient and the minimiser `q*` there.
type CachedEvaluation = ([Real; 3], Real, [Real; 3], Vec<Real>);

impl Problem<'_> {
    /// `(height, roll, pitch)` of the unconstrained `u`, and `∂(height, roll, pitch)/∂u`.
    fn map(&self, u: &[Real]) -> ([Real; 3], [Real; 3]) {
        let mut v = [0.0; 3];
        let mut dv = [0.0; 3];
        for k in 0..3 {
            let [lo, hi] = self.bounds[k];
            let s = sigmoid(u[k]);
            v[k] = lo + (hi - lo) * s;
            dv[k] = (hi - lo) * s * (1.0 - s);
        }
        (v, dv)
    }

    fn pose(&self, [h, roll, pitch]: [Real; 3]) -> Pose {
        crate::math::pose_from_xyz_rpy([self.xy[0], self.xy[1], h], [roll, pitch, self.yaw])
    }

    /// Cost and gradient at `v`, the inner minimiser started from the same warm start every
    /// time (so the cost is a function of `v` alone, as the line search assumes); the last
    /// evaluation is cached, since argmin asks for the cost and the gradient of a point apart.
    fn cost_and_gradient(&self, v: [Real; 3]) -> Result<(Real, [Real; 3])> {
        if let Some((cv, c, g, _)) = self.cache.borrow().as_ref() {
            if *cv == v {
                return Ok((*c, *g));
            }
        }
        let mut q = self.warm.clone();
        let (c, g) = trunk_cost(self.sf, self.xy, self.yaw, v, &self.target, &mut q)?;
        *self.cache.borrow_mut() = Some((v, c, g, q));
        Ok((c, g))
    }

    /// The minimiser `q*` at `v` (evaluating there if needed).
    fn q_star(&self, v: [Real; 3]) -> Result<Vec<Real>> {
        self.cost_and_gradient(v)?;
        Ok(self
            .cache
            .borrow()
            .as_ref()
            .map(|(_, _, _, q)| q.clone())
            .unwrap_or_else(|| self.warm.clone()))
    }
}

/// `−log F_soft` of the world target for the trunk at `(x, y)` with yaw `yaw` and
/// `(height, roll, pitch) = v`, and its gradient w.r.t. `v` (candle's autograd through
/// [`lie::pose_from_xyz_rpy`]); `q_warm` (`n` joints) is the inner minimiser's warm start,
/// updated to `q*`.
pub fn trunk_cost(
    sf: &SoftFeasibility,
    xy: [Real; 2],
    yaw: Real,
    v: [Real; 3],
    target: &Pose,
    q_warm: &mut [Real],
) -> Result<(Real, [Real; 3])> {
    let dev = Device::Cpu;
    let vars: Vec<Var> = v
        .iter()
        .map(|x| Var::from_tensor(&Tensor::from_vec(vec![*x], (1, 1), &dev)?))
        .collect::<std::result::Result<_, _>>()?;
    let xy = Tensor::from_vec(xy.to_vec(), (1, 2), &dev)?;
    let yaw = Tensor::from_vec(vec![yaw], (1, 1), &dev)?;
    let xyz = Tensor::cat(&[&xy, vars[0].as_tensor()], 1)?;
    let rpy = Tensor::cat(&[vars[1].as_tensor(), vars[2].as_tensor(), &yaw], 1)?;
    let trunk = lie::pose_from_xyz_rpy(&xyz, &rpy)?;
    let target = poses_to_tensor(&[*target], &dev, DType::F64)?;
    let f = sf.evaluate(&trunk, &target, q_warm)?;
    let cost = f.log()?.neg()?.sum_all()?;
    let grads = cost.backward()?;
    let mut g = [0.0; 3];
    for (k, var) in vars.iter().enumerate() {
        if let Some(t) = grads.get(var.as_tensor()) {
            g[k] = t.flatten_all()?.to_vec1::<Real>()?[0];
        }
    }
    Ok((cost.to_scalar::<Real>()?, g))
}

fn argmin_err(e: Error) -> argmin::core::Error {
    argmin::core::Error::msg(e.to_string())
}

impl CostFunction for Problem<'_> {
    type Param = Vec<Real>;
    type Output = Real;

    fn cost(&self, u: &Vec<Real>) -> std::result::Result<Real, argmin::core::Error> {
        let (v, _) = self.map(u);
        Ok(self.cost_and_gradient(v).map_err(argmin_err)?.0)
    }
}

impl Gradient for Problem<'_> {
    type Param = Vec<Real>;
    type Gradient = Vec<Real>;

    fn gradient(&self, u: &Vec<Real>) -> std::result::Result<Vec<Real>, argmin::core::Error> {
        let (v, dv) = self.map(u);
        let (_, g) = self.cost_and_gradient(v).map_err(argmin_err)?;
        Ok((0..3).map(|k| g[k] * dv[k]).collect())
    }
}

/// argmin's state of the search: the parameters are the unconstrained `u` (see
/// [`TrunkSearchOptions::decode`]), the cost `−log F_soft`.
pub type TrunkSearchState = IterState<Vec<Real>, Vec<Real>, (), (), (), Real>;
type SearchState = TrunkSearchState;

/// An iterate as argmin sees it: the unconstrained parameters `u` and the cost.
pub type RecordedPoint = (Vec<Real>, Real);

/// An argmin observer that records every iterate's parameters and cost.
#[derive(Clone, Default)]
pub struct PathRecorder {
    points: Arc<Mutex<Vec<RecordedPoint>>>,
}

impl PathRecorder {
    /// The recorded `(parameters, cost)` pairs.
    pub fn points(&self) -> Vec<RecordedPoint> {
        self.points.lock().map(|p| p.clone()).unwrap_or_default()
    }

    fn record(&self, state: &SearchState) {
        if let (Some(p), Ok(mut points)) = (state.get_param(), self.points.lock()) {
            points.push((p.clone(), state.get_cost()));
        }
    }
}

impl Observe<SearchState> for PathRecorder {
    fn observe_init(
        &mut self,
        _name: &str,
        state: &SearchState,
        _kv: &KV,
    ) -> std::result::Result<(), argmin::core::Error> {
        self.record(state);
        Ok(())
    }

    fn observe_iter(
        &mut self,
        state: &SearchState,
        _kv: &KV,
    ) -> std::result::Result<(), argmin::core::Error> {
        self.record(state);
        Ok(())
    }
}

/// The trunk pose near `start` (same x, y and yaw) whose height, roll and pitch make the world
/// target `target` reachable for the arm, by L-BFGS with a Moré–Thuente line search on
/// `−log F_soft` (see the module docs). `q_warm` is the arm's warm start (`n` joints).
pub fn feasible_trunk_pose(
    sf: &SoftFeasibility,
    start: &Pose,
    target: &Pose,
    q_warm: &[Real],
    options: &TrunkSearchOptions,
) -> Result<TrunkSearch> {
    feasible_trunk_pose_observed(sf, start, target, q_warm, options, PathRecorder::default())
}

/// [`feasible_trunk_pose`] with an extra argmin observer called at the start and after every
/// iteration (e.g. one that prints the path as it goes; decode its parameters with
/// [`TrunkSearchOptions::decode`]).
pub fn feasible_trunk_pose_observed<O: Observe<TrunkSearchState> + 'static>(
    sf: &SoftFeasibility,
    start: &Pose,
    target: &Pose,
    q_warm: &[Real],
    options: &TrunkSearchOptions,
    observer: O,
) -> Result<TrunkSearch> {
    let n = sf.chain().dof();
    if q_warm.len() != n {
        return Err(Error::len_mismatch("trunk search q_warm", n, q_warm.len()));
    }
    let mut c = crate::ranges::Checker::new();
    for (name, [lo, hi]) in [
        ("height", options.height),
        ("roll", options.roll),
        ("pitch", options.pitch),
    ] {
        c.require(lo.is_finite() && hi.is_finite() && lo < hi, || {
            format!("{name} = [{lo}, {hi}]: needs finite lo < hi")
        });
    }
    c.require(options.memory >= 1, || "memory = 0: needs ≥ 1".into());
    c.finish("trunk search options")?;
    let (roll0, pitch0, yaw) = start.rotation.euler_angles();
    let t = start.translation.vector;
    let make = || Problem {
        sf,
        target: *target,
        xy: [t.x, t.y],
        yaw,
        bounds: [options.height, options.roll, options.pitch],
        warm: q_warm.to_vec(),
        cache: RefCell::new(None),
    };
    let problem = make();
    let u0 = vec![
        logit(t.z, options.height),
        logit(roll0, options.roll),
        logit(pitch0, options.pitch),
    ];
    let target_cost = options.target_cost.unwrap_or_else(|| {
        let k = sf.options().kappa;
        ((2e-3 + k * k).sqrt() - k) / sf.options().sigma
    });
    let solver = LBFGS::new(MoreThuenteLineSearch::new(), options.memory);
    let recorder = PathRecorder::default();
    let solver_err = |e: argmin::core::Error| Error::InvalidArgument {
        what: "trunk search (argmin L-BFGS)".into(),
        message: e.to_string(),
    };
    let result = Executor::new(problem, solver)
        .configure(|s| {
            s.param(u0)
                .max_iters(options.max_iterations)
                .target_cost(target_cost)
        })
        .add_observer(recorder.clone(), ObserverMode::Always)
        .add_observer(observer, ObserverMode::Always)
        .run()
        .map_err(solver_err)?;
    let state = result.state();
    // A fresh problem for the final evaluation: argmin does not hand the problem back when
    // its line search gives up (it ends the run with the best point so far).
    let problem = make();
    let u_best = state
        .get_best_param()
        .cloned()
        .ok_or_else(|| Error::InvalidArgument {
            what: "trunk search".into(),
            message: "argmin returned no parameters".into(),
        })?;
    let point = |u: &[Real], cost: Real| {
        let (v, _) = problem.map(u);
        TrunkSearchPoint {
            height: v[0],
            roll: v[1],
            pitch: v[2],
            cost,
        }
    };
    let path: Vec<TrunkSearchPoint> = recorder
        .points()
        .iter()
        .map(|(u, c)| point(u, *c))
        .collect();
    let best_v = problem.map(&u_best).0;
    let (best_cost, _) = problem.cost_and_gradient(best_v)?;
    let best = point(&u_best, best_cost);
    Ok(TrunkSearch {
        trunk: problem.pose(best_v),
        best,
        path,
        q_arm: problem.q_star(best_v)?,
        iterations: state.get_iter(),
        termination: state
            .get_termination_reason()
            .map(|r| r.text().to_string())
            .unwrap_or_else(|| "not terminated".into()),
    })
}
