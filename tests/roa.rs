//! Regularized online adaptation: the regularisation ramp, the history buffer, training on the
//! pendulum (the history encoder learns to predict the privileged latent), deployment through the
//! history, determinism, and exact resume.

use pfg::rl::envs::Pendulum;
use pfg::rl::{
    HistoryBuffer, PolicyConfig, Ppo, PpoConfig, RoaConfig, Runner, RunnerConfig, VecEnv,
};

#[test]
fn regularisation_ramps_linearly_between_its_iterations() {
    let c = RoaConfig::default();
    assert_eq!(
        (
            c.reg_coef(0),
            c.reg_coef(3000),
            c.reg_coef(10000),
            c.reg_coef(50000)
        ),
        (0.0, 0.0, 0.1, 0.1)
    );
    assert!((c.reg_coef(6500) - 0.05).abs() < 1e-12);
    assert!(
        RoaConfig {
            latent_dim: 0,
            ..c.clone()
        }
        .validate()
        .is_err()
    );
    assert!(
        RoaConfig {
            reg_end: 10,
            reg_start: 20,
            ..c
        }
        .validate()
        .is_err()
    );
}

#[test]
fn history_buffer_keeps_the_last_observations_oldest_first() {
    let mut h = HistoryBuffer::new(2, 3, 1);
    for t in 1..=4 {
        h.push(&[t as f32, 10.0 * t as f32]).unwrap();
    }
    assert_eq!(h.flat(), &[2.0, 3.0, 4.0, 20.0, 30.0, 40.0]);
    h.clear_env(0);
    assert_eq!(h.flat(), &[0.0, 0.0, 0.0, 20.0, 30.0, 40.0]);
    assert!(h.push(&[1.0]).is_err());
}

fn cfg() -> (PpoConfig, PolicyConfig) {
    (
        PpoConfig {
            gamma: 0.9,
            entropy_coef: 0.0,
            steps_per_env: 64,
            epochs: 4,
            minibatches: 4,
            roa: Some(RoaConfig {
                latent_dim: 4,
                history_len: 4,
                privileged_hidden: vec![16],
                history_hidden: vec![32],
                reg_start: 0,
                reg_end: 5,
                reg_max: 0.1,
                adaptation_every: 1,
            }),
            ..PpoConfig::default()
        },
        PolicyConfig {
            actor_hidden: vec![32],
            critic_hidden: vec![32],
            ..PolicyConfig::default()
        },
    )
}

fn train(seed: u64, iterations: usize) -> (Vec<(f64, f64)>, Vec<f32>) {
    let (c, p) = cfg();
    let mut env = Pendulum::new(8);
    let mut ppo = Ppo::new(c, &p, env.spec(), seed).unwrap();
    let mut obs = env.reset(seed).unwrap();
    let mut log = Vec::new();
    for _ in 0..iterations {
        let r = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs).unwrap();
        let s = ppo.update(&r).unwrap();
        log.push((s.adaptation_loss, s.roa_regularization));
    }
    assert!(ppo.act_deterministic(&obs.actor).is_err());
    let hist = ppo.history().unwrap().flat().to_vec();
    (log, ppo.act_with_history(&obs.actor, &hist).unwrap())
}

#[test]
fn history_encoder_learns_the_privileged_latent() {
    let (log, actions) = train(2, 25);
    let first = log[0].0;
    let last = log.iter().rev().take(3).map(|l| l.0).sum::<f64>() / 3.0;
    println!(
        "adaptation loss: first {first:.4}, last {last:.4}; regularisation at the end {:.5}",
        log.last().unwrap().1
    );
    assert!(last < 0.5 * first, "{first} -> {last}");
    assert!(log.iter().skip(1).any(|l| l.1 > 0.0));
    assert_eq!(actions.len(), 8);
    assert!(actions.iter().all(|a| a.is_finite()));
    assert_eq!(train(2, 3), train(2, 3));
}

#[test]
fn roa_runs_resume_exactly() {
    let base = std::env::temp_dir().join(format!("pfg-roa-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let run = |d: &str| RunnerConfig {
        dir: base.join(d),
        checkpoint_every: 0,
        seed: 4,
        progress: false,
    };
    let (c, p) = cfg();
    let mut a = Runner::new(Pendulum::new(4), c.clone(), p.clone(), run("a")).unwrap();
    a.train(6).unwrap();
    let mut b = Runner::new(Pendulum::new(4), c, p, run("b")).unwrap();
    b.train(3).unwrap();
    drop(b);
    let mut r = Runner::resume(&base.join("b"), Pendulum::new(4)).unwrap();
    r.train(3).unwrap();
    assert_eq!(a.history(), r.history());
    assert_eq!(a.ppo().history(), r.ppo().history());
    let _ = std::fs::remove_dir_all(&base);
}
