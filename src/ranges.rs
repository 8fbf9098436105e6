//! The allowed range of every numeric configuration field, checked when a configuration is
//! loaded, before any work starts.
//!
//! [`check_train_config`] is the table: one line per field, with its dotted path as written in
//! the TOML file. A value outside its range is an error naming the field, the value and the
//! range (`ppo.learning_rate = -1: outside (0, 1]`); all bad fields are reported at once.
//! `pfg config --ranges` prints the table. Intervals use the usual notation: `(0, 1]` excludes 0
//! and includes 1; `∞` is unbounded; integers are checked the same way.

use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::math::Real;
use std::fmt;

/// A closed, open or half-open interval of allowed values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// Lower end (`-∞` for none).
    pub lo: f64,
    /// Whether `lo` itself is allowed.
    pub lo_closed: bool,
    /// Upper end (`∞` for none).
    pub hi: f64,
    /// Whether `hi` itself is allowed.
    pub hi_closed: bool,
}

impl Interval {
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Interval {
            lo,
            lo_closed: true,
            hi,
            hi_closed: true,
        }
    }
    /// `(lo, hi]`.
    pub const fn open_closed(lo: f64, hi: f64) -> Self {
        Interval {
            lo,
            lo_closed: false,
            hi,
            hi_closed: true,
        }
    }
    /// `(0, ∞)`: a positive, finite value.
    pub const POSITIVE: Interval = Interval {
        lo: 0.0,
        lo_closed: false,
        hi: f64::INFINITY,
        hi_closed: false,
    };
    /// `[0, ∞)`: a non-negative, finite value.
    pub const NON_NEGATIVE: Interval = Interval {
        lo: 0.0,
        lo_closed: true,
        hi: f64::INFINITY,
        hi_closed: false,
    };
    /// `(−∞, ∞)`: any finite value.
    pub const FINITE: Interval = Interval {
        lo: f64::NEG_INFINITY,
        lo_closed: false,
        hi: f64::INFINITY,
        hi_closed: false,
    };
    /// `[0, 1]`: a probability or fraction.
    pub const UNIT: Interval = Interval::closed(0.0, 1.0);
    /// `[n, ∞)`.
    pub const fn at_least(n: f64) -> Self {
        Interval {
            lo: n,
            lo_closed: true,
            hi: f64::INFINITY,
            hi_closed: false,
        }
    }

    /// Whether `v` lies in the interval (NaN never does; infinities only at a closed infinite
    /// end, which no range here has).
    pub fn contains(&self, v: f64) -> bool {
        let above = if self.lo_closed {
            v >= self.lo
        } else {
            v > self.lo
        };
        let below = if self.hi_closed {
            v <= self.hi
        } else {
            v < self.hi
        };
        above && below
    }
}

impl fmt::Display for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let end = |v: f64| {
            if v == f64::INFINITY {
                "∞".to_string()
            } else if v == f64::NEG_INFINITY {
                "−∞".to_string()
            } else {
                format!("{v}")
            }
        };
        write!(
            f,
            "{}{}, {}{}",
            if self.lo_closed { '[' } else { '(' },
            end(self.lo),
            end(self.hi),
            if self.hi_closed { ']' } else { ')' }
        )
    }
}

/// What a field holds, for the table and for tests that probe each range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldKind {
    /// A floating-point value.
    Real,
    /// An integer.
    Integer,
}

/// One checked field: path, kind and range.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldRange {
    /// Dotted path as in the TOML file (`env.sim.sim.dt`); a list field names the list.
    pub path: String,
    /// Real or integer.
    pub kind: FieldKind,
    /// The allowed values (of each element, for a list).
    pub range: Interval,
}

/// Collects range checks and their violations.
#[derive(Debug, Default)]
pub struct Checker {
    fields: Vec<FieldRange>,
    errors: Vec<String>,
}

impl Checker {
    /// An empty checker.
    pub fn new() -> Self {
        Self::default()
    }

    fn record(&mut self, path: &str, kind: FieldKind, range: Interval) {
        self.fields.push(FieldRange {
            path: path.into(),
            kind,
            range,
        });
    }

    /// A real field.
    pub fn real(&mut self, path: &str, v: f64, range: Interval) {
        self.record(path, FieldKind::Real, range);
        if !range.contains(v) {
            self.errors.push(format!("{path} = {v}: outside {range}"));
        }
    }

    /// An integer field.
    pub fn int(&mut self, path: &str, v: u64, range: Interval) {
        self.record(path, FieldKind::Integer, range);
        if !range.contains(v as f64) {
            self.errors.push(format!("{path} = {v}: outside {range}"));
        }
    }

    /// A list of reals, each in `range`.
    pub fn reals(&mut self, path: &str, v: &[Real], range: Interval) {
        self.record(path, FieldKind::Real, range);
        if let Some(bad) = v.iter().find(|x| !range.contains(**x)) {
            self.errors.push(format!(
                "{path} = {v:?}: the element {bad} is outside {range}"
            ));
        }
    }

    /// A list of integers, each in `range`.
    pub fn ints(&mut self, path: &str, v: &[usize], range: Interval) {
        self.record(path, FieldKind::Integer, range);
        if let Some(bad) = v.iter().find(|x| !range.contains(**x as f64)) {
            self.errors.push(format!(
                "{path} = {v:?}: the element {bad} is outside {range}"
            ));
        }
    }

    /// A `[low, high]` pair of reals, each in `range`, `low ≤ high`.
    pub fn real_pair(&mut self, path: &str, v: [Real; 2], range: Interval) {
        let before = self.errors.len();
        self.reals(path, &v, range);
        if self.errors.len() == before && v[0] > v[1] {
            self.errors
                .push(format!("{path} = {v:?}: the low end exceeds the high end"));
        }
    }

    /// A condition between fields; `message` names them.
    pub fn require(&mut self, ok: bool, message: impl FnOnce() -> String) {
        if !ok {
            self.errors.push(message());
        }
    }

    /// The fields checked so far, in order.
    pub fn fields(&self) -> &[FieldRange] {
        &self.fields
    }

    /// `Ok` when every check passed, else one error listing every violation.
    pub fn finish(self, what: &str) -> Result<()> {
        if self.errors.is_empty() {
            Ok(())
        } else {
            Err(Error::InvalidArgument {
                what: what.into(),
                message: self.errors.join("; "),
            })
        }
    }
}

/// Checks every numeric field of `cfg` against its range (see the module docs), and the
/// conditions between fields: `min_std ≤ init_std ≤ max_std`, the adaptive schedule's
/// `min ≤ max`, and at least one sample per minibatch.
pub fn check_train_config(cfg: &TrainConfig, c: &mut Checker) {
    use Interval as I;
    let t = &cfg.task;
    c.int("task.num_envs", t.num_envs as u64, I::at_least(1.0));
    c.int("task.iterations", t.iterations as u64, I::at_least(1.0));

    let p = &cfg.ppo;
    c.real("ppo.gamma", p.gamma, I::open_closed(0.0, 1.0));
    c.real("ppo.lambda", p.lambda, I::UNIT);
    c.real("ppo.clip", p.clip, I::open_closed(0.0, 1.0));
    c.real("ppo.value_clip", p.value_clip, I::POSITIVE);
    c.real("ppo.value_coef", p.value_coef, I::NON_NEGATIVE);
    c.real("ppo.entropy_coef", p.entropy_coef, I::NON_NEGATIVE);
    if !p.entropy_coef_per_action.is_empty() {
        c.reals(
            "ppo.entropy_coef_per_action",
            &p.entropy_coef_per_action,
            I::NON_NEGATIVE,
        );
    }
    c.real(
        "ppo.learning_rate",
        p.learning_rate,
        I::open_closed(0.0, 1.0),
    );
    c.int("ppo.epochs", p.epochs as u64, I::at_least(1.0));
    c.int("ppo.minibatches", p.minibatches as u64, I::at_least(1.0));
    c.int(
        "ppo.steps_per_env",
        p.steps_per_env as u64,
        I::at_least(1.0),
    );
    c.real("ppo.max_grad_norm", p.max_grad_norm, I::POSITIVE);
    c.real("ppo.weight_decay", p.weight_decay, I::closed(0.0, 1.0));
    c.real("ppo.observation_limit", p.observation_limit, I::POSITIVE);
    let samples = t.num_envs * p.steps_per_env;
    c.require(p.minibatches <= samples, || {
        format!(
            "ppo.minibatches = {}: more minibatches than the {samples} samples of a rollout \
             (task.num_envs {} × ppo.steps_per_env {})",
            p.minibatches, t.num_envs, p.steps_per_env
        )
    });
    if let crate::rl::LrSchedule::Adaptive {
        kl_target,
        factor,
        min,
        max,
    } = p.schedule
    {
        c.real("ppo.schedule.kl_target", kl_target, I::POSITIVE);
        c.real("ppo.schedule.factor", factor, I::at_least(1.0));
        c.real("ppo.schedule.min", min, I::open_closed(0.0, 1.0));
        c.real("ppo.schedule.max", max, I::open_closed(0.0, 1.0));
        c.require(min <= max, || {
            format!("ppo.schedule: min = {min} exceeds max = {max}")
        });
    }
    if let Some(m) = &p.advantage_mixing {
        c.int(
            "ppo.advantage_mixing.leg_actions",
            m.leg_actions as u64,
            I::at_least(1.0),
        );
        c.int(
            "ppo.advantage_mixing.leg_stream",
            m.leg_stream as u64,
            I::closed(0.0, 1.0),
        );
        c.int(
            "ppo.advantage_mixing.arm_stream",
            m.arm_stream as u64,
            I::closed(0.0, 1.0),
        );
        c.int(
            "ppo.advantage_mixing.ramp_iterations",
            m.ramp_iterations as u64,
            I::NON_NEGATIVE,
        );
    }
    if let Some(s) = &p.symmetry {
        c.real(
            "ppo.symmetry.mirror_loss_coef",
            s.mirror_loss_coef,
            I::NON_NEGATIVE,
        );
        c.require(s.augmentation || s.mirror_loss_coef > 0.0, || {
            "ppo.symmetry: neither augmentation nor a mirror loss (mirror_loss_coef > 0) is on"
                .to_string()
        });
    }
    if let Some(r) = &p.roa {
        c.int("ppo.roa.latent_dim", r.latent_dim as u64, I::at_least(1.0));
        c.int(
            "ppo.roa.history_len",
            r.history_len as u64,
            I::at_least(1.0),
        );
        c.ints(
            "ppo.roa.privileged_hidden",
            &r.privileged_hidden,
            I::at_least(1.0),
        );
        c.ints(
            "ppo.roa.history_hidden",
            &r.history_hidden,
            I::at_least(1.0),
        );
        c.int("ppo.roa.reg_start", r.reg_start, I::NON_NEGATIVE);
        c.int("ppo.roa.reg_end", r.reg_end, I::NON_NEGATIVE);
        c.real("ppo.roa.reg_max", r.reg_max, I::NON_NEGATIVE);
        c.int(
            "ppo.roa.adaptation_every",
            r.adaptation_every,
            I::at_least(1.0),
        );
        c.require(r.reg_start <= r.reg_end, || {
            format!(
                "ppo.roa: reg_start = {} is after reg_end = {}",
                r.reg_start, r.reg_end
            )
        });
    }

    let pol = &cfg.policy;
    c.ints("policy.actor_hidden", &pol.actor_hidden, I::at_least(1.0));
    c.ints("policy.critic_hidden", &pol.critic_hidden, I::at_least(1.0));
    c.real("policy.init_std", pol.init_std as f64, I::POSITIVE);
    if !pol.init_std_per_action.is_empty() {
        let v = to_reals(&pol.init_std_per_action);
        c.reals("policy.init_std_per_action", &v, I::POSITIVE);
    }
    let ceil = &pol.std_ceiling;
    c.real("policy.std_ceiling.from", ceil.from as f64, I::POSITIVE);
    c.real("policy.std_ceiling.to", ceil.to as f64, I::POSITIVE);
    c.int(
        "policy.std_ceiling.start_iteration",
        ceil.start_iteration,
        I::NON_NEGATIVE,
    );
    c.int(
        "policy.std_ceiling.end_iteration",
        ceil.end_iteration,
        I::NON_NEGATIVE,
    );
    if !ceil.actions.is_empty() {
        c.ints("policy.std_ceiling.actions", &ceil.actions, I::NON_NEGATIVE);
        c.require(ceil.start_iteration <= ceil.end_iteration, || {
            format!(
                "policy.std_ceiling: start_iteration = {} is after end_iteration = {}",
                ceil.start_iteration, ceil.end_iteration
            )
        });
    }
    c.real("policy.min_std", pol.min_std as f64, I::POSITIVE);
    c.real("policy.max_std", pol.max_std as f64, I::POSITIVE);
    c.require(
        pol.min_std <= pol.init_std && pol.init_std <= pol.max_std,
        || {
            format!(
                "policy: need min_std <= init_std <= max_std, got {} {} {}",
                pol.min_std, pol.init_std, pol.max_std
            )
        },
    );

    c.int(
        "runner.checkpoint_every",
        cfg.runner.checkpoint_every as u64,
        I::NON_NEGATIVE,
    );
    c.int("runner.seed", cfg.runner.seed, I::NON_NEGATIVE);

    check_env(&cfg.env, c);

    // Potential-based shaping γΦ(s′) − Φ(s) keeps the optimal policy only under the discount
    // the learner optimises (Ng, Harada & Russell 1999).
    let soft = &cfg.env.soft_feasibility;
    c.require(
        soft.reward != crate::task::SoftReward::Potential || soft.gamma == p.gamma,
        || {
            format!(
                "env.soft_feasibility.gamma = {} differs from ppo.gamma = {}: the potential-based \
                 shaping leaves the optimal policy unchanged only under the learner's own \
                 discount; set both to the same value",
                soft.gamma, p.gamma
            )
        },
    );
}

fn to_reals(v: &[crate::math::NnReal]) -> Vec<Real> {
    v.iter().map(|x| *x as Real).collect()
}

fn check_env(e: &crate::task::LocoManipConfig, c: &mut Checker) {
    use Interval as I;
    c.real("env.episode_length_s", e.episode_length_s, I::POSITIVE);
    c.real("env.action_scale", e.action_scale, I::POSITIVE);
    c.real("env.arm_action_scale", e.arm_action_scale, I::POSITIVE);
    c.real("env.action_clip", e.action_clip, I::POSITIVE);
    c.int(
        "env.arm_action_delay",
        e.arm_action_delay as u64,
        I::closed(0.0, 100.0),
    );
    c.ints("env.latency_steps", &e.latency_steps, I::closed(0.0, 100.0));
    c.require(e.latency_steps[0] <= e.latency_steps[1], || {
        format!(
            "env.latency_steps = {:?}: the low end exceeds the high end",
            e.latency_steps
        )
    });

    let s = &e.soft_feasibility;
    c.real("env.soft_feasibility.weight", s.weight, I::FINITE);
    c.real(
        "env.soft_feasibility.gamma",
        s.gamma,
        I::open_closed(0.0, 1.0),
    );
    let o = &s.options;
    c.real("env.soft_feasibility.options.sigma", o.sigma, I::POSITIVE);
    c.real("env.soft_feasibility.options.kappa", o.kappa, I::POSITIVE);
    c.reals(
        "env.soft_feasibility.options.weights",
        &o.weights,
        I::NON_NEGATIVE,
    );
    c.int(
        "env.soft_feasibility.options.max_iterations",
        o.max_iterations as u64,
        I::at_least(1.0),
    );
    c.real("env.soft_feasibility.options.delta", o.delta, I::POSITIVE);

    let cm = &e.commands;
    c.real_pair("env.commands.vx", cm.vx, I::FINITE);
    c.real_pair("env.commands.vy", cm.vy, I::FINITE);
    c.real_pair("env.commands.wz", cm.wz, I::FINITE);
    c.real("env.commands.resample_s", cm.resample_s, I::POSITIVE);
    c.real(
        "env.commands.zero_probability",
        cm.zero_probability,
        I::UNIT,
    );
    let cc = &cm.curriculum;
    c.int(
        "env.commands.curriculum.start_iteration",
        cc.start_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.int(
        "env.commands.curriculum.end_iteration",
        cc.end_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.require(cc.end_iteration >= cc.start_iteration, || {
        format!(
            "env.commands.curriculum.end_iteration = {} is before start_iteration = {}",
            cc.end_iteration, cc.start_iteration
        )
    });
    c.real_pair("env.commands.curriculum.vx", cc.vx, I::FINITE);
    c.real_pair("env.commands.curriculum.vy", cc.vy, I::FINITE);
    c.real_pair("env.commands.curriculum.wz", cc.wz, I::FINITE);
    let g = &cm.gated;
    c.real(
        "env.commands.gated.threshold",
        g.threshold,
        I::open_closed(0.0, 1.0),
    );
    c.real("env.commands.gated.step", g.step, I::open_closed(0.0, 1.0));
    c.int(
        "env.commands.gated.min_episodes",
        g.min_episodes as u64,
        I::at_least(1.0),
    );
    c.int(
        "env.commands.gated.start_iteration",
        g.start_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.real_pair("env.commands.gated.vx", g.vx, I::FINITE);
    c.real_pair("env.commands.gated.vy", g.vy, I::FINITE);
    c.real_pair("env.commands.gated.wz", g.wz, I::FINITE);
    c.require(!(g.enabled && cc.enabled), || {
        "env.commands.gated and env.commands.curriculum are both enabled: the ranges follow one \
         curriculum, gated on performance or scheduled by iteration"
            .to_string()
    });

    let pl = &e.planner;
    c.real("env.planner.radius", pl.radius, I::POSITIVE);
    c.real("env.planner.min_height", pl.min_height, I::FINITE);
    c.real(
        "env.planner.path_clearance",
        pl.path_clearance,
        I::NON_NEGATIVE,
    );
    c.real_pair("env.planner.duration_s", pl.duration_s, I::POSITIVE);
    c.real_pair("env.planner.hold_s", pl.hold_s, I::NON_NEGATIVE);
    c.int(
        "env.planner.curriculum_iterations",
        pl.curriculum_iterations as u64,
        I::NON_NEGATIVE,
    );
    c.real(
        "env.planner.curriculum_start",
        pl.curriculum_start,
        I::open_closed(0.0, 1.0),
    );

    let n = &e.noise;
    for (name, v) in [
        ("roll_pitch", n.roll_pitch),
        ("joint_pos", n.joint_pos),
        ("joint_vel", n.joint_vel),
        ("lin_vel", n.lin_vel),
        ("ang_vel", n.ang_vel),
        ("ee_pose", n.ee_pose),
    ] {
        c.real(&format!("env.noise.{name}"), v, I::NON_NEGATIVE);
    }

    for (name, w) in &e.rewards.weights {
        c.real(&format!("env.rewards.weights.{name}"), *w, I::FINITE);
    }
    let rp = &e.rewards.params;
    for (name, v) in [
        ("lin_vel_sigma", rp.lin_vel_sigma),
        ("ang_vel_sigma", rp.ang_vel_sigma),
        ("pose_sigma", rp.pose_sigma),
        ("pose_position_sigma", rp.pose_position_sigma),
        ("pose_rotation_sigma", rp.pose_rotation_sigma),
        ("pose_position_fine_sigma", rp.pose_position_fine_sigma),
        ("clearance_target", rp.clearance_target),
    ] {
        c.real(&format!("env.rewards.params.{name}"), v, I::POSITIVE);
    }
    c.real(
        "env.rewards.params.kinematics_floor",
        rp.kinematics_floor,
        I::UNIT,
    );
    c.real(
        "env.rewards.params.air_time_target",
        rp.air_time_target,
        I::NON_NEGATIVE,
    );
    c.real(
        "env.rewards.params.soft_limit",
        rp.soft_limit,
        I::open_closed(0.0, 1.0),
    );
    let b = &e.rewards.blend;
    c.real("env.rewards.blend.from", b.from, I::NON_NEGATIVE);
    c.real("env.rewards.blend.to", b.to, I::NON_NEGATIVE);
    c.int(
        "env.rewards.blend.start_iteration",
        b.start_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.int(
        "env.rewards.blend.end_iteration",
        b.end_iteration as u64,
        I::NON_NEGATIVE,
    );
    c.require(b.end_iteration >= b.start_iteration, || {
        format!(
            "env.rewards.blend: end_iteration = {} is before start_iteration = {}",
            b.end_iteration, b.start_iteration
        )
    });

    let te = &e.termination;
    let pi = std::f64::consts::PI;
    c.real(
        "env.termination.max_roll",
        te.max_roll,
        I::open_closed(0.0, pi),
    );
    c.real(
        "env.termination.max_pitch",
        te.max_pitch,
        I::open_closed(0.0, pi),
    );
    c.real("env.termination.min_height", te.min_height, I::FINITE);

    let b = &e.sim;
    c.int("env.sim.num_envs", b.num_envs as u64, I::at_least(1.0));
    c.int("env.sim.seed", b.seed, I::NON_NEGATIVE);
    c.real("env.sim.drop_height", b.drop_height, I::NON_NEGATIVE);
    if let Some(q) = &b.nominal_q {
        c.reals("env.sim.nominal_q", q, I::FINITE);
    }
    b.sim.check(c, "env.sim.sim");
    let d = &b.randomization;
    c.real_pair(
        "env.sim.randomization.trunk_mass_scale",
        d.trunk_mass_scale.into(),
        I::POSITIVE,
    );
    c.real_pair(
        "env.sim.randomization.leg_mass_scale",
        d.leg_mass_scale.into(),
        I::POSITIVE,
    );
    c.real_pair(
        "env.sim.randomization.arm_mass_scale",
        d.arm_mass_scale.into(),
        I::POSITIVE,
    );
    c.real_pair(
        "env.sim.randomization.friction",
        d.friction.into(),
        I::NON_NEGATIVE,
    );
    c.real_pair(
        "env.sim.randomization.motor_strength",
        d.motor_strength.into(),
        I::POSITIVE,
    );
    let pe = &b.perturbation;
    c.real(
        "env.sim.perturbation.push_interval_s",
        pe.push_interval_s,
        I::POSITIVE,
    );
    c.real_pair(
        "env.sim.perturbation.wrench_interval_s",
        pe.wrench_interval_s.into(),
        I::POSITIVE,
    );
    for (name, v) in [
        ("push_max_dv", pe.push_max_dv),
        ("ee_force_max", pe.ee_force_max),
        ("ee_torque_max", pe.ee_torque_max),
        ("trunk_force_max", pe.trunk_force_max),
        ("trunk_torque_max", pe.trunk_torque_max),
    ] {
        c.real(&format!("env.sim.perturbation.{name}"), v, I::NON_NEGATIVE);
    }
    let rn = &b.reset_noise;
    for (name, v) in [
        ("joint_pos", rn.joint_pos),
        ("joint_vel", rn.joint_vel),
        ("yaw", rn.yaw),
        ("xy", rn.xy),
        ("lin_vel", rn.lin_vel),
        ("ang_vel", rn.ang_vel),
    ] {
        c.real(&format!("env.sim.reset_noise.{name}"), v, I::NON_NEGATIVE);
    }
}

/// The range table of every field the default configuration and `extra` configurations hold,
/// as `path  kind  range` lines (`pfg config --ranges`).
pub fn range_table(configs: &[TrainConfig]) -> String {
    let mut seen = std::collections::BTreeMap::new();
    for cfg in configs {
        let mut c = Checker::new();
        check_train_config(cfg, &mut c);
        for f in c.fields() {
            seen.entry(f.path.clone()).or_insert((f.kind, f.range));
        }
    }
    let mut out = String::new();
    for (path, (kind, range)) in seen {
        let kind = match kind {
            FieldKind::Real => "real",
            FieldKind::Integer => "integer",
        };
        out.push_str(&format!("{path:<52} {kind:<8} {range}\n"));
    }
    out
}
