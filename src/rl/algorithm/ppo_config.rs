//! PPO's configuration: [`PpoConfig`] (defaults as rsl_rl / legged_gym), the learning-rate
//! schedule [`LrSchedule`] (a pure rule, `LrSchedule::next`) and [`AdvantageMixing`].

use crate::rl::device::ComputeDevice;
use crate::rl::roa::RoaConfig;
use crate::rl::symmetry::SymmetryConfig;
use serde::{Deserialize, Serialize};

/// How the learning rate evolves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LrSchedule {
    /// Constant learning rate.
    Fixed {},
    /// rsl_rl's rule after every minibatch: `lr /= factor` if `KL > 2·target`, `lr *= factor` if
    /// `KL < target/2`, clamped to `[min, max]`. A field left out takes rsl_rl's value, so
    /// `kind = "adaptive"` with the fields that differ is a whole rule.
    Adaptive {
        /// KL target. rsl_rl: 0.01.
        #[serde(default = "LrSchedule::rsl_kl_target")]
        kl_target: f64,
        /// Multiplicative factor. rsl_rl: 1.5.
        #[serde(default = "LrSchedule::rsl_factor")]
        factor: f64,
        /// Lower bound. rsl_rl: 1e-5.
        #[serde(default = "LrSchedule::rsl_min")]
        min: f64,
        /// Upper bound. rsl_rl: 1e-2.
        #[serde(default = "LrSchedule::rsl_max")]
        max: f64,
        /// A second KL target from an iteration on (default: none), for a staged run whose
        /// late stage changes what one update may move (e.g. the legs' noise capped, which
        /// makes the same change of their means a larger KL).
        #[serde(default)]
        late: Option<LateKlTarget>,
    },
}

/// The KL target an adaptive learning-rate rule uses from `from_iteration` iterations done on.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LateKlTarget {
    /// Iterations done when the target changes.
    pub from_iteration: usize,
    /// The KL target from then on.
    pub kl_target: f64,
}

impl Default for LrSchedule {
    /// rsl_rl's adaptive rule (KL target 0.01, ×/÷1.5, [1e-5, 1e-2]).
    fn default() -> Self {
        LrSchedule::Adaptive {
            kl_target: Self::rsl_kl_target(),
            factor: Self::rsl_factor(),
            min: Self::rsl_min(),
            max: Self::rsl_max(),
            late: None,
        }
    }
}

impl LrSchedule {
    fn rsl_kl_target() -> f64 {
        0.01
    }
    fn rsl_factor() -> f64 {
        1.5
    }
    fn rsl_min() -> f64 {
        1e-5
    }
    fn rsl_max() -> f64 {
        1e-2
    }

    /// The learning rate after a minibatch step that measured `kl` = KL(old ‖ new), with
    /// `iteration` iterations done: `Fixed` keeps `lr`; `Adaptive` gives `max(lr / factor, min)`
    /// if `kl > 2·target`, `min(lr · factor, max)` if `0 < kl < target / 2`, else `lr` (rsl_rl's
    /// rule; a KL of exactly 0, e.g. a step that changed nothing, does not raise the rate), the
    /// target being `kl_target`, or the late one from its iteration on.
    pub fn next(&self, lr: f64, kl: f64, iteration: usize) -> f64 {
        match *self {
            LrSchedule::Fixed {} => lr,
            LrSchedule::Adaptive {
                kl_target,
                factor,
                min,
                max,
                late,
            } => {
                let target = match late {
                    Some(l) if iteration >= l.from_iteration => l.kl_target,
                    _ => kl_target,
                };
                if kl > 2.0 * target {
                    (lr / factor).max(min)
                } else if kl < 0.5 * target && kl > 0.0 {
                    (lr * factor).min(max)
                } else {
                    lr
                }
            }
        }
    }
}

/// Advantage mixing across two reward streams (Fu et al., *Deep Whole-Body Control*, CoRL 2022):
/// the actions split into a leg group (the first `leg_actions` dims) and an arm group, each with
/// its own log-probability, and `A_leg' = A_leg + β A_arm`, `A_arm' = A_arm + β A_leg` with
/// `β = min(1, iteration / ramp_iterations)`; the surrogate is the sum of the two groups'.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdvantageMixing {
    /// Number of leading action dims that belong to the legs. Default 12.
    pub leg_actions: usize,
    /// Reward stream of the legs. Default 0.
    pub leg_stream: usize,
    /// Reward stream of the arm. Default 1.
    pub arm_stream: usize,
    /// Iterations over which β ramps from 0 to 1. Default 3000 (DWBC).
    pub ramp_iterations: usize,
}

impl Default for AdvantageMixing {
    fn default() -> Self {
        AdvantageMixing {
            leg_actions: 12,
            leg_stream: 0,
            arm_stream: 1,
            ramp_iterations: 3000,
        }
    }
}

impl AdvantageMixing {
    /// `β` at `iteration`.
    pub fn beta(&self, iteration: u64) -> f64 {
        if self.ramp_iterations == 0 {
            1.0
        } else {
            (iteration as f64 / self.ramp_iterations as f64).min(1.0)
        }
    }
}

/// PPO hyperparameters; defaults as rsl_rl / legged_gym.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Discount γ. Default 0.99.
    pub gamma: f64,
    /// GAE λ. Default 0.95.
    pub lambda: f64,
    /// Surrogate clip ε. Default 0.2.
    pub clip: f64,
    /// Value clip (same as ε in rsl_rl). Default 0.2.
    pub value_clip: f64,
    /// Value-loss coefficient. Default 1.0.
    pub value_coef: f64,
    /// Entropy coefficient. Default 0.01.
    pub entropy_coef: f64,
    /// Entropy coefficient of each action dim, overriding `entropy_coef` when not empty (its
    /// length must be the action count): the bonus is `Σ_j c_j (½ + ½ log 2π + log σ_j)`, so
    /// one group of actions can keep exploring while another's noise is left to fall (on the
    /// loco-manipulation task the last six dims are the arm's; the reaching experiments give
    /// the legs 0.01 and the arm 0). `log.csv`'s `entropy` stays the plain entropy. Default
    /// empty.
    pub entropy_coef_per_action: Vec<f64>,
    /// Initial learning rate. Default 1e-3.
    pub learning_rate: f64,
    /// Learning-rate schedule. Default adaptive (0.01, ×/÷1.5, [1e-5, 1e-2]).
    pub schedule: LrSchedule,
    /// Passes over each rollout. Default 5.
    pub epochs: usize,
    /// Minibatches per pass. Default 4.
    pub minibatches: usize,
    /// Steps per env per rollout. Default 24.
    pub steps_per_env: usize,
    /// Global gradient-norm clip. Default 1.0.
    pub max_grad_norm: f64,
    /// AdamW weight decay. Default 0 (plain Adam).
    pub weight_decay: f64,
    /// Normalise observations with running statistics. Default true.
    pub normalize_observations: bool,
    /// Scale each reward stream by the running standard deviation of its discounted return,
    /// as SB3's `VecNormalize(norm_reward=True)`: per env `R ← γR + r` (reset where an episode
    /// ends), the statistics updated with every step's `R`, and the stored reward
    /// `clip(r / √(Var[R] + 1e-8), ±10)` (no mean subtracted, so the sign of a reward is kept).
    /// The advantages and value targets see the scaled rewards; `log.csv`'s episode returns
    /// and `terms.csv` stay raw. Default false.
    pub reward_scaling: bool,
    /// An observation row with a NaN, an infinity or an entry beyond this magnitude is
    /// replaced by the normaliser's mean before it is used or counted in the statistics, and
    /// reported (`bad_observations` in `log.csv`). Default 1e6.
    pub observation_limit: f64,
    /// Advantage mixing between a leg and an arm reward stream. Default off (advantages of all
    /// streams are summed).
    pub advantage_mixing: Option<AdvantageMixing>,
    /// Regularized online adaptation (privileged and history encoders). Default off.
    pub roa: Option<RoaConfig>,
    /// Left–right mirror symmetry (data augmentation, mirror loss) from the env's mirror maps
    /// ([`crate::rl::VecEnv::mirror_maps`]). Default off.
    pub symmetry: Option<SymmetryConfig>,
    /// Where the networks and the update run. Default the CPU.
    pub device: ComputeDevice,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            gamma: 0.99,
            lambda: 0.95,
            clip: 0.2,
            value_clip: 0.2,
            value_coef: 1.0,
            entropy_coef: 0.01,
            entropy_coef_per_action: Vec::new(),
            learning_rate: 1e-3,
            schedule: LrSchedule::default(),
            epochs: 5,
            minibatches: 4,
            steps_per_env: 24,
            max_grad_norm: 1.0,
            weight_decay: 0.0,
            normalize_observations: true,
            reward_scaling: false,
            observation_limit: 1e6,
            advantage_mixing: None,
            roa: None,
            symmetry: None,
            device: ComputeDevice::Cpu,
        }
    }
}
