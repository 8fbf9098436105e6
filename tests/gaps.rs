//! The test gaps of issue 17 item 8: the loco-manipulation env's terminations, truncations and
//! pre-reset critic observations, the reward streams, the KL-adaptive learning rate, gradient
//! clipping and the non-finite skip of the PPO update, AdamW against hand-computed numbers,
//! the velocity-tracking evaluation, domain-randomization bounds, and CLI smoke tests.

mod common;

use candle_core::{DType, Device, Tensor, Var};
use common::quiet_task_cfg;
use pfg::config::TrainConfig;
use pfg::math::{NnReal, Real};
use pfg::rl::{
    DeployedPolicy, EnvSpec, LrSchedule, PolicyConfig, Ppo, PpoConfig, Rollout, UpdateStats, VecEnv,
};
use pfg::sim::{BatchSim, BatchSimOptions, BodyClass, EnvParams, RandomizationOptions, SimRobot};
use pfg::task::observations::item_range;
use pfg::task::{
    ACTOR_ITEMS, CRITIC_ITEMS, EvalOptions, LocoManip, Stream, evaluate_velocity_tracking,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A fresh, empty temporary folder for `tag`.
fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pfg-gaps-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Row `i` of a row-major `(N, width)` buffer.
fn row(v: &[NnReal], i: usize, width: usize) -> &[NnReal] {
    &v[i * width..(i + 1) * width]
}

// ---------------------------------------------------------------------------------------------
// 1. Terminations and truncations of the loco-manipulation env.
// ---------------------------------------------------------------------------------------------

/// A time-out sets `truncated` (not `terminated`) on exactly the `max_episode_steps`-th step of
/// every episode, and resets the env: a rebuilt world (0 control steps), the nominal state at
/// rest, and an empty action history in the next observation.
#[test]
fn time_out_truncates_without_terminating_and_resets() {
    let mut cfg = quiet_task_cfg();
    let cdt = cfg.sim.sim.control_dt();
    cfg.episode_length_s = 5.0 * cdt;
    let n = 2;
    let mut env = LocoManip::new(cfg, n).unwrap();
    assert_eq!(env.spec().max_episode_steps, 5);
    env.reset(1).unwrap();
    let (da, dc) = (env.spec().actor_obs, env.spec().critic_obs);
    let last_action = item_range(&ACTOR_ITEMS, "last_action").unwrap();
    let q_nominal = env.sim().nominal_state().q.clone();
    let a = vec![0.1f32; n * 18];
    for k in 1..=12usize {
        let s = env.step(&a).unwrap();
        let end = k % 5 == 0;
        assert!(s.diverged.is_empty(), "step {k}: {:?}", s.diverged);
        assert_eq!(
            s.terminated,
            vec![false; n],
            "step {k}: a time-out is no termination"
        );
        assert_eq!(s.truncated, vec![end; n], "step {k}");
        let ids: Vec<usize> = s.final_critic_obs.iter().map(|(i, _)| *i).collect();
        assert_eq!(ids, if end { vec![0, 1] } else { vec![] }, "step {k}");
        assert_eq!(!s.episode_terms.is_empty(), end, "step {k}");
        for i in 0..n {
            let w = env.sim().world(i);
            let la = &row(&s.obs.actor, i, da)[last_action.clone()];
            if end {
                assert_eq!(w.steps(), 0, "step {k}: env {i} was not rebuilt");
                let r = env.sim().readout(i);
                let dq =
                    r.q.iter()
                        .zip(&q_nominal)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, Real::max);
                assert!(dq < 1e-4, "env {i} not back at the nominal pose ({dq} rad)");
                assert!(r.qd.iter().all(|v| v.abs() < 1e-6), "{:?}", r.qd);
                assert!(la.iter().all(|&x| x == 0.0), "{la:?}");
            } else {
                assert_eq!(w.steps(), (k % 5) as u64);
                assert!(la.iter().all(|&x| x == 0.1), "{la:?}");
            }
            assert_eq!(row(&s.obs.critic, i, dc).len(), dc);
        }
    }
}

/// A limp robot (leg stiffness 0) falls: the step it falls sets `terminated` and not
/// `truncated`, every step before it had the trunk within the termination thresholds, and
/// the env is reset to the standing nominal state.
#[test]
fn a_fall_terminates_and_resets() {
    let mut cfg = quiet_task_cfg();
    cfg.sim.sim.pd.leg = pfg::sim::Gains { kp: 0.0, kd: 0.5 };
    let tc = cfg.termination.clone();
    let n = 2;
    let mut env = LocoManip::new(cfg, n).unwrap();
    env.reset(2).unwrap();
    let z0 = env.sim().nominal_state().trunk_pose.translation.z;
    let mut fell_at = None;
    for k in 0..100 {
        let s = env.step(&vec![0.0; n * 18]).unwrap();
        assert!(s.diverged.is_empty(), "{:?}", s.diverged);
        assert_eq!(s.truncated, vec![false; n]);
        if s.terminated.iter().any(|&t| t) {
            let ids: Vec<usize> = s.final_critic_obs.iter().map(|(i, _)| *i).collect();
            let ended: Vec<usize> = (0..n).filter(|&i| s.terminated[i]).collect();
            assert_eq!(ids, ended);
            for &i in &ended {
                assert_eq!(env.sim().world(i).steps(), 0, "env {i} not reset");
                let z = env.sim().readout(i).trunk_pose.translation.z;
                assert!(
                    (z - z0).abs() < 1e-6,
                    "env {i} reset to height {z}, nominal {z0}"
                );
            }
            fell_at = Some(k);
            break;
        }
        for i in 0..n {
            let r = env.sim().readout(i);
            assert!(
                r.roll.abs() <= tc.max_roll
                    && r.pitch.abs() <= tc.max_pitch
                    && r.trunk_pose.translation.z >= tc.min_height
                    && r.collisions.trunk_ground == 0,
                "step {k}: env {i} is down but not terminated"
            );
        }
    }
    let k = fell_at.expect("a limp robot did not fall in 2 s");
    assert!(k > 2, "fell at step {k}: not a fall from standing");
}

/// A termination that coincides with the time limit is a termination only.
#[test]
fn termination_wins_over_a_simultaneous_time_out() {
    let mut cfg = quiet_task_cfg();
    cfg.episode_length_s = cfg.sim.sim.control_dt(); // every step is the last
    cfg.termination.min_height = 10.0; // and every state is a fall
    let mut env = LocoManip::new(cfg, 3).unwrap();
    env.reset(0).unwrap();
    for _ in 0..3 {
        let s = env.step(&[0.0; 3 * 18]).unwrap();
        assert_eq!(s.terminated, vec![true; 3]);
        assert_eq!(s.truncated, vec![false; 3]);
        assert_eq!(s.final_critic_obs.len(), 3);
    }
}

// ---------------------------------------------------------------------------------------------
// 2. `final_critic_obs` is the pre-reset observation.
// ---------------------------------------------------------------------------------------------

/// Two envs built alike except for the time limit run the same steps; where the short one times
/// out, its `final_critic_obs` equal the long one's critic observations of that step (no
/// reset there), bit for bit, and differ from its own post-reset observations.
#[test]
fn final_critic_obs_is_the_pre_reset_observation() {
    let n = 3;
    // Noise, randomization, pushes on.
    let long = pfg::task::LocoManipConfig {
        episode_length_s: 20.0,
        ..Default::default()
    };
    let mut short = long.clone();
    short.episode_length_s = 4.0 * short.sim.sim.control_dt();
    let mut a = LocoManip::new(short, n).unwrap();
    let mut b = LocoManip::new(long, n).unwrap();
    let dc = a.spec().critic_obs;
    assert_eq!(a.reset(9).unwrap(), b.reset(9).unwrap());
    let joints = item_range(&CRITIC_ITEMS, "joint_states").unwrap();
    for k in 1..=4usize {
        let act: Vec<f32> = (0..n * 18)
            .map(|i| (((k * 17 + i * 5) % 11) as f32 - 5.0) * 0.04)
            .collect();
        let sa = a.step(&act).unwrap();
        let sb = b.step(&act).unwrap();
        assert_eq!(sb.final_critic_obs.len(), 0);
        if k < 4 {
            assert_eq!(
                sa.obs, sb.obs,
                "step {k}: the twins differ before the time-out"
            );
            continue;
        }
        assert_eq!(sa.truncated, vec![true; n]);
        assert_eq!(sa.final_critic_obs.len(), n);
        for (i, fin) in &sa.final_critic_obs {
            assert_eq!(fin.len(), dc);
            assert_eq!(
                fin.as_slice(),
                row(&sb.obs.critic, *i, dc),
                "env {i}: not the pre-reset observation"
            );
            let post = row(&sa.obs.critic, *i, dc);
            assert_ne!(
                &fin[joints.clone()],
                &post[joints.clone()],
                "env {i}: the final observation is the post-reset one"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 3. Reward streams.
// ---------------------------------------------------------------------------------------------

/// Every built-in weight zero and two probe terms of known value: with `split_streams` the arm
/// term lands in stream 1 and the leg term in stream 0 of the row-major `(N, 2)` rewards;
/// without, both are summed into the single stream.
#[test]
fn arm_terms_reach_stream_one_and_leg_terms_stream_zero() {
    let run = |split: bool| {
        let mut cfg = quiet_task_cfg();
        cfg.rewards.split_streams = split;
        for w in cfg.rewards.weights.values_mut() {
            *w = 0.0;
        }
        let mut env = LocoManip::new(cfg, 3).unwrap();
        env.add_reward_term("leg_probe", 2.0, Stream::Legs, |_| 1.5)
            .unwrap();
        env.add_reward_term("arm_probe", 0.5, Stream::Arm, |_| 3.0)
            .unwrap();
        env.reset(4).unwrap();
        let s = env.step(&[0.0; 3 * 18]).unwrap();
        (env.spec().reward_streams.clone(), s.rewards)
    };
    let (names, r) = run(true);
    assert_eq!(names, ["legs", "arm"]);
    assert_eq!(r, [3.0, 1.5].repeat(3));
    let (names, r) = run(false);
    assert_eq!(names, ["total"]);
    assert_eq!(r, [4.5].repeat(3));
}

/// With the Table II weights and one-step episodes (so each step's per-term values are reported
/// in `episode_terms`), the mean of stream 0 over the envs is the sum of the leg terms and that
/// of stream 1 the sum of the arm terms, both non-zero.
#[test]
fn builtin_terms_split_by_their_stream() {
    let mut cfg = quiet_task_cfg();
    cfg.rewards.split_streams = true;
    cfg.episode_length_s = cfg.sim.sim.control_dt();
    let n = 4;
    let mut env = LocoManip::new(cfg, n).unwrap();
    let streams: HashMap<String, Stream> = env
        .reward_terms()
        .iter()
        .map(|t| (t.name.clone(), t.stream))
        .collect();
    assert_eq!(streams["kinematics"], Stream::Arm);
    assert_eq!(streams["pose_tracking"], Stream::Arm);
    assert_eq!(streams["linear_velocity"], Stream::Legs);
    env.reset(5).unwrap();
    for k in 0..3 {
        let a: Vec<f32> = (0..n * 18)
            .map(|i| (((k * 13 + i * 3) % 7) as f32 - 3.0) * 0.1)
            .collect();
        let s = env.step(&a).unwrap();
        assert_eq!(s.truncated, vec![true; n], "one-step episodes");
        let mut want = [0.0f64; 2];
        for (name, v) in &s.episode_terms {
            match streams.get(name) {
                Some(Stream::Legs) => want[0] += *v as f64,
                Some(Stream::Arm) => want[1] += *v as f64,
                None => {} // diagnostics (ik_solution_rate, …)
            }
        }
        for (st, w) in want.iter().enumerate() {
            let got = (0..n).map(|i| s.rewards[2 * i + st] as f64).sum::<f64>() / n as f64;
            assert!(
                (got - w).abs() < 1e-5 * (1.0 + w.abs()),
                "step {k}, stream {st}: mean reward {got}, terms sum to {w}"
            );
            assert!(w.abs() > 1e-3, "stream {st} is empty: {w}");
        }
    }
}

/// configs/roa_am.toml mixes the advantages of the env's "legs" and "arm" streams, and its leg
/// action group is the robot's twelve leg joints.
#[test]
fn roa_am_config_mixes_the_legs_and_arm_streams() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/roa_am.toml");
    let cfg = TrainConfig::load(&path, &[]).unwrap();
    let m = cfg.ppo.advantage_mixing.clone().expect("roa_am mixes");
    let env = LocoManip::new(cfg.env.clone(), 1).unwrap();
    let names = &env.spec().reward_streams;
    assert_eq!(names[m.leg_stream], "legs");
    assert_eq!(names[m.arm_stream], "arm");
    assert_eq!(m.leg_actions, 12);
    let arm = env.sim().robot().arm_joint_indices();
    assert_eq!(arm, (12..18).collect::<Vec<_>>());
    assert!(Ppo::new(cfg.ppo, &cfg.policy, env.spec(), 0).is_ok());
}

// ---------------------------------------------------------------------------------------------
// 4, 5. The PPO update: KL-adaptive learning rate, gradient clipping, non-finite skips.
// ---------------------------------------------------------------------------------------------

fn tiny_spec() -> EnvSpec {
    EnvSpec {
        num_envs: 2,
        actor_obs: 3,
        critic_obs: 3,
        actions: 2,
        reward_streams: vec!["r".into()],
        max_episode_steps: 0,
    }
}

/// One gradient step per update, no observation normalisation (so the rollout's observations
/// are what the networks see).
fn one_step_cfg(schedule: LrSchedule, lr: f64) -> PpoConfig {
    PpoConfig {
        learning_rate: lr,
        schedule,
        epochs: 1,
        minibatches: 1,
        steps_per_env: 4,
        entropy_coef: 0.0,
        normalize_observations: false,
        ..PpoConfig::default()
    }
}

fn learner(cfg: PpoConfig) -> Ppo {
    let pol = PolicyConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        ..PolicyConfig::default()
    };
    Ppo::new(cfg, &pol, &tiny_spec(), 7).unwrap()
}

const B: usize = 8;

/// A hand-made rollout of `B` samples whose old policy is the learner's current one with every
/// mean shifted by `σ_j √kl`: `KL(old ‖ new) = Σ_j (Δμ_j)²/(2σ_j²) = 2 · kl/2 = kl` per sample.
fn rollout_with_kl(ppo: &Ppo, kl: f64) -> Rollout {
    let obs: Vec<NnReal> = (0..B * 3)
        .map(|i| ((i * 7) % 5) as NnReal * 0.3 - 0.6)
        .collect();
    let mean = ppo.act_deterministic(&obs).unwrap();
    let std: Vec<NnReal> = ppo.policy().std().unwrap().to_vec1().unwrap();
    let means: Vec<NnReal> = mean
        .iter()
        .enumerate()
        .map(|(k, m)| m + std[k % 2] * (kl.sqrt() as NnReal))
        .collect();
    let log_det: f64 = std.iter().map(|s| (*s as f64).ln()).sum();
    let lp = (-log_det - 2.0 * 0.918_938_533_204_672_8) as NnReal;
    let returns: Vec<NnReal> = (0..B).map(|i| i as NnReal - 3.5).collect();
    Rollout {
        actor_obs: obs.clone(),
        critic_obs: obs,
        actions: means.clone(),
        log_probs: vec![lp; B],
        means,
        std,
        values: vec![0.0; B],
        advantages: returns.clone(),
        returns,
        ..Rollout::default()
    }
}

/// rsl_rl's rule on hand-computed cases: `kl > 2·target → lr/1.5`, `kl < target/2 → lr·1.5`,
/// otherwise unchanged, clamped to `[min, max]`; each step uses the rate from before it.
#[test]
fn kl_adaptive_learning_rate_follows_the_rsl_rl_rule() {
    let schedule = LrSchedule::Adaptive {
        kl_target: 0.01,
        factor: 1.5,
        min: 2e-4,
        max: 3e-3,
        late: None,
    };
    let mut ppo = learner(one_step_cfg(schedule, 1e-3));
    // (measured KL, learning rate after the update)
    let cases = [
        (0.05, 1e-3 / 1.5),      // 6.667e-4
        (0.05, 1e-3 / 2.25),     // 4.444e-4
        (0.05, 1e-3 / 3.375),    // 2.963e-4
        (0.05, 2e-4),            // 1.975e-4, clamped to min
        (0.05, 2e-4),            // stays at min
        (0.01, 2e-4),            // on target: unchanged
        (0.019, 2e-4),           // below 2·target: unchanged
        (0.0055, 2e-4),          // above target/2: unchanged
        (0.001, 3e-4),           // ×1.5
        (0.0045, 4.5e-4),        // just below target/2: ×1.5
        (0.001, 6.75e-4),        //
        (0.001, 1.0125e-3),      //
        (0.001, 1.51875e-3),     //
        (0.001, 2.278125e-3),    //
        (0.001, 3e-3),           // 3.417e-3, clamped to max
        (0.001, 3e-3),           // stays at max
        (0.021, 3e-3 / 1.5),     // just above 2·target: ÷1.5
        (0.3, 3e-3 / 1.5 / 1.5), // far above
    ];
    let mut lr = 1e-3;
    for (k, (kl, want)) in cases.into_iter().enumerate() {
        assert!((ppo.learning_rate() - lr).abs() < 1e-15);
        let s: UpdateStats = ppo.update(&rollout_with_kl(&ppo, kl)).unwrap();
        assert_eq!(s.skipped_non_finite, 0);
        assert!(
            (s.kl - kl).abs() < 1e-5 + 1e-3 * kl,
            "case {k}: measured KL {} for {kl}",
            s.kl
        );
        assert!(
            (s.learning_rate - lr).abs() < 1e-12 * lr,
            "case {k}: the step used {} instead of {lr}",
            s.learning_rate
        );
        let got = ppo.learning_rate();
        assert!(
            (got - want).abs() < 1e-12 * want,
            "case {k}: KL {kl}, lr {lr} -> {got}, want {want}"
        );
        lr = got;
    }
    // The fixed schedule ignores the KL.
    let mut fixed = learner(one_step_cfg(LrSchedule::Fixed {}, 1e-3));
    for kl in [0.3, 0.0001] {
        fixed.update(&rollout_with_kl(&fixed, kl)).unwrap();
        assert_eq!(fixed.learning_rate(), 1e-3);
    }
}

/// The learner's saved tensors and state (Adam moments, step count).
fn saved(ppo: &Ppo, dir: &Path, tag: &str) -> (HashMap<String, Tensor>, serde_json::Value) {
    let p = dir.join(format!("{tag}.safetensors"));
    let state = ppo.save_state(&p).unwrap();
    (
        candle_core::safetensors::load(&p, &Device::Cpu).unwrap(),
        state,
    )
}

/// Every `adam_m.*` tensor, flattened in name order.
fn first_moments(t: &HashMap<String, Tensor>) -> Vec<f64> {
    let mut names: Vec<&String> = t.keys().filter(|k| k.starts_with("adam_m.")).collect();
    names.sort();
    names
        .into_iter()
        .flat_map(|k| {
            t[k].flatten_all()
                .unwrap()
                .to_dtype(DType::F64)
                .unwrap()
                .to_vec1::<f64>()
                .unwrap()
        })
        .collect()
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// After one Adam step from zero moments `m = (1 − β₁) g`, so the saved first moments give the
/// applied gradient: unclipped it is the raw gradient `g`; with `max_grad_norm = c < ‖g‖` it is
/// `g · c/(‖g‖ + 10⁻⁶)` (norm `c`, same direction); with `c > ‖g‖` it is `g` bit for bit.
#[test]
fn gradients_are_clipped_to_the_global_norm() {
    let dir = temp_dir("clip");
    let with_clip = |c: f64| {
        let mut cfg = one_step_cfg(LrSchedule::Fixed {}, 1e-3);
        cfg.max_grad_norm = c;
        learner(cfg)
    };
    let mut raw = with_clip(1e12);
    let r = rollout_with_kl(&raw, 0.02);
    raw.update(&r).unwrap();
    let g: Vec<f64> = first_moments(&saved(&raw, &dir, "raw").0)
        .iter()
        .map(|m| m / 0.1)
        .collect();
    let gn = norm(&g);
    assert!(gn > 0.1, "raw gradient norm {gn}: too small to clip");

    let c = 0.25 * gn;
    let mut clipped = with_clip(c);
    clipped.update(&r).unwrap();
    let gc: Vec<f64> = first_moments(&saved(&clipped, &dir, "clipped").0)
        .iter()
        .map(|m| m / 0.1)
        .collect();
    let scale = c / (gn + 1e-6);
    assert!(
        (norm(&gc) - c).abs() < 1e-4 * c,
        "clipped norm {} for max_grad_norm {c}",
        norm(&gc)
    );
    let gmax = g.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    for (a, b) in gc.iter().zip(&g) {
        assert!((a - scale * b).abs() < 1e-5 * gmax, "{a} vs {}", scale * b);
    }

    let mut loose = with_clip(4.0 * gn);
    loose.update(&r).unwrap();
    assert_eq!(
        first_moments(&saved(&loose, &dir, "loose").0),
        first_moments(&saved(&raw, &dir, "raw2").0)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A non-finite return in one sample spoils exactly the minibatch holding it in every epoch:
/// those steps are skipped and counted, the others are taken (Adam's step count says so). With
/// every sample non-finite nothing changes: parameters, Adam step, learning rate.
#[test]
fn non_finite_minibatches_are_skipped_and_counted() {
    let dir = temp_dir("nonfinite");
    let cfg = PpoConfig {
        epochs: 3,
        minibatches: 4, // 8 samples: four minibatches of two
        ..one_step_cfg(PpoConfig::default().schedule, 1e-3)
    };
    let mut ppo = learner(cfg.clone());
    let mut r = rollout_with_kl(&ppo, 0.001);
    r.returns[3] = NnReal::NAN;
    let s = ppo.update(&r).unwrap();
    assert_eq!(
        s.skipped_non_finite, 3,
        "one minibatch per epoch holds the NaN"
    );
    assert_eq!(saved(&ppo, &dir, "some").1["adam_step"], 12 - 3);
    assert!(s.value.is_finite() && s.kl.is_finite());

    let mut ppo = learner(cfg);
    let (before, _) = saved(&ppo, &dir, "before");
    let mut r = rollout_with_kl(&ppo, 0.001);
    r.returns = vec![NnReal::INFINITY; B];
    let s = ppo.update(&r).unwrap();
    assert_eq!(s.skipped_non_finite, 12);
    assert_eq!(s.learning_rate, 0.0, "no step was taken");
    assert_eq!(ppo.learning_rate(), 1e-3);
    let (after, state) = saved(&ppo, &dir, "after");
    assert_eq!(state["adam_step"], 0);
    for (k, t) in &before {
        let (a, b): (Vec<f32>, Vec<f32>) = (
            t.flatten_all().unwrap().to_vec1().unwrap(),
            after[k].flatten_all().unwrap().to_vec1().unwrap(),
        );
        assert_eq!(a, b, "{k} changed although every step was skipped");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// 6. AdamW against hand-computed numbers.
// ---------------------------------------------------------------------------------------------

/// Three AdamW steps (η = 0.1, λ = 0.1, β = (0.9, 0.999), ε = 1e-8) on `θ₀ = (1, −2, 0.5)` with
/// the gradients `g₁ = (0.5, −1, 0)`, `g₂ = (−1, 2, 0.25)`, `g₃ = (0.25, 0.5, −4)`, against the
/// values worked by hand (bias-corrected moments; the decay `θ(1 − ηλ)` applies even where the
/// gradient is zero, and is not fed through the moments). A variable without a gradient is
/// left alone.
#[test]
fn adamw_matches_hand_computed_steps() {
    let dev = Device::Cpu;
    let theta = Var::from_slice(&[1.0f64, -2.0, 0.5], 3, &dev).unwrap();
    let other = Var::from_slice(&[3.0f64], 1, &dev).unwrap();
    let mut adam = pfg::rl::optim::Adam::new(vec![theta.clone(), other.clone()], 0.1, 0.1).unwrap();
    let grads = [[0.5, -1.0, 0.0], [-1.0, 2.0, 0.25], [0.25, 0.5, -4.0]];
    // Step 1: m̂ = g, v̂ = g², so θ₁ = θ₀(1 − 0.01) − 0.1·sign(g) (0 where g = 0).
    // Step 2, first entry: m = 0.9·0.05 − 0.1 = −0.055, v = 0.999·2.5e-4 + 1e-3 = 1.24975e-3,
    //   m̂ = −0.055/0.19, v̂ = 1.24975e-3/1.999e-3, θ₂ = 0.89·0.99 + 0.1·0.3661 = 0.9177104.
    let want = [
        [0.89, -1.88, 0.495],
        [0.917_710_4, -1.897_810_4, 0.415_636_3],
        [0.922_202_3, -1.920_397_4, 0.471_650_7],
    ];
    for (t, (g, w)) in grads.iter().zip(&want).enumerate() {
        let gt = Tensor::new(g, &dev).unwrap();
        let loss = (theta.as_tensor() * &gt).unwrap().sum_all().unwrap();
        adam.step(&loss.backward().unwrap()).unwrap();
        let got: Vec<f64> = theta.as_tensor().to_vec1().unwrap();
        for (a, b) in got.iter().zip(w) {
            assert!((a - b).abs() < 1e-7, "step {}: {got:?} vs {w:?}", t + 1);
        }
        assert_eq!(adam.step, t as u64 + 1);
    }
    assert_eq!(other.as_tensor().to_vec1::<f64>().unwrap(), [3.0]);
    // The first moments after three steps: m₃ = 0.1·(0.81 g₁ + 0.9 g₂ + g₃).
    let m: Vec<f64> = adam.moments().0[0].to_vec1().unwrap();
    for (j, mj) in m.iter().enumerate() {
        let want = 0.1 * (0.81 * grads[0][j] + 0.9 * grads[1][j] + grads[2][j]);
        assert!((mj - want).abs() < 1e-12, "{m:?}");
    }
}

/// The plain-`f32` AdamW pass (contiguous `F32` CPU variables) gives the same bits as the
/// tensor ops it replaces, over 20 steps of random gradients with weight decay, moments
/// included; a variable in another layout (a transposed view) takes the tensor path.
#[test]
fn adam_fast_path_is_bit_identical_to_the_tensor_ops() {
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let init: Vec<f32> = (0..600).map(|_| rng.random_range(-2.0f32..2.0)).collect();
    let make = || {
        let a = Var::from_slice(&init[..500], (20, 25), &dev).unwrap();
        let b = Var::from_slice(&init[500..], 100, &dev).unwrap();
        (a, b)
    };
    let (a1, b1) = make();
    let (a2, b2) = make();
    let mut fast = pfg::rl::optim::Adam::new(vec![a1.clone(), b1.clone()], 3e-3, 0.05).unwrap();
    let mut reference =
        pfg::rl::optim::Adam::new(vec![a2.clone(), b2.clone()], 3e-3, 0.05).unwrap();
    for step in 0..20 {
        let ga: Vec<f32> = (0..500).map(|_| rng.random_range(-1e-2f32..1e-2)).collect();
        let gb: Vec<f32> = (0..100).map(|_| rng.random_range(-5.0f32..5.0)).collect();
        let (ga, gb) = (
            Tensor::from_vec(ga, (20, 25), &dev).unwrap(),
            Tensor::from_vec(gb, 100, &dev).unwrap(),
        );
        let loss = |a: &Var, b: &Var| {
            ((a.as_tensor() * &ga).unwrap().sum_all().unwrap()
                + (b.as_tensor() * &gb).unwrap().sum_all().unwrap())
            .unwrap()
        };
        fast.step(&loss(&a1, &b1).backward().unwrap()).unwrap();
        reference
            .step_reference(&loss(&a2, &b2).backward().unwrap())
            .unwrap();
        let bits = |t: &Tensor| -> Vec<u32> {
            t.flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
                .iter()
                .map(|x| x.to_bits())
                .collect()
        };
        assert_eq!(bits(a1.as_tensor()), bits(a2.as_tensor()), "step {step}");
        assert_eq!(bits(b1.as_tensor()), bits(b2.as_tensor()), "step {step}");
        let ((m1, v1), (m2, v2)) = (fast.moments(), reference.moments());
        for i in 0..2 {
            assert_eq!(bits(&m1[i]), bits(&m2[i]), "m, step {step}");
            assert_eq!(bits(&v1[i]), bits(&v2[i]), "v, step {step}");
        }
    }
    // The parameters moved (the test is not vacuous).
    let moved: Vec<f32> = a1.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
    assert!(moved.iter().zip(&init).any(|(a, b)| (a - b).abs() > 1e-3));
}

// ---------------------------------------------------------------------------------------------
// 7. Velocity-tracking evaluation.
// ---------------------------------------------------------------------------------------------

/// A learner whose actor outputs zero actions for any observation (last layer zeroed).
fn zero_policy(spec: &EnvSpec) -> Ppo {
    let pol = PolicyConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        ..PolicyConfig::default()
    };
    let ppo = Ppo::new(PpoConfig::default(), &pol, spec, 0).unwrap();
    {
        let data = ppo.varmap().data().lock().unwrap();
        let mut zeroed = 0;
        for (name, var) in data.iter() {
            if name.starts_with("actor.l1.") {
                var.set(&var.as_tensor().zeros_like().unwrap()).unwrap();
                zeroed += 1;
            }
        }
        assert_eq!(zeroed, 2, "actor output layer not found");
    }
    ppo
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

/// Zero actions keep the robot standing whatever the command, so its motion is the same in two
/// evaluations that differ only in the command range. With range 0 the LVTE is the robot's own
/// mean speed `s`; with range 1 each command's error `‖v − c‖` is within `‖v‖` of `‖c‖`
/// (triangle inequality), so the LVTE is within `s` of the mean command norm (the commands
/// drawn as the evaluation documents: `seed ^ 0x7e10`, uniform in `±range` on vx, vy, ω_z), and
/// likewise the AVTE and the standard deviations (within the RMS of the speeds). The velocity
/// reward is at least `exp(−LVTE/σ)` (Jensen).
#[test]
fn velocity_tracking_of_a_standing_robot_is_the_command_size() {
    let n = 4;
    let cfg = pfg::task::eval::eval_env_config(&quiet_task_cfg());
    let sigma = cfg.rewards.params.lin_vel_sigma;
    let mut env = LocoManip::new(cfg, n).unwrap();
    let ppo = zero_policy(env.spec());
    assert!(
        ppo.act_deterministic(&vec![0.3; n * env.spec().actor_obs])
            .unwrap()
            .iter()
            .all(|&a| a == 0.0)
    );
    let options = |range: Real| EvalOptions {
        targets: 0,
        commands: n,
        command_range: range,
        command_s: 1.0,
        measure_s: 0.5,
        seed: 11,
        ..EvalOptions::default()
    };
    let mut policy = DeployedPolicy::new(&ppo, n, env.spec().actor_obs);
    let still = evaluate_velocity_tracking(&mut env, &mut policy, &options(0.0)).unwrap();
    assert_eq!((still.commands, still.falls), (n, 0));
    assert!(
        still.lvte_mean < 0.1 && still.avte_mean < 0.1,
        "a standing robot tracks zero badly: {still:?}"
    );
    let jensen = (-still.lvte_mean / sigma).exp();
    assert!(
        still.velocity_reward >= jensen - 1e-12 && still.velocity_reward <= 1.0,
        "{still:?}"
    );

    let moving = evaluate_velocity_tracking(&mut env, &mut policy, &options(1.0)).unwrap();
    assert_eq!((moving.commands, moving.falls), (n, 0));
    let mut rng = ChaCha8Rng::seed_from_u64(11 ^ 0x7e10);
    let (mut lin, mut ang) = (Vec::new(), Vec::new());
    for _ in 0..n {
        let vx: Real = rng.random_range(-1.0..=1.0);
        let vy: Real = rng.random_range(-1.0..=1.0);
        let wz: Real = rng.random_range(-1.0..=1.0);
        lin.push((vx * vx + vy * vy).sqrt());
        ang.push(wz.abs());
    }
    let ((lm, ls), (am, as_)) = (mean_std(&lin), mean_std(&ang));
    let rms = |m: f64, s: f64| (m * m + s * s).sqrt();
    let eps = 1e-9;
    assert!(
        (moving.lvte_mean - lm).abs() <= still.lvte_mean + eps,
        "LVTE {} vs mean command norm {lm} (robot speed {})",
        moving.lvte_mean,
        still.lvte_mean
    );
    assert!(
        (moving.avte_mean - am).abs() <= still.avte_mean + eps,
        "AVTE {} vs mean |ω_cmd| {am} (robot yaw rate {})",
        moving.avte_mean,
        still.avte_mean
    );
    assert!((moving.lvte_std - ls).abs() <= rms(still.lvte_mean, still.lvte_std) + eps);
    assert!((moving.avte_std - as_).abs() <= rms(still.avte_mean, still.avte_std) + eps);
    assert!(lm > 0.2 && moving.lvte_mean > still.lvte_mean);
}

// ---------------------------------------------------------------------------------------------
// 9. Domain randomization.
// ---------------------------------------------------------------------------------------------

fn narrow_options() -> RandomizationOptions {
    use pfg::sim::Range;
    RandomizationOptions {
        enabled: true,
        trunk_mass_scale: Range(1.5, 2.0),
        leg_mass_scale: Range(0.6, 0.7),
        arm_mass_scale: Range(1.1, 1.3),
        friction: Range(0.2, 0.3),
        motor_strength: Range(0.75, 0.8),
    }
}

/// Checks one draw against `o` and returns (trunk, leg, first arm, friction, motor) scales.
fn check_draw(robot: &SimRobot, o: &RandomizationOptions, p: &EnvParams) -> [Real; 5] {
    let inside = |r: pfg::sim::Range, x: Real, what: &str| {
        assert!(
            r.0 <= x && x <= r.1,
            "{what} = {x} outside [{}, {}]",
            r.0,
            r.1
        );
    };
    assert_eq!(p.mass_scale.len(), robot.bodies.len());
    let (mut trunk, mut leg, mut arm) = (None, None, Vec::new());
    for (b, &s) in robot.bodies.iter().zip(&p.mass_scale) {
        match b.class {
            BodyClass::Trunk => {
                inside(o.trunk_mass_scale, s, "trunk mass scale");
                trunk = Some(s);
            }
            BodyClass::Leg => {
                inside(o.leg_mass_scale, s, "leg mass scale");
                // One draw for all leg links.
                assert_eq!(*leg.get_or_insert(s), s, "leg links scaled differently");
            }
            BodyClass::Arm => {
                inside(o.arm_mass_scale, s, "arm mass scale");
                arm.push(s);
            }
        }
    }
    inside(o.friction, p.friction, "friction");
    inside(o.motor_strength, p.motor_strength, "motor strength");
    assert!(arm.len() >= 2);
    [
        trunk.unwrap(),
        leg.unwrap(),
        arm[0],
        p.friction,
        p.motor_strength,
    ]
}

/// Many draws of the default and of narrow configured ranges: every parameter lies in its
/// interval, and the draws spread over it (they do randomize; the mean is near the middle of a
/// uniform draw); arm links get independent draws; disabled means nominal.
#[test]
fn randomization_draws_stay_within_their_bounds_and_vary() {
    let robot = SimRobot::aliengo_z1();
    for o in [RandomizationOptions::default(), narrow_options()] {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let draws: Vec<[Real; 5]> = (0..2000)
            .map(|_| check_draw(&robot, &o, &EnvParams::sample(&robot, &o, 0.7, &mut rng)))
            .collect();
        let ranges = [
            o.trunk_mass_scale,
            o.leg_mass_scale,
            o.arm_mass_scale,
            o.friction,
            o.motor_strength,
        ];
        for (k, r) in ranges.iter().enumerate() {
            let xs: Vec<Real> = draws.iter().map(|d| d[k]).collect();
            let lo = xs.iter().cloned().fold(Real::INFINITY, Real::min);
            let hi = xs.iter().cloned().fold(Real::NEG_INFINITY, Real::max);
            let w = r.1 - r.0;
            assert!(
                hi - lo > 0.95 * w,
                "parameter {k}: draws span [{lo}, {hi}] of {r:?}"
            );
            let (m, _) = mean_std(&xs);
            assert!(
                (m - 0.5 * (r.0 + r.1)).abs() < 0.05 * w,
                "parameter {k}: mean {m} of {r:?}"
            );
        }
        let p = EnvParams::sample(&robot, &o, 0.7, &mut rng);
        let arm: Vec<Real> = robot
            .bodies
            .iter()
            .zip(&p.mass_scale)
            .filter(|(b, _)| b.class == BodyClass::Arm)
            .map(|(_, s)| *s)
            .collect();
        assert!(arm.windows(2).any(|w| w[0] != w[1]), "{arm:?}");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let p = EnvParams::sample(&robot, &RandomizationOptions::disabled(), 0.7, &mut rng);
    assert_eq!(p, EnvParams::nominal(&robot, 0.7));
    assert!(p.mass_scale.iter().all(|&s| s == 1.0) && p.friction == 0.7);
}

/// The simulator's worlds are built with such draws: each world's parameters lie in the
/// configured intervals and worlds differ; a reset of one world draws anew for it and leaves
/// the others as they were.
#[test]
fn simulated_worlds_use_randomized_parameters_within_bounds() {
    let o = narrow_options();
    let opts = BatchSimOptions {
        num_envs: 6,
        seed: 5,
        randomization: o.clone(),
        perturbation: pfg::sim::PerturbationOptions::disabled(),
        ..BatchSimOptions::default()
    };
    let robot = SimRobot::aliengo_z1();
    let mut sim = BatchSim::new(robot.clone(), opts).unwrap();
    let mut seen = Vec::new();
    for i in 0..6 {
        let d = check_draw(&robot, &o, sim.world(i).params());
        assert!(!seen.contains(&d), "two worlds drew the same parameters");
        seen.push(d);
    }
    let before: Vec<EnvParams> = (0..6).map(|i| sim.world(i).params().clone()).collect();
    sim.reset(&[0]).unwrap();
    let after = sim.world(0).params().clone();
    check_draw(&robot, &o, &after);
    assert_ne!(before[0], after, "a reset did not redraw the parameters");
    for (i, b) in before.iter().enumerate().skip(1) {
        assert_eq!(
            sim.world(i).params(),
            b,
            "resetting world 0 changed world {i}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// 8. CLI smoke tests.
// ---------------------------------------------------------------------------------------------

fn pfg_cli(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pfg"))
        .args(args)
        .output()
        .unwrap()
}

/// Runs `pfg args…`, failing with its output unless it exits 0; returns stdout.
fn pfg_ok(args: &[String]) -> String {
    let out = pfg_cli(args);
    assert!(
        out.status.success(),
        "pfg {}: exit {:?}\nstdout:\n{}\nstderr:\n{}",
        args.join(" "),
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// `--set` pairs for a tiny loco-manipulation run.
fn tiny_sets(extra: &[String]) -> Vec<String> {
    let mut args = Vec::new();
    for s in [
        "task.num_envs=4",
        "task.iterations=2",
        "ppo.steps_per_env=8",
        "ppo.epochs=1",
        "ppo.minibatches=2",
        "policy.actor_hidden=[16]",
        "policy.critic_hidden=[16]",
        "runner.progress=false",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain(extra.iter().cloned())
    {
        args.push("--set".to_string());
        args.push(s);
    }
    args
}

fn assert_files(dir: &Path, files: &[&str]) {
    for f in files {
        let p = dir.join(f);
        assert!(
            p.is_file() && std::fs::metadata(&p).unwrap().len() > 0,
            "{} missing or empty",
            p.display()
        );
    }
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `pfg train` (AAC+PFG config, 2 tiny iterations) writes its run; `pfg eval` on it writes
/// eval.json (with the requested counts), eval.md, workspace_map.png and training_curves.png;
/// `pfg play` runs and prints the command it was given; a malformed command is an error.
#[test]
fn cli_train_then_eval_and_play() {
    let dir = temp_dir("cli-run").join("tiny");
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/aac_pfg.toml");
    let mut args = strings(&["train", "--config"]);
    args.push(config.display().to_string());
    args.extend(tiny_sets(&[format!("runner.dir=\"{}\"", dir.display())]));
    pfg_ok(&args);
    assert_files(
        &dir,
        &[
            "config.toml",
            "log.csv",
            "checkpoint.json",
            "learning_curve.png",
        ],
    );
    let log = std::fs::read_to_string(dir.join("log.csv")).unwrap();
    assert_eq!(log.lines().count(), 3, "header + 2 iterations:\n{log}");
    let saved = TrainConfig::load(&dir.join("config.toml"), &[]).unwrap();
    assert_eq!(saved.task.num_envs, 4);
    assert_eq!(saved.env.rewards.weights["kinematics"], 0.16);

    let run = dir.display().to_string();
    let mut eval = strings(&["eval", "--run", &run]);
    eval.extend(strings(&[
        "--targets",
        "8",
        "--commands",
        "4",
        "--num-envs",
        "4",
    ]));
    let out = pfg_ok(&eval);
    assert!(out.contains("| tiny |"), "{out}");
    // Not the paper's protocol: the files are named by it.
    let stem = "eval_randomized_8t_4c_seed2024";
    assert_files(
        &dir,
        &[
            &format!("{stem}.json"),
            &format!("{stem}.md"),
            &format!("{stem}_workspace_map.png"),
            "training_curves.png",
        ],
    );
    assert!(!dir.join("eval.json").exists());
    let report = read_json(&dir.join(format!("{stem}.json")));
    let r = &report[0];
    assert_eq!(report.as_array().unwrap().len(), 1);
    assert_eq!(r["name"], "tiny");
    assert_eq!(r["iterations"], 2);
    assert_eq!(r["env_steps"], 2 * 4 * 8);
    assert_eq!(r["pose"]["targets"], 8);
    assert_eq!(r["pose"]["samples"].as_array().unwrap().len(), 8);
    assert_eq!(r["velocity"]["commands"], 4);
    assert_eq!(r["options"]["targets"], 8);
    assert_eq!(r["options"]["protocol"], "randomized");
    let md = std::fs::read_to_string(dir.join(format!("{stem}.md"))).unwrap();
    assert!(
        md.starts_with("| method |") && md.contains("| tiny |"),
        "{md}"
    );

    let play = |extra: &[&str]| {
        let mut a = strings(&["play", "--run", &run, "--seconds", "0.5", "--num-envs", "2"]);
        a.extend(strings(extra));
        a
    };
    let out = pfg_ok(&play(&["--command", "0.5,0,-0.25"]));
    // 0.5 s = 25 control steps: one report line, at t = 0.50 s, with the fixed command.
    let rows: Vec<&str> = out
        .lines()
        .filter(|l| l.trim_start().starts_with("0.50"))
        .collect();
    assert_eq!(rows.len(), 1, "{out}");
    let head: Vec<&str> = rows[0]
        .split('|')
        .next()
        .unwrap()
        .split_whitespace()
        .collect();
    assert_eq!(head, ["0.50", "0.50", "0.00", "-0.25"], "{out}");
    pfg_ok(&play(&[]));
    // The animation: 0.5 s at 12.5 fps = the first frame + 6 (one every 4 control steps).
    let gif = dir.join("play.gif");
    let frames = dir.join("frames");
    let out = pfg_ok(&play(&[
        "--gif",
        &gif.display().to_string(),
        "--frames",
        &frames.display().to_string(),
    ]));
    assert!(out.contains("7 frames"), "{out}");
    assert!(std::fs::metadata(&gif).unwrap().len() > 1000);
    assert!(frames.join("frame_0006.png").exists() && !frames.join("frame_0007.png").exists());
    let bad_fps = pfg_cli(&play(&["--gif", &gif.display().to_string(), "--fps", "0"]));
    assert!(!bad_fps.status.success());
    assert!(String::from_utf8_lossy(&bad_fps.stderr).contains("--fps"));
    // The ONNX export of the same run.
    let onnx = dir.join("policy.onnx");
    let out = pfg_ok(&strings(&[
        "export",
        "--run",
        &run,
        "--onnx",
        &onnx.display().to_string(),
    ]));
    assert!(
        out.contains("obs (batch, 77) -> actions (batch, 18)"),
        "{out}"
    );
    assert!(std::fs::metadata(&onnx).unwrap().len() > 1000);
    let missing = pfg_cli(&strings(&[
        "export",
        "--run",
        "/nonexistent/run",
        "--onnx",
        "x.onnx",
    ]));
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/run"));
    let bad = pfg_cli(&play(&["--command", "1,2"]));
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--command"));
    let _ = std::fs::remove_dir_all(dir.parent().unwrap());
}

/// `pfg eval` never replaces what it should not: a look at a copy of the committed AAC+PFG run
/// with another protocol leaves its `eval.json`, `eval.md` and figures as they were; zero
/// targets or commands, a NaN play command and a `config.toml` that disagrees with the
/// checkpoint are refused before any work; a report of another env count is replaced only with
/// `--overwrite`; `--protocol nominal` writes its own files and records its protocol.
#[test]
fn cli_eval_names_files_by_protocol_and_refuses_what_it_would_replace() {
    let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("results/aac_pfg");
    let dir = temp_dir("cli-eval-protocol").join("aac_pfg");
    copy_tree(&committed, &dir);
    let kept = [
        "eval.json",
        "eval.md",
        "workspace_map.png",
        "training_curves.png",
    ];
    let before: Vec<Vec<u8>> = kept
        .iter()
        .map(|f| std::fs::read(dir.join(f)).unwrap())
        .collect();
    let run = dir.display().to_string();
    let eval = |extra: &[&str]| {
        let mut a = strings(&["eval", "--run", &run, "--num-envs", "4"]);
        a.extend(strings(extra));
        a
    };
    let refused = |args: Vec<String>, want: &str| {
        let out = pfg_cli(&args);
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(
            !out.status.success() && err.contains(want),
            "{}: {err}",
            args.join(" ")
        );
    };
    refused(eval(&["--targets", "0"]), "targets = 0");
    refused(eval(&["--commands", "0"]), "commands = 0");
    refused(eval(&["--protocol", "exact"]), "`exact`");
    let out = pfg_ok(&eval(&["--targets", "8", "--commands", "4"]));
    assert!(out.contains("eval_randomized_8t_4c_seed2024.json"), "{out}");
    for (f, b) in kept.iter().zip(&before) {
        assert!(
            std::fs::read(dir.join(f)).unwrap() == *b,
            "{f} changed by a look at the run"
        );
    }
    // The same evaluation again replaces its own file; another env count is refused.
    pfg_ok(&eval(&["--targets", "8", "--commands", "4"]));
    let mut two = strings(&["eval", "--run", &run, "--num-envs", "2", "--targets", "8"]);
    two.extend(strings(&["--commands", "4"]));
    refused(two.clone(), "evaluated on 4 envs");
    two.push("--overwrite".into());
    pfg_ok(&two);
    let r = read_json(&dir.join("eval_randomized_8t_4c_seed2024.json"));
    assert_eq!(r[0]["eval_envs"], 2);
    // The nominal protocol: its own files, its protocol on record.
    pfg_ok(&eval(&[
        "--targets",
        "8",
        "--commands",
        "4",
        "--protocol",
        "nominal",
    ]));
    let r = read_json(&dir.join("eval_nominal_8t_4c_seed2024.json"));
    assert_eq!(r[0]["options"]["protocol"], "nominal");
    // A NaN command for play.
    let mut play = strings(&["play", "--run", &run, "--seconds", "0.1", "--num-envs", "1"]);
    play.extend(strings(&["--command", "nan,0,0"]));
    refused(play, "--command vx,vy,wz is not finite");
    // config.toml that describes other networks than the checkpoint holds.
    let cfg_path = dir.join("config.toml");
    let text = std::fs::read_to_string(&cfg_path).unwrap();
    let saved = TrainConfig::load(&cfg_path, &[]).unwrap();
    let edited =
        TrainConfig::from_toml_str(&text, "edited", &["policy.actor_hidden=[64, 64]".into()])
            .unwrap();
    std::fs::write(&cfg_path, edited.to_toml().unwrap()).unwrap();
    let want = format!(
        "policy.actor_hidden: config.toml [64, 64], checkpoint {:?}",
        saved.policy.actor_hidden
    );
    refused(eval(&["--targets", "8", "--commands", "4"]), &want);
    let mut export = strings(&["export", "--run", &run, "--onnx"]);
    export.push(dir.join("p.onnx").display().to_string());
    refused(export, "policy.actor_hidden");
    let _ = std::fs::remove_dir_all(dir.parent().unwrap());
}

/// `pfg ablate` on two tiny configurations trains and evaluates both (named by file stem, each
/// in `<out>/<stem>` with its own settings) and writes the Fig. 5 curves and the joint table.
#[test]
fn cli_ablate_two_tiny_configs() {
    let root = temp_dir("cli-ablate");
    let tiny = |kinematics: f64| {
        format!(
            "[task]\nname = \"loco_manip\"\nnum_envs = 4\niterations = 1\n\n[ppo]\n\
             steps_per_env = 8\nepochs = 1\nminibatches = 2\n\n[policy]\nactor_hidden = [16]\n\
             critic_hidden = [16]\n\n[runner]\nprogress = false\n\n[env.rewards.weights]\n\
             kinematics = {kinematics:?}\n"
        )
    };
    let (a, b) = (root.join("plain.toml"), root.join("pfg.toml"));
    std::fs::write(&a, tiny(0.0)).unwrap();
    std::fs::write(&b, tiny(0.16)).unwrap();
    let out = root.join("out");
    let mut args = strings(&["ablate", "--configs"]);
    args.push(format!("{},{}", a.display(), b.display()));
    args.extend(strings(&[
        "--iterations",
        "2",
        "--targets",
        "4",
        "--commands",
        "4",
    ]));
    args.push("--out".into());
    args.push(out.display().to_string());
    pfg_ok(&args);
    assert_files(
        &out,
        &[
            "eval.json",
            "eval.md",
            "fig5_ik_solution_rate.png",
            "fig5_velocity_tracking_reward.png",
        ],
    );
    let report = read_json(&out.join("eval.json"));
    let reports = report.as_array().unwrap();
    assert_eq!(reports.len(), 2);
    for (r, (name, kin)) in reports.iter().zip([("plain", 0.0), ("pfg", 0.16)]) {
        assert_eq!(r["name"], name);
        assert_eq!(r["iterations"], 2, "--iterations overrides the file");
        assert_eq!(r["pose"]["targets"], 4);
        assert_eq!(r["velocity"]["commands"], 4);
        let run = out.join(name);
        assert_files(&run, &["config.toml", "log.csv", "checkpoint.json"]);
        let cfg = TrainConfig::load(&run.join("config.toml"), &[]).unwrap();
        assert_eq!(cfg.env.rewards.weights["kinematics"], kin);
        assert_eq!(cfg.runner.dir, run);
    }
    let md = std::fs::read_to_string(out.join("eval.md")).unwrap();
    assert!(md.contains("| plain |") && md.contains("| pfg |"), "{md}");
    let _ = std::fs::remove_dir_all(&root);
}

/// `pfg ablate --seeds` with a method given as config + overrides: one run per method and seed
/// in `<out>/<method>/seed<S>`, the seed table (mean ± std of the runs' own reports) and seed
/// bands; run again it reuses every run and evaluation, with more iterations it resumes them.
#[test]
fn cli_ablate_with_seeds_reuses_and_resumes_its_runs() {
    let root = temp_dir("cli-ablate-seeds");
    let cfg = root.join("plain.toml");
    std::fs::write(
        &cfg,
        "[task]\nname = \"loco_manip\"\nnum_envs = 4\niterations = 1\n\n[ppo]\n\
         steps_per_env = 8\nepochs = 1\nminibatches = 2\n\n[policy]\nactor_hidden = [16]\n\
         critic_hidden = [16]\n\n[runner]\nprogress = false\n",
    )
    .unwrap();
    let out = root.join("out");
    let args = |iterations: &str| {
        let mut a = strings(&["ablate", "--configs"]);
        a.push(cfg.display().to_string());
        a.push("--method".into());
        a.push(format!(
            "ik: {}; env.arm_action=\"ik_residual\"",
            cfg.display()
        ));
        a.extend(strings(&[
            "--seeds",
            "1,2",
            "--iterations",
            iterations,
            "--targets",
            "4",
            "--commands",
            "3",
            "--out",
        ]));
        a.push(out.display().to_string());
        a
    };
    let first = pfg_ok(&args("2"));
    assert_files(
        &out,
        &[
            "eval.json",
            "eval.md",
            "summary.md",
            "summary.json",
            "fig5_ik_solution_rate.png",
            "fig5_velocity_tracking_reward.png",
        ],
    );
    for (m, arm) in [("plain", "joint_offset"), ("ik", "ik_residual")] {
        for seed in [1u64, 2] {
            let run = out.join(m).join(format!("seed{seed}"));
            assert_files(
                &run,
                &["config.toml", "checkpoint.json", "eval.json", "eval.md"],
            );
            let c = TrainConfig::load(&run.join("config.toml"), &[]).unwrap();
            assert_eq!(c.runner.seed, seed);
            assert_eq!(c.runner.dir, run);
            assert_eq!(
                serde_json::to_value(c.env.arm_action).unwrap(),
                serde_json::json!(arm)
            );
        }
    }
    // The summary is the mean ± std of the per-run reports.
    let summary = read_json(&out.join("summary.json"));
    let rows = summary.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[1]["method"], "ik");
    assert_eq!(rows[1]["seeds"], serde_json::json!([1, 2]));
    let lvte = |seed: u64| {
        let r = read_json(&out.join("ik").join(format!("seed{seed}")).join("eval.json"));
        r[0]["velocity"]["lvte_mean"].as_f64().unwrap()
    };
    let (a, b) = (lvte(1), lvte(2));
    let mean = rows[1]["lvte"]["mean"].as_f64().unwrap();
    let std = rows[1]["lvte"]["std"].as_f64().unwrap();
    assert!((mean - (a + b) / 2.0).abs() < 1e-12, "{mean} vs {a}, {b}");
    assert!(
        (std - (a - b).abs() / 2f64.sqrt()).abs() < 1e-12,
        "{std} vs {a}, {b}"
    );
    let md = std::fs::read_to_string(out.join("eval.md")).unwrap();
    assert!(
        md.contains("| ik | 1, 2 |") && md.contains("| ik (seed 2) |"),
        "{md}"
    );
    assert_eq!(first.matches("iterations × 4 envs").count(), 4, "{first}");
    // The same command again: nothing is retrained or re-evaluated, the table is the same.
    let eval_before = std::fs::read(out.join("eval.json")).unwrap();
    let second = pfg_cli(&args("2"));
    let stdout = String::from_utf8_lossy(&second.stdout);
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(second.status.success(), "{stderr}");
    assert_eq!(stdout.matches("trained already").count(), 4, "{stdout}");
    assert_eq!(
        stderr.matches("evaluation on file reused").count(),
        4,
        "{stderr}"
    );
    assert_eq!(std::fs::read(out.join("eval.json")).unwrap(), eval_before);
    // The folder copied elsewhere: its runs are found there too (their saved `runner.dir` names
    // the original folder), nothing is retrained, and the original is left as it was.
    let copy = root.join("copy");
    copy_tree(&out, &copy);
    let mut copied = args("2");
    *copied.last_mut().unwrap() = copy.display().to_string();
    let fourth = pfg_cli(&copied);
    let stdout = String::from_utf8_lossy(&fourth.stdout);
    assert!(
        fourth.status.success(),
        "{}",
        String::from_utf8_lossy(&fourth.stderr)
    );
    assert_eq!(stdout.matches("trained already").count(), 4, "{stdout}");
    assert_eq!(std::fs::read(out.join("eval.json")).unwrap(), eval_before);
    // One more iteration: every run resumes from its checkpoint and is evaluated anew.
    let third = pfg_ok(&args("3"));
    assert_eq!(third.matches("(resumed at 2)").count(), 4, "{third}");
    let r = read_json(&out.join("plain").join("seed1").join("eval.json"));
    assert_eq!(r[0]["iterations"], 3);
    // Bad method specs are errors naming them.
    for (bad, says) in [
        (format!("x: {}; nokey", cfg.display()), "nokey"),
        ("x:".to_string(), "no configuration file"),
        (format!("plain: {}", cfg.display()), "share"),
    ] {
        let mut a = args("2");
        a.push("--method".into());
        a.push(bad.clone());
        let o = pfg_cli(&a);
        assert!(!o.status.success(), "{bad}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(says), "{bad}: {e}");
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// Copies the folder `from` (files and subfolders) to `to`.
fn copy_tree(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

/// Mean and sample standard deviation over seeds, non-finite seeds counted apart.
#[test]
fn seed_stats_are_the_sample_mean_and_std_of_the_finite_seeds() {
    use pfg::workflow::SeedStat;
    let s = SeedStat::of(&[1.0, 2.0, 3.0]);
    assert_eq!((s.mean, s.std, s.non_finite), (2.0, 1.0, 0));
    let s = SeedStat::of(&[0.5, f64::INFINITY, 1.5]);
    assert_eq!((s.mean, s.non_finite), (1.0, 1));
    assert!((s.std - 0.5f64.sqrt()).abs() < 1e-15);
    let s = SeedStat::of(&[4.0]);
    assert_eq!((s.mean, s.std), (4.0, 0.0));
    let s = SeedStat::of(&[f64::INFINITY]);
    assert!(s.mean.is_nan() && s.non_finite == 1);
}

/// `pfg quickstart` on a tiny budget trains AAC+PFG and writes the run, its evaluation next to
/// the committed documented policy's on the same targets, a GIF, and says what to run next.
#[test]
fn cli_quickstart_tiny() {
    let dir = temp_dir("cli-quickstart").join("qs");
    let mut args = strings(&[
        "quickstart",
        "--iterations",
        "2",
        "--num-envs",
        "4",
        "--targets",
        "8",
        "--commands",
        "4",
        "--dir",
    ]);
    args.push(dir.display().to_string());
    let out = pfg_ok(&args);
    assert_files(
        &dir,
        &[
            "config.toml",
            "log.csv",
            "checkpoint.json",
            "eval.json",
            "eval.md",
            "workspace_map.png",
            "policy.gif",
        ],
    );
    assert!(out.contains("next:") && out.contains("policy.gif"), "{out}");
    assert!(out.contains("configs/unified_symmetric.toml"), "{out}");
    assert_eq!(
        std::fs::read_to_string(dir.join("log.csv"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    let report = read_json(&dir.join("eval.json"));
    assert_eq!(report[0]["iterations"], 2);
    assert_eq!(report[0]["pose"]["targets"], 8);
    assert_eq!(report[0]["velocity"]["commands"], 4);
    // The committed AAC+PFG policy (results/aac_pfg, read from the crate root) on the same set.
    let documented = Path::new(env!("CARGO_MANIFEST_DIR")).join("results/aac_pfg/checkpoint.json");
    if documented.exists() {
        assert_eq!(report.as_array().unwrap().len(), 2);
        assert_eq!(report[1]["iterations"], 2000);
        assert_eq!(report[1]["pose"]["targets"], 8);
        assert!(out.contains("AAC+PFG, 6.1 M samples"), "{out}");
    }
    let _ = std::fs::remove_dir_all(dir.parent().unwrap());
}

#[test]
fn learner_state_round_trips_and_a_bad_field_is_named() {
    let dir = temp_dir("learner-state");
    let ppo = learner(PpoConfig::default());
    let (_, state) = saved(&ppo, &dir, "a");
    // The derived state is what the checkpoint holds, key for key.
    let typed: pfg::rl::LearnerState = serde_json::from_value(state.clone()).unwrap();
    assert_eq!(serde_json::to_value(&typed).unwrap(), state);
    assert_eq!(typed.learning_rate, ppo.learning_rate());
    // A checkpoint that predates reward scaling (no return statistics) still loads.
    let mut old = state.clone();
    old.as_object_mut().unwrap().remove("return_normalizer");
    old.as_object_mut().unwrap().remove("discounted_return");
    let mut other = learner(PpoConfig::default());
    other.load_state(&dir.join("a.safetensors"), &old).unwrap();
    // A field of the wrong type is named.
    let mut bad = state.clone();
    bad["rng"] = serde_json::json!("not an rng");
    let err = other
        .load_state(&dir.join("a.safetensors"), &bad)
        .expect_err("a corrupted rng state must not load")
        .to_string();
    assert!(err.contains("'rng'"), "{err}");
    let mut missing = state;
    missing.as_object_mut().unwrap().remove("episode_acc");
    let err = other
        .load_state(&dir.join("a.safetensors"), &missing)
        .expect_err("a state without episode_acc must not load")
        .to_string();
    assert!(err.contains("episode_acc"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
