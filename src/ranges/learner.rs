//! The ranges of the task, learner, policy and runner sections (and, through [`super::env`],
//! the env's), with the conditions between their fields.

use super::env::{check_env, to_reals};
use super::{Checker, Interval};
use crate::config::TrainConfig;

/// Checks every numeric field of `cfg` against its range (see the module docs), and the
/// conditions between fields: `min_std ≤ init_std ≤ max_std`, the adaptive schedule's
/// `min ≤ max`, and at least one sample per minibatch.
pub fn check_train_config(cfg: &TrainConfig, c: &mut Checker) {
    use Interval as I;
    let t = &cfg.task;
    c.int("task.num_envs", t.num_envs as u64, I::at_least(1.0));
    c.int("task.iterations", t.iterations as u64, I::at_least(1.0));
    if let Some(ranks) = t.ranks {
        c.int("task.ranks", ranks as u64, I::at_least(1.0));
    }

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
        late,
    } = p.schedule
    {
        c.real("ppo.schedule.kl_target", kl_target, I::POSITIVE);
        if let Some(l) = late {
            c.int(
                "ppo.schedule.late.from_iteration",
                l.from_iteration as u64,
                I::NON_NEGATIVE,
            );
            c.real("ppo.schedule.late.kl_target", l.kl_target, I::POSITIVE);
        }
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
    for (name, v) in [
        ("from_per_action", &ceil.from_per_action),
        ("to_per_action", &ceil.to_per_action),
    ] {
        if !v.is_empty() {
            let v: Vec<f64> = v.iter().map(|&x| x as f64).collect();
            c.reals(&format!("policy.std_ceiling.{name}"), &v, I::POSITIVE);
        }
    }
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
    super::env::check_robot(cfg, c);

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
