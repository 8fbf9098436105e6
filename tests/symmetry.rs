//! Left–right mirror symmetry in PPO (`[ppo.symmetry]`): the augmented update against the plain
//! update on an explicitly mirrored rollout, the mirror loss's pull toward an equivariant
//! actor, and the errors of a symmetry without maps.

use pfg::config::TrainConfig;
use pfg::math::NnReal;
use pfg::rl::envs::Pendulum;
use pfg::rl::{
    EnvSpec, LrSchedule, MirrorMaps, PolicyConfig, Ppo, PpoConfig, Rollout, Runner, RunnerConfig,
    SignedPermutation, SymmetryConfig,
};

fn spec() -> EnvSpec {
    EnvSpec {
        num_envs: 2,
        actor_obs: 3,
        critic_obs: 3,
        actions: 2,
        reward_streams: vec!["r".into()],
        max_episode_steps: 0,
    }
}

/// `(a, b, c) → (b, a, −c)` on both observations, `(x, y) → (−x, y)` on the actions.
fn maps() -> MirrorMaps {
    let obs = SignedPermutation::new(vec![1, 0, 2], vec![1.0, 1.0, -1.0]).unwrap();
    MirrorMaps {
        actor: obs.clone(),
        critic: obs,
        actions: SignedPermutation::new(vec![0, 1], vec![-1.0, 1.0]).unwrap(),
    }
}

fn cfg(symmetry: Option<SymmetryConfig>) -> PpoConfig {
    PpoConfig {
        learning_rate: 3e-3,
        schedule: LrSchedule::Fixed {},
        epochs: 1,
        minibatches: 1,
        steps_per_env: 4,
        normalize_observations: false,
        symmetry,
        ..PpoConfig::default()
    }
}

fn learner(c: PpoConfig) -> Ppo {
    let pol = PolicyConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        ..PolicyConfig::default()
    };
    Ppo::new(c, &pol, &spec(), 7).unwrap()
}

const B: usize = 8;

/// A hand-made rollout of `B` samples acted by the learner's current policy.
fn rollout(ppo: &Ppo) -> Rollout {
    let obs: Vec<NnReal> = (0..B * 3)
        .map(|i| ((i * 7) % 5) as NnReal * 0.3 - 0.6 + 0.01 * i as NnReal)
        .collect();
    let means = ppo.act_deterministic(&obs).unwrap();
    let std: Vec<NnReal> = ppo.policy().std().unwrap().to_vec1().unwrap();
    let actions: Vec<NnReal> = means
        .iter()
        .enumerate()
        .map(|(k, m)| m + std[k % 2] * (0.5 - ((k * 3) % 4) as NnReal * 0.3))
        .collect();
    let log_probs: Vec<NnReal> = (0..B)
        .map(|i| {
            (0..2)
                .map(|j| {
                    let z = (actions[2 * i + j] - means[2 * i + j]) / std[j];
                    -0.5 * z * z - std[j].ln() - 0.918_938_5
                })
                .sum()
        })
        .collect();
    let returns: Vec<NnReal> = (0..B).map(|i| (i as NnReal - 3.5) * 0.4).collect();
    Rollout {
        actor_obs: obs.clone(),
        critic_obs: obs,
        actions,
        log_probs,
        means,
        std,
        values: vec![0.1; B],
        advantages: returns.iter().map(|r| r - 0.1).collect(),
        returns,
        ..Rollout::default()
    }
}

/// The rollout followed by its mirror: observations, actions and the acting means mirrored,
/// log-probabilities, values, advantages and returns repeated (what augmentation trains on).
fn doubled(r: &Rollout, m: &MirrorMaps) -> Rollout {
    let twice = |v: &[NnReal], f: Option<&SignedPermutation>| -> Vec<NnReal> {
        let mut out = v.to_vec();
        match f {
            Some(p) => p.apply_rows(v, &mut out),
            None => out.extend_from_slice(v),
        }
        out
    };
    Rollout {
        actor_obs: twice(&r.actor_obs, Some(&m.actor)),
        critic_obs: twice(&r.critic_obs, Some(&m.critic)),
        actions: twice(&r.actions, Some(&m.actions)),
        means: twice(&r.means, Some(&m.actions)),
        log_probs: twice(&r.log_probs, None),
        values: twice(&r.values, None),
        advantages: twice(&r.advantages, None),
        returns: twice(&r.returns, None),
        std: r.std.clone(),
        ..Rollout::default()
    }
}

fn parameters(ppo: &Ppo) -> Vec<(String, Vec<f32>)> {
    let data = ppo.varmap().data().lock().unwrap();
    let mut v: Vec<(String, Vec<f32>)> = data
        .iter()
        .map(|(k, var)| {
            (
                k.clone(),
                var.as_tensor().flatten_all().unwrap().to_vec1().unwrap(),
            )
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// One minibatch of the augmented update is the plain update on the rollout with its mirror
/// appended by hand (the minibatch is the whole rollout, so the row order does not matter):
/// the same parameters after the step within float rounding.
#[test]
fn augmented_update_equals_the_plain_update_on_the_explicitly_mirrored_rollout() {
    // Through the fused losses (the default on the CPU) and through the tensor losses.
    for fused in [true, false] {
        augmented_update_case(fused);
    }
}

fn augmented_update_case(fused: bool) {
    let mut sym = learner(cfg(Some(SymmetryConfig::default())));
    sym.set_mirror_maps(maps()).unwrap();
    let mut plain = learner(cfg(None));
    sym.set_fused_losses(fused);
    plain.set_fused_losses(fused);
    let initial = parameters(&sym);
    assert_eq!(initial, parameters(&plain), "same initial weights");
    let r = rollout(&sym);
    let s_sym = sym.update(&r).unwrap();
    let s_plain = plain.update(&doubled(&r, &maps())).unwrap();
    assert_eq!(s_sym.skipped_non_finite + s_plain.skipped_non_finite, 0);
    assert!((s_sym.surrogate - s_plain.surrogate).abs() < 1e-6);
    assert!((s_sym.value - s_plain.value).abs() < 1e-5);
    let mut moved = 0.0f32;
    for (((name, a), (_, b)), (_, a0)) in parameters(&sym)
        .iter()
        .zip(parameters(&plain))
        .zip(&initial)
    {
        for ((x, y), x0) in a.iter().zip(&b).zip(a0) {
            assert!((x - y).abs() < 1e-5, "{name}: {x} vs {y}");
            moved = moved.max((x - x0).abs());
        }
    }
    assert!(moved > 1e-4, "the update moved the weights ({moved})");
    // And differs from the plain update on the rollout alone: the mirror half counts.
    let mut alone = learner(cfg(None));
    alone.set_fused_losses(fused);
    alone.update(&r).unwrap();
    let differs = parameters(&alone)
        .iter()
        .zip(parameters(&sym))
        .any(|((_, a), (_, b))| a.iter().zip(&b).any(|(x, y)| (x - y).abs() > 1e-5));
    assert!(differs);
    assert!(s_sym.mirror_loss > 0.0, "the mirror loss is reported");
}

/// With zero advantages and no entropy bonus the only gradient of the actor's mean is the
/// mirror loss's: repeated updates drive `μ(mirror o)` toward `mirror μ(o)`.
#[test]
fn the_mirror_loss_pulls_the_actor_toward_equivariance() {
    let c = PpoConfig {
        entropy_coef: 0.0,
        ..cfg(Some(SymmetryConfig {
            augmentation: false,
            mirror_loss_coef: 10.0,
        }))
    };
    let mut ppo = learner(c);
    ppo.set_mirror_maps(maps()).unwrap();
    let mut first = None;
    let mut last = 0.0;
    for _ in 0..60 {
        let mut r = rollout(&ppo);
        r.advantages = vec![0.0; B];
        let s = ppo.update(&r).unwrap();
        first.get_or_insert(s.mirror_loss);
        last = s.mirror_loss;
    }
    let first = first.unwrap();
    assert!(
        first > 1e-4,
        "the random actor is not equivariant ({first})"
    );
    assert!(last < 0.2 * first, "mirror loss {first} → {last}");
}

#[test]
fn symmetry_without_or_with_wrong_maps_is_refused_by_name() {
    let mut ppo = learner(cfg(Some(SymmetryConfig::default())));
    let r = rollout(&ppo);
    let e = ppo.update(&r).unwrap_err().to_string();
    assert!(
        e.contains("ppo.symmetry") && e.contains("no mirror maps"),
        "{e}"
    );
    let mut wrong = maps();
    wrong.actions = SignedPermutation::identity(3);
    let e = ppo.set_mirror_maps(wrong).unwrap_err().to_string();
    assert!(e.contains("mirror map of the action"), "{e}");
    let mut cycle = maps();
    cycle.actor = SignedPermutation::new(vec![1, 2, 0], vec![1.0; 3]).unwrap();
    let e = ppo.set_mirror_maps(cycle).unwrap_err().to_string();
    assert!(e.contains("does not give the vector back"), "{e}");

    // An env without mirror maps (the pendulum) cannot train with ppo.symmetry.
    let dir = std::env::temp_dir().join(format!("pfg-symmetry-{}", std::process::id()));
    let run = RunnerConfig {
        dir: dir.clone(),
        ..RunnerConfig::default()
    };
    let e = Runner::new(
        Pendulum::new(2),
        cfg(Some(SymmetryConfig::default())),
        PolicyConfig::default(),
        run,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("this environment has no mirror maps"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_symmetry_section_that_turns_nothing_on_is_a_config_error() {
    let text = "[ppo.symmetry]\naugmentation = false\n";
    let e = TrainConfig::from_toml_str(text, "test.toml", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("ppo.symmetry"), "{e}");
    let text = "[ppo.symmetry]\nmirror_loss_coef = -1.0\n";
    let e = TrainConfig::from_toml_str(text, "test.toml", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("ppo.symmetry.mirror_loss_coef"), "{e}");
    let text = "[ppo.symmetry]\naugmentaton = true\n";
    let e = TrainConfig::from_toml_str(text, "test.toml", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("augmentaton"), "{e}");
}

/// A log written before the `mirror_loss` column existed goes on, when its run resumes, with
/// the columns it started with: every row as wide as its header.
#[test]
fn a_log_without_the_mirror_loss_column_resumes_with_its_own_columns() {
    let dir = std::env::temp_dir().join(format!("pfg-symmetry-log-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = RunnerConfig {
        dir: dir.clone(),
        checkpoint_every: 2,
        progress: false,
        ..RunnerConfig::default()
    };
    let ppo = PpoConfig {
        steps_per_env: 8,
        ..PpoConfig::default()
    };
    let mut r = Runner::new(Pendulum::new(2), ppo, PolicyConfig::default(), run).unwrap();
    r.train(2).unwrap();
    drop(r);
    // The log as an older build wrote it: without the last column.
    let path = dir.join("log.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let old: Vec<String> = text
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect();
    assert!(text.lines().next().unwrap().ends_with(",mirror_loss"));
    std::fs::write(&path, old.join("\n") + "\n").unwrap();
    let mut r = Runner::resume(&dir, Pendulum::new(2)).unwrap();
    r.train(2).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let widths: Vec<usize> = text.lines().map(|l| l.split(',').count()).collect();
    assert_eq!(widths.len(), 5, "{text}");
    assert!(widths.iter().all(|w| *w == widths[0]), "{widths:?}\n{text}");
    assert!(!text.contains("mirror_loss"));
    let _ = std::fs::remove_dir_all(dir);
}
