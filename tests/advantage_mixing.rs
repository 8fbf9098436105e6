//! Advantage mixing: the mixing rule and its schedule, config validation, and a two-stream task
//! (two independent pendulums: action 0 and stream "legs" for the first, action 1 and stream
//! "arm" for the second) on which the mixed learner improves both streams.

use pfg::math::NnReal;
use pfg::rl::envs::Pendulum;
use pfg::rl::{
    AdvantageMixing, EnvSpec, Observations, PolicyConfig, Ppo, PpoConfig, Step, VecEnv, loss,
};

struct TwinPendulum {
    a: Pendulum,
    b: Pendulum,
    spec: EnvSpec,
}

impl TwinPendulum {
    fn new(n: usize) -> Self {
        TwinPendulum {
            a: Pendulum::new(n),
            b: Pendulum::new(n),
            spec: EnvSpec {
                num_envs: n,
                actor_obs: 6,
                critic_obs: 6,
                actions: 2,
                reward_streams: vec!["legs".into(), "arm".into()],
                max_episode_steps: 200,
            },
        }
    }
    fn join(a: &Observations, b: &Observations, n: usize) -> Observations {
        let mut o = Vec::with_capacity(n * 6);
        for i in 0..n {
            o.extend_from_slice(&a.actor[i * 3..i * 3 + 3]);
            o.extend_from_slice(&b.actor[i * 3..i * 3 + 3]);
        }
        Observations {
            critic: o.clone(),
            actor: o,
        }
    }
}

impl VecEnv for TwinPendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, seed: u64) -> pfg::Result<Observations> {
        let (a, b) = (self.a.reset(seed)?, self.b.reset(seed + 1)?);
        Ok(Self::join(&a, &b, self.spec.num_envs))
    }
    fn step(&mut self, actions: &[NnReal]) -> pfg::Result<Step> {
        let n = self.spec.num_envs;
        let ua: Vec<NnReal> = (0..n).map(|i| actions[2 * i]).collect();
        let ub: Vec<NnReal> = (0..n).map(|i| actions[2 * i + 1]).collect();
        let (sa, sb) = (self.a.step(&ua)?, self.b.step(&ub)?);
        let rewards = (0..n)
            .flat_map(|i| [sa.rewards[i], sb.rewards[i]])
            .collect();
        let mut terms = Vec::new();
        for (name, s) in [("legs", &sa), ("arm", &sb)] {
            if let Some((_, v)) = s.episode_terms.first() {
                terms.push((name.to_string(), *v));
            }
        }
        // Both pendulums share the 200-step clock, so they end together.
        let finals = sa
            .final_critic_obs
            .iter()
            .zip(&sb.final_critic_obs)
            .map(|((i, a), (_, b))| (*i, a.iter().chain(b).copied().collect()))
            .collect();
        Ok(Step {
            obs: Self::join(&sa.obs, &sb.obs, n),
            rewards,
            terminated: sa.terminated,
            truncated: sa.truncated,
            final_critic_obs: finals,
            episode_terms: terms,
            diverged: sa.diverged,
            invalid_actions: sa.invalid_actions,
        })
    }
}

#[test]
fn mixing_rule_and_schedule() {
    let dev = candle_core::Device::Cpu;
    let a = candle_core::Tensor::new(&[1.0f32, -2.0], &dev).unwrap();
    let b = candle_core::Tensor::new(&[0.5f32, 4.0], &dev).unwrap();
    let (l, r) = loss::mix_advantages(&a, &b, 0.5).unwrap();
    assert_eq!(l.to_vec1::<f32>().unwrap(), vec![1.25, 0.0]);
    assert_eq!(r.to_vec1::<f32>().unwrap(), vec![1.0, 3.0]);
    let m = AdvantageMixing::default();
    assert_eq!(
        (m.beta(0), m.beta(1500), m.beta(3000), m.beta(9000)),
        (0.0, 0.5, 1.0, 1.0)
    );
}

#[test]
fn invalid_mixing_configs_are_errors() {
    let env = TwinPendulum::new(2);
    let pol = PolicyConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        ..PolicyConfig::default()
    };
    for bad in [
        AdvantageMixing {
            leg_actions: 2,
            ..Default::default()
        },
        AdvantageMixing {
            leg_actions: 1,
            arm_stream: 0,
            ..Default::default()
        },
        AdvantageMixing {
            leg_actions: 1,
            arm_stream: 5,
            ..Default::default()
        },
    ] {
        let cfg = PpoConfig {
            advantage_mixing: Some(bad),
            ..PpoConfig::default()
        };
        assert!(Ppo::new(cfg, &pol, env.spec(), 0).is_err());
    }
}

#[test]
fn mixed_learner_improves_both_streams() {
    let mut env = TwinPendulum::new(16);
    let cfg = PpoConfig {
        gamma: 0.9,
        entropy_coef: 0.0,
        epochs: 10,
        minibatches: 8,
        steps_per_env: 200,
        advantage_mixing: Some(AdvantageMixing {
            leg_actions: 1,
            leg_stream: 0,
            arm_stream: 1,
            ramp_iterations: 10,
        }),
        ..PpoConfig::default()
    };
    let pol = PolicyConfig {
        actor_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        ..PolicyConfig::default()
    };
    let mut ppo = Ppo::new(cfg, &pol, env.spec(), 3).unwrap();
    let mut obs = env.reset(3).unwrap();
    let mut first = None;
    let mut last = vec![0.0; 2];
    for _ in 0..60 {
        let r = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs).unwrap();
        ppo.update(&r).unwrap();
        if r.episodes > 0 {
            first.get_or_insert(r.episode_returns.clone());
            last = r.episode_returns.clone();
        }
    }
    let first = first.unwrap();
    println!("returns (legs, arm): first {first:?}, last {last:?}");
    for s in 0..2 {
        assert!(
            last[s] > first[s] + 300.0,
            "stream {s}: {} -> {}",
            first[s],
            last[s]
        );
    }
}

/// `ppo.entropy_coef_per_action`: a bonus on one dim only raises that dim's std and leaves the
/// other's to the returns; a length other than the action count is an error naming the field.
#[test]
fn per_action_entropy_bonus_acts_on_its_own_dim() {
    let pol = PolicyConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        ..PolicyConfig::default()
    };
    let env = TwinPendulum::new(8);
    let bad = PpoConfig {
        entropy_coef_per_action: vec![0.01],
        ..PpoConfig::default()
    };
    let e = Ppo::new(bad, &pol, env.spec(), 0)
        .err()
        .expect("length")
        .to_string();
    assert!(
        e.contains("entropy_coef_per_action") && e.contains("2 actions"),
        "{e}"
    );

    let stds = |coefs: Vec<f64>| -> Vec<f32> {
        let mut env = TwinPendulum::new(8);
        let cfg = PpoConfig {
            entropy_coef_per_action: coefs,
            steps_per_env: 32,
            ..PpoConfig::default()
        };
        let mut ppo = Ppo::new(cfg, &pol, env.spec(), 5).unwrap();
        let mut obs = env.reset(5).unwrap();
        for _ in 0..6 {
            let r = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs).unwrap();
            ppo.update(&r).unwrap();
        }
        ppo.policy().std().unwrap().to_vec1().unwrap()
    };
    let none = stds(vec![0.0, 0.0]);
    let second = stds(vec![0.0, 1.0]);
    // The same seed: dim 0's std moves only through the (slightly different) trajectories,
    // dim 1's is pushed up by the bonus.
    assert!(second[1] > none[1] + 0.05, "{none:?} vs {second:?}");
    assert!(
        (second[0] - none[0]).abs() < second[1] - none[1],
        "{none:?} vs {second:?}"
    );
}
