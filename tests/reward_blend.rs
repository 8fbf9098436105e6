//! `[env.rewards.blend]`: the blended terms' weights follow the smoothstep schedule of the
//! iterations done, are what the episode sums pay, are logged as `reward_blend`, and a blend
//! of an unknown term is refused when the env is built.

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
