//! `[env.rewards.blend]`: the blended terms' weights follow the smoothstep schedule of the
//! iterations done (each towards its own `to_by_term` scale where it has one), are what the
//! episode sums pay, are logged as `reward_blend`; a blended `linear_velocity` leaves the
//! logged velocity-tracking reward unweighted; a blend of an unknown term is refused when the
//! env is built.

mod common;

use common::quiet_task_cfg;
use pfg::rl::VecEnv;
use pfg::task::{LocoManip, RewardBlend};

fn weight(env: &LocoManip, name: &str) -> f64 {
    env.reward_terms()
        .iter()
        .find(|t| t.name == name)
        .unwrap()
        .weight
}

#[test]
fn blended_weights_follow_the_schedule_and_are_logged() {
    let mut cfg = quiet_task_cfg();
    cfg.rewards.weights.insert("kinematics".into(), 0.16);
    cfg.rewards.blend = RewardBlend {
        enabled: true,
        terms: vec!["pose_tracking".into(), "kinematics".into()],
        from: 0.0,
        to: 1.0,
        start_iteration: 10,
        end_iteration: 30,
        ..RewardBlend::default()
    };
    let plain = LocoManip::new(quiet_task_cfg(), 2).unwrap();
    let w_pose = weight(&plain, "pose_tracking");
    let mut env = LocoManip::new(cfg, 2).unwrap();
    // Before any progress is reported: the schedule's start.
    assert_eq!(weight(&env, "pose_tracking"), 0.0);
    assert_eq!(weight(&env, "kinematics"), 0.0);
    assert_eq!(
        weight(&env, "linear_velocity"),
        weight(&plain, "linear_velocity"),
        "terms not listed keep their weights"
    );
    for (it, scale) in [(0, 0.0), (10, 0.0), (20, 0.5), (30, 1.0), (99, 1.0)] {
        env.set_training_progress(it);
        assert!(
            (weight(&env, "pose_tracking") - w_pose * scale).abs() < 1e-12,
            "{it}"
        );
        assert!(
            (weight(&env, "kinematics") - 0.16 * scale).abs() < 1e-12,
            "{it}"
        );
    }
    // The log carries the scale once episodes end.
    env.set_training_progress(20);
    env.reset(3).unwrap();
    let actions = vec![0.0; 2 * env.spec().actions];
    let mut logged = None;
    for _ in 0..2000 {
        let s = env.step(&actions).unwrap();
        if let Some((_, v)) = s.episode_terms.iter().find(|(n, _)| n == "reward_blend") {
            logged = Some(*v);
            break;
        }
    }
    assert_eq!(logged, Some(0.5));
}

#[test]
fn a_blend_of_an_unknown_term_is_refused_when_the_env_is_built() {
    let mut cfg = quiet_task_cfg();
    cfg.rewards.blend = RewardBlend {
        enabled: true,
        terms: vec!["pose".into()],
        ..RewardBlend::default()
    };
    let e = LocoManip::new(cfg, 1).err().unwrap().to_string();
    assert!(
        e.contains("env.rewards.blend.terms") && e.contains("'pose' is not a reward term"),
        "{e}"
    );
}

/// The first ended episode's logged terms.
fn first_episode_terms(env: &mut LocoManip, progress_at: usize) -> Vec<(String, f32)> {
    let actions = vec![0.0; 2 * env.spec().actions];
    for step in 0..4000 {
        if step == progress_at {
            // Mid-episode: the blend's weights change under the running sums.
            env.set_training_progress(10);
        }
        let s = env.step(&actions).unwrap();
        if !s.episode_terms.is_empty() {
            return s.episode_terms;
        }
    }
    panic!("no episode ended in 4000 steps");
}

#[test]
fn a_blended_linear_velocity_term_keeps_the_velocity_log_unweighted() {
    let mut cfg = quiet_task_cfg();
    cfg.rewards.blend = RewardBlend {
        enabled: true,
        terms: vec!["pose_tracking".into(), "linear_velocity".into()],
        from: 1.0,
        to: 2.0,
        to_by_term: [("linear_velocity".to_string(), 0.5)].into(),
        start_iteration: 0,
        end_iteration: 10,
    };
    let mut plain = LocoManip::new(quiet_task_cfg(), 2).unwrap();
    let (w_lin, w_pose) = (
        weight(&plain, "linear_velocity"),
        weight(&plain, "pose_tracking"),
    );
    let mut env = LocoManip::new(cfg, 2).unwrap();
    env.set_training_progress(5);
    plain.set_training_progress(5);
    // Each term towards its own scale over the one window: h(1/2) = 1/2.
    assert!((weight(&env, "pose_tracking") - 1.5 * w_pose).abs() < 1e-12);
    assert!((weight(&env, "linear_velocity") - 0.75 * w_lin).abs() < 1e-12);
    env.reset(3).unwrap();
    plain.reset(3).unwrap();
    let blended = first_episode_terms(&mut env, 50);
    let unblended = first_episode_terms(&mut plain, 50);
    assert!((weight(&env, "linear_velocity") - 0.5 * w_lin).abs() < 1e-12);
    let get = |terms: &[(String, f32)], name: &str| {
        terms.iter().find(|(n, _)| n == name).unwrap().1 as f64
    };
    let (v, v0) = (
        get(&blended, "velocity_tracking_reward"),
        get(&unblended, "velocity_tracking_reward"),
    );
    assert!(
        v > 0.0 && (v - v0).abs() < 1e-6 * v0.max(1.0),
        "{v} vs {v0}"
    );
    // The paid sum is of the scaled weights: 0.75 then 0.5 of the unblended one's.
    let (l, l0) = (
        get(&blended, "linear_velocity"),
        get(&unblended, "linear_velocity"),
    );
    assert!(l < 0.76 * l0 && l > 0.49 * l0, "{l} vs {l0}");
}
