//! The PPO learner (`cargo bench --bench ppo`):
//! - `ppo_train_step_4096*`: one train step at the PPO issue's reference size: minibatch 4096,
//!   actor 77→[512,256,128]→18, critic 256→[512,256,128]→1, forward + backward of the PPO loss,
//!   global-norm clipping and an AdamW step;
//! - `ppo_update_aac_pfg*`: one whole update of `configs/aac_pfg.toml`'s learner: 128 envs × 24
//!   steps = 3072 samples, 5 epochs × 4 minibatches of 768, actor 77→[256,128,64]→18, critic
//!   230→[256,128,64]→1.
//!
//! Each for faer's kernels (the default) and candle's (the reference), and with the actor's
//! and the critic's losses differentiated at once (the default) or summed into one backward
//! pass (`*_summed_backward`), and with the minibatch losses as the two fused ops of
//! `rl::fused_loss` (the default) or as `rl::loss`'s tensor ops (`*_tensor_losses`, the update
//! before 2026-12-21), in one run. candle's own elementwise thread pool is off
//! (`pfg::threads::use_one_candle_thread`) unless `CANDLE_NUM_THREADS` is set, and glibc keeps
//! freed memory mapped (`pfg::memory::keep_freed_memory`) unless `PFG_MALLOC_DEFAULTS` is set.

use criterion::{Criterion, criterion_group, criterion_main};
use pfg::rl::{EnvSpec, MlpKernels, PolicyConfig, Ppo, PpoConfig, Rollout};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A rollout of `b` random samples for the given observation sizes.
fn rollout(b: usize, actor_obs: usize, critic_obs: usize) -> Rollout {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut v = |n: usize| {
        (0..n)
            .map(|_| rng.random_range(-1.0f32..1.0))
            .collect::<Vec<f32>>()
    };
    Rollout {
        actor_obs: v(b * actor_obs),
        critic_obs: v(b * critic_obs),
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
    }
}

fn spec(num_envs: usize, actor_obs: usize, critic_obs: usize) -> EnvSpec {
    EnvSpec {
        num_envs,
        actor_obs,
        critic_obs,
        actions: 18,
        reward_streams: vec!["r".into()],
        max_episode_steps: 0,
    }
}

/// candle's elementwise pool off unless `CANDLE_NUM_THREADS` is set, and freed memory kept
/// mapped unless `PFG_MALLOC_DEFAULTS` is set, as in `pfg train` (`CANDLE_NUM_THREADS=2` or
/// `PFG_MALLOC_DEFAULTS=1 cargo bench --bench ppo` measures the update without them).
fn process_settings() {
    // SAFETY: criterion runs the targets one after another on the main thread; nothing else in
    // this process reads or writes the environment meanwhile, and rayon's workers (from an
    // earlier target) are parked, not allocating.
    unsafe { pfg::use_cpu_process_settings() }
}

fn step(c: &mut Criterion) {
    process_settings();
    let cfg = PpoConfig {
        epochs: 1,
        minibatches: 1,
        ..PpoConfig::default()
    };
    let r = rollout(4096, 77, 256);
    for (name, kernels, separate, fused) in [
        ("ppo_train_step_4096", MlpKernels::Faer, true, true),
        (
            "ppo_train_step_4096_tensor_losses",
            MlpKernels::Faer,
            true,
            false,
        ),
        (
            "ppo_train_step_4096_summed_backward",
            MlpKernels::Faer,
            false,
            true,
        ),
        (
            "ppo_train_step_4096_candle_kernels",
            MlpKernels::Candle,
            true,
            false,
        ),
    ] {
        let policy = PolicyConfig {
            kernels,
            ..PolicyConfig::default()
        };
        let mut ppo = Ppo::new(cfg.clone(), &policy, &spec(4096, 77, 256), 0).unwrap();
        ppo.set_separate_backward(separate);
        ppo.set_fused_losses(fused);
        c.bench_function(name, |bch| bch.iter(|| ppo.update(&r).unwrap()));
    }
}

fn update(c: &mut Criterion) {
    process_settings();
    // configs/aac_pfg.toml: the default PPO options, networks [256, 128, 64].
    let r = rollout(128 * 24, 77, 230);
    for (name, kernels, separate, fused) in [
        ("ppo_update_aac_pfg", MlpKernels::Faer, true, true),
        (
            "ppo_update_aac_pfg_tensor_losses",
            MlpKernels::Faer,
            true,
            false,
        ),
        (
            "ppo_update_aac_pfg_summed_backward",
            MlpKernels::Faer,
            false,
            true,
        ),
        (
            "ppo_update_aac_pfg_candle_kernels",
            MlpKernels::Candle,
            true,
            false,
        ),
    ] {
        let policy = PolicyConfig {
            actor_hidden: vec![256, 128, 64],
            critic_hidden: vec![256, 128, 64],
            kernels,
            ..PolicyConfig::default()
        };
        let mut ppo = Ppo::new(PpoConfig::default(), &policy, &spec(128, 77, 230), 0).unwrap();
        ppo.set_separate_backward(separate);
        ppo.set_fused_losses(fused);
        c.bench_function(name, |bch| bch.iter(|| ppo.update(&r).unwrap()));
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().without_plots().sample_size(10);
    targets = step, update
}
criterion_main!(benches);
