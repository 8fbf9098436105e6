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

mod env;
mod learner;

pub use learner::check_train_config;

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

/// The defaults with every optional section switched on (a rank count, advantage mixing, ROA,
/// symmetry, per-action stds and entropy, a nominal stance, a per-joint gain override, a
/// per-term blend target, a per-action std ceiling, a final zero-command share and a late KL
/// target), so that a range table or check of it lists every field there is.
pub fn every_section_on() -> TrainConfig {
    let mut cfg = TrainConfig::default();
    cfg.task.ranks = Some(2);
    cfg.ppo.advantage_mixing = Some(Default::default());
    cfg.ppo.roa = Some(Default::default());
    cfg.ppo.symmetry = Some(Default::default());
    cfg.policy.init_std_per_action = vec![cfg.policy.init_std; 3];
    cfg.ppo.entropy_coef_per_action = vec![cfg.ppo.entropy_coef; 3];
    cfg.env.sim.nominal_q = Some(vec![0.0; 3]);
    let gains = crate::sim::Gains { kp: 30.0, kd: 1.0 };
    cfg.env.sim.sim.pd.overrides.insert("joint1".into(), gains);
    cfg.env
        .rewards
        .blend
        .to_by_term
        .insert("pose_tracking".into(), 1.0);
    cfg.policy.std_ceiling.actions = vec![0];
    cfg.policy.std_ceiling.from_per_action = vec![1.0];
    cfg.policy.std_ceiling.to_per_action = vec![0.3];
    cfg.env.commands.curriculum.zero_probability = Some(0.5);
    if let crate::rl::LrSchedule::Adaptive { late, .. } = &mut cfg.ppo.schedule {
        *late = Some(crate::rl::LateKlTarget {
            from_iteration: 2000,
            kl_target: 0.02,
        });
    }
    cfg
}

/// The default configuration with a URDF robot and every optional field of `[robot]` set
/// (its stance and gains, which exclude `env.sim`'s).
pub fn robot_section_on() -> TrainConfig {
    let mut cfg = TrainConfig::default();
    let gains = crate::sim::Gains { kp: 30.0, kd: 1.0 };
    cfg.robot.urdf = Some("robot.urdf".into());
    cfg.robot.trunk_height = Some(0.3);
    cfg.robot.stance.insert("joint1".into(), 0.0);
    cfg.robot.gains.leg = Some(gains);
    cfg.robot.gains.arm = Some(gains);
    cfg
}

/// `pfg config --ranges`: the range table of the defaults, [`every_section_on`] and
/// [`robot_section_on`].
pub fn full_range_table() -> String {
    range_table(&[
        TrainConfig::default(),
        every_section_on(),
        robot_section_on(),
    ])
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
