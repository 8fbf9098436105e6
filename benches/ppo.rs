//! One PPO train step at the issue's reference size: minibatch 4096, actor 77→[512,256,128]→18,
//! critic 256→[512,256,128]→1, forward + backward of the PPO loss, global-norm clipping and an
//! AdamW step (`cargo bench --bench ppo`).

use criterion::{Criterion, criterion_group, criterion_main};
use pfg::rl::{EnvSpec, MlpKernels, PolicyConfig, Ppo, PpoConfig, Rollout};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn step(c: &mut Criterion) {
    let spec = EnvSpec {
        num_envs: 4096,
        actor_obs: 77,
        critic_obs: 256,
        actions: 18,
        reward_streams: vec!["r".into()],
        max_episode_steps: 0,
    };
    let cfg = PpoConfig {
        epochs: 1,
        minibatches: 1,
        ..PpoConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut v = |n: usize| {
        (0..n)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect::<Vec<f32>>()
    };
    let b = 4096;
    let r = Rollout {
        actor_obs: v(b * 77),
        critic_obs: v(b * 256),
        actions: v(b * 18),
        log_probs: v(b).iter().map(|x| x - 20.0).collect(),
        means: v(b * 18),
        std: vec![1.0; 18],
        values: v(b),
        advantages: v(b),
        returns: v(b),
        group_log_probs: vec![],
        history: vec![],
        episode_returns: vec![0.0],
        episode_terms: vec![],
        ..Default::default()
    };
    // The default faer kernels and candle's own ops (the reference), in one run.
    for (name, kernels) in [
        ("ppo_train_step_4096", MlpKernels::Candle),
        ("ppo_train_step_4096_faer_kernels", MlpKernels::Faer),
    ] {
        let policy = PolicyConfig {
            kernels,
            ..PolicyConfig::default()
        };
        let mut ppo = Ppo::new(cfg.clone(), &policy, &spec, 0).unwrap();
        c.bench_function(name, |bch| bch.iter(|| ppo.update(&r).unwrap()));
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().without_plots().sample_size(10);
    targets = step
}
criterion_main!(benches);
