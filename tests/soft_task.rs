//! The library's extensions on the training path: the `soft_feasibility` reward term (plain and
//! potential-based), the `soft_lean` observation item and the IK-prior arm actions.

use pfg::kinematics::{ArmFeasibility, se3};
use pfg::math::{Pose, Real};
use pfg::rl::VecEnv;
use pfg::task::observations::layout_dim;
use pfg::task::planner::proj_frame;
use pfg::task::rewards::soft_feasibility_value;
use pfg::task::{
    ACTOR_ITEMS, ArmAction, CRITIC_ITEMS, LocoManip, LocoManipConfig, SoftReward, Stream,
};

mod common;

use common::quiet_task_cfg as quiet_cfg;

fn actions(k: usize, n: usize) -> Vec<f32> {
    (0..n * 18)
        .map(|i| (((k * 31 + i * 7) % 13) as f32 - 6.0) * 0.05)
        .collect()
}

/// Step rewards of `steps` seeded steps and `F_soft` of every env before each step.
fn run(cfg: &LocoManipConfig, n: usize, steps: usize) -> (Vec<f32>, Vec<Vec<Real>>) {
    let mut env = LocoManip::new(cfg.clone(), n).unwrap();
    env.reset(3).unwrap();
    let mut rewards = Vec::new();
    let mut soft = Vec::new();
    for k in 0..steps {
        soft.push(
            (0..n)
                .map(|i| env.soft_feasibility(i).map(|s| s.0).unwrap_or(Real::NAN))
                .collect(),
        );
        let step = env.step(&actions(k, n)).unwrap();
        // The comparisons below pair a step's reward with F_soft after it, which a reset would
        // replace by the next episode's.
        assert!(step.terminated.iter().chain(&step.truncated).all(|d| !d));
        rewards.extend(step.rewards);
    }
    soft.push(
        (0..n)
            .map(|i| env.soft_feasibility(i).map(|s| s.0).unwrap_or(Real::NAN))
            .collect(),
    );
    (rewards, soft)
}

#[test]
fn soft_term_is_weighted_logged_and_pays_what_its_form_says() {
    let n = 3;
    let base = quiet_cfg();
    assert_eq!(base.soft_feasibility.reward, SoftReward::Off);
    let plain = {
        let mut c = base.clone();
        c.soft_feasibility.reward = SoftReward::Plain;
        c
    };
    let env = LocoManip::new(plain.clone(), n).unwrap();
    let term = env
        .reward_terms()
        .iter()
        .find(|t| t.name == "soft_feasibility")
        .expect("the term is registered when its reward is on");
    assert_eq!((term.weight, term.stream), (0.3, Stream::Arm));
    assert!(
        LocoManip::new(base.clone(), n)
            .unwrap()
            .reward_terms()
            .iter()
            .all(|t| t.name != "soft_feasibility")
    );
    // The term does not act on the dynamics, so the same seed gives the same trajectory; the
    // step rewards then differ by exactly w · r_soft.
    let (r0, _) = run(&base, n, 120);
    let (r1, soft) = run(&plain, n, 120);
    let mut potential = plain.clone();
    potential.soft_feasibility.reward = SoftReward::Potential;
    let (r2, soft2) = run(&potential, n, 120);
    assert_eq!(soft, soft2);
    let mut informative = 0;
    for k in 0..120 {
        for i in 0..n {
            let (prev, next) = (soft[k][i], soft[k + 1][i]);
            assert!(next > 0.0 && next <= 1.0, "F_soft {next}");
            let d1 = (r1[k * n + i] - r0[k * n + i]) as Real;
            assert!(
                (d1 - 0.3 * next).abs() < 1e-5,
                "plain: {d1} vs {}",
                0.3 * next
            );
            let d2 = (r2[k * n + i] - r0[k * n + i]) as Real;
            let want = 0.3 * soft_feasibility_value(SoftReward::Potential, 0.99, prev, next, false);
            assert!((d2 - want).abs() < 1e-5, "potential: {d2} vs {want}");
            informative += (next < 0.999) as usize;
        }
    }
    assert!(informative > 10, "F_soft was ~1 on almost every step");
    // Termination: Φ(s′) = 0.
    assert_eq!(
        soft_feasibility_value(SoftReward::Potential, 0.9, 0.5, 0.8, true),
        -0.5
    );
    assert!(
        (soft_feasibility_value(SoftReward::Potential, 0.9, 0.5, 0.8, false) - 0.22).abs() < 1e-12
    );
    assert_eq!(
        soft_feasibility_value(SoftReward::Off, 0.9, 0.5, 0.8, false),
        0.0
    );
}

/// Env `i`'s soft minimiser `q*` as its checkpoint holds it.
fn q_soft(env: &LocoManip, i: usize) -> Vec<Real> {
    env.save_state().unwrap()["tasks"][i]["q_soft"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect()
}

/// One step of the two envs from reaching-out references: the lean item at the end of the
/// observation group `group` (after its `base` Table I entries) is each env's lean, and the
/// lean is recomputed from the same trunk pose and target.
fn check_lean_items(
    env: &mut LocoManip,
    group: impl Fn(&pfg::rl::Observations) -> &Vec<f32>,
    base: usize,
) {
    env.reset(1).unwrap();
    reach_out(env);
    let warm: Vec<Vec<Real>> = (0..2).map(|i| q_soft(env, i)).collect();
    let s = env.step(&actions(0, 2)).unwrap();
    for (i, warm) in warm.iter().enumerate() {
        let (_, lean) = env.soft_feasibility(i).unwrap();
        let row = &group(&s.obs)[i * (base + 6)..(i + 1) * (base + 6)];
        for k in 0..6 {
            assert_eq!(row[base + k], lean[k] as f32);
        }
        check_lean_is_recomputed(env, i, warm);
    }
}

/// Checks env `i`'s `(F_soft, lean)` against [`pfg::diffsim::SoftFeasibility::evaluate_with_lean`]
/// rerun on its current trunk pose and reference from the warm start `warm` (what the env
/// started its minimiser from), and the lean against central differences of `F_soft` over
/// body-frame trunk perturbations `T · exp(h e_k)` (each re-minimised from `q*`).
fn check_lean_is_recomputed(env: &LocoManip, i: usize, warm: &[Real]) {
    let (f, lean) = env.soft_feasibility(i).unwrap();
    assert!(
        f < 0.999,
        "env {i}: F_soft {f}, the reference is within reach"
    );
    let sf = env.soft_model().unwrap();
    let trunk = env.sim().readout(i).trunk_pose;
    let (target, _) = env.ee_target(i);
    let mut q = warm.to_vec();
    let p = sf.evaluate_with_lean(&[trunk], &[target], &mut q).unwrap()[0];
    assert!(
        (p.value - f).abs() < 1e-12,
        "env {i}: F_soft {f} vs {}",
        p.value
    );
    for (k, (got, want)) in lean.iter().zip(p.trunk_gradient.iter()).enumerate() {
        assert!(
            (got - want).abs() < 1e-12,
            "env {i} lean {k}: {got} vs recomputed {want}"
        );
    }
    let h = 1e-5;
    for k in 0..6 {
        let value = |sign: Real| {
            let mut d = pfg::math::Twist::zeros();
            d[k] = sign * h;
            let mut q_star = q.clone();
            sf.evaluate_with_lean(&[trunk * se3::exp(&d)], &[target], &mut q_star)
                .unwrap()[0]
                .value
        };
        let fd = (value(1.0) - value(-1.0)) / (2.0 * h);
        assert!(
            (fd - lean[k]).abs() < 1e-6 * (1.0 + fd.abs()),
            "env {i} lean {k}: {} vs central difference {fd}",
            lean[k]
        );
    }
}

/// Moves every env's reference within 0.1 s to a pose out of the arm's reach (in {Proj}), so
/// that `F_soft` is well below 1 and its lean far from 0, and steps 0.1 s there.
fn reach_out(env: &mut LocoManip) {
    let n = env.spec().num_envs;
    for i in 0..n {
        let end = Pose::translation(0.95 + 0.1 * i as Real, 0.1, 0.55);
        env.set_ee_goal(i, end, 0.1, 1e9);
    }
    for k in 0..5 {
        env.step(&actions(k, n)).unwrap();
    }
}

#[test]
fn lean_item_is_appended_to_the_layouts_it_is_asked_for() {
    let (actor, critic) = (layout_dim(&ACTOR_ITEMS), layout_dim(&CRITIC_ITEMS));
    let mut cfg = quiet_cfg();
    cfg.soft_feasibility.critic_lean = true;
    let mut env = LocoManip::new(cfg.clone(), 2).unwrap();
    assert_eq!(env.spec().critic_obs, critic + 6);
    assert_eq!(env.spec().actor_obs, actor);
    assert_eq!(
        env.critic_layout().last().map(|i| (i.name, i.dim)),
        Some(("soft_lean", 6))
    );
    check_lean_items(&mut env, |o| &o.critic, critic);
    // In the actor's observation the item is the same exact value, after Table I's items.
    cfg.soft_feasibility.actor_lean = true;
    let mut env = LocoManip::new(cfg, 2).unwrap();
    assert_eq!(env.spec().actor_obs, actor + 6);
    assert_eq!(env.actor_layout().last().map(|i| i.name), Some("soft_lean"));
    check_lean_items(&mut env, |o| &o.actor, actor);
}

/// Largest weighted pose error `‖T_target ⊖ T_ee‖` over the last second of a 4 s run in which
/// env 0 follows a 2 s trajectory to `end` (in {Proj}) with zero actions.
fn follow(arm_action: ArmAction, end: &Pose) -> Real {
    let mut cfg = quiet_cfg();
    cfg.arm_action = arm_action;
    let mut env = LocoManip::new(cfg, 1).unwrap();
    env.reset(0).unwrap();
    for _ in 0..25 {
        env.step(&[0.0; 18]).unwrap();
    }
    env.set_ee_goal(0, *end, 2.0, 1e9);
    let mut worst: Real = 0.0;
    for k in 0..200 {
        env.step(&[0.0; 18]).unwrap();
        if k >= 150 {
            let r = env.sim().readout(0);
            let target = proj_frame(&r.trunk_pose) * end;
            worst = worst.max(se3::ominus(&target, &r.ee_pose).norm());
        }
    }
    worst
}

#[test]
fn ik_prior_with_zero_actions_follows_a_reachable_trajectory() {
    // A target the arm reaches from the standing trunk: FK of the home pose moved on the
    // shoulder and elbow, placed in {Proj} of the nominal stance.
    let fs = ArmFeasibility::aliengo_z1();
    let env = LocoManip::new(quiet_cfg(), 1).unwrap();
    let trunk = env.sim().nominal_state().trunk_pose;
    let arm = env.sim().robot().arm_joint_indices();
    let q0: Vec<Real> = arm.iter().map(|&j| env.q_nominal()[j]).collect();
    let q: Vec<Real> = q0
        .iter()
        .zip([0.6, 0.5, -0.4, 0.3, -0.3, 0.5])
        .map(|(a, d)| a + d)
        .collect();
    let end = proj_frame(&trunk).inverse() * trunk * fs.mount() * fs.chain().forward(&q).unwrap();
    let prior = follow(ArmAction::IkResidual, &end);
    let offset = follow(ArmAction::JointOffset, &end);
    // FS tolerance: ½‖e‖² ≤ 10⁻³, i.e. ‖e‖ ≤ 0.045.
    assert!(
        prior <= (2e-3f64).sqrt(),
        "IK prior ends {prior} from the target"
    );
    assert!(
        offset > 0.3,
        "zero joint offsets should stay home, ended {offset} away"
    );
}

#[test]
fn soft_options_are_checked() {
    let mut cfg = quiet_cfg();
    cfg.soft_feasibility.gamma = 1.5;
    let e = LocoManip::new(cfg, 1).err().unwrap().to_string();
    assert!(
        e.contains("env.soft_feasibility") && e.contains("gamma"),
        "{e}"
    );
    let mut cfg = quiet_cfg();
    cfg.soft_feasibility.reward = SoftReward::Potential;
    cfg.rewards.only_positive = true;
    let e = LocoManip::new(cfg, 1).err().unwrap().to_string();
    assert!(
        e.contains("only_positive") && e.contains("potential"),
        "{e}"
    );
    let cfg: Result<LocoManipConfig, _> =
        toml::from_str("[soft_feasibility]\nreward = \"sometimes\"\n");
    assert!(cfg.is_err());
}

#[test]
fn shipped_soft_config_turns_the_extensions_on() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/aac_pfg_soft.toml");
    let c = pfg::config::TrainConfig::load(&p, &[]).unwrap();
    assert_eq!(c.env.arm_action, ArmAction::IkResidual);
    assert_eq!(c.env.soft_feasibility.reward, SoftReward::Plain);
    assert!(c.env.soft_feasibility.critic_lean && !c.env.soft_feasibility.actor_lean);
    let paper = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/aac_pfg.toml");
    let d = pfg::config::TrainConfig::load(&paper, &[]).unwrap();
    assert_eq!(d.env.arm_action, ArmAction::JointOffset);
    assert_eq!(d.env.soft_feasibility.reward, SoftReward::Off);
}

#[test]
fn a_checkpoint_without_minimisers_resumes_with_the_ik_prior() {
    // A state saved with the soft options off (or before they existed) has no q*; restoring it
    // into an env with the IK prior computes them before the first step.
    let mut paper = LocoManip::new(quiet_cfg(), 2).unwrap();
    paper.reset(4).unwrap();
    reach_out(&mut paper);
    let mut state = paper.save_state().unwrap();
    for t in state["tasks"].as_array_mut().unwrap() {
        let t = t.as_object_mut().unwrap();
        t.remove("q_soft");
        t.remove("soft_value");
        t.remove("soft_lean");
    }
    let mut cfg = quiet_cfg();
    cfg.arm_action = ArmAction::IkResidual;
    cfg.soft_feasibility.critic_lean = true;
    let mut env = LocoManip::new(cfg, 2).unwrap();
    env.reset(9).unwrap();
    env.load_state(&state).unwrap();
    // The minimisers were started from the measured arm joints of the restored state.
    let arm = env.sim().robot().arm_joint_indices();
    for i in 0..2 {
        let measured: Vec<Real> = arm.iter().map(|&j| env.sim().readout(i).q[j]).collect();
        check_lean_is_recomputed(&env, i, &measured);
    }
    env.step(&actions(1, 2)).unwrap();
}
