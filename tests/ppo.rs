//! PPO end to end on the vectorised pendulum: reproducibility for a seed, the std clamp, the
//! pendulum's dynamics against gymnasium's equations, and config errors.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use pfg::rl::envs::{Pendulum, angle_normalize};
use pfg::rl::{ActorCritic, PolicyConfig, Ppo, PpoConfig, VecEnv};

fn small() -> (PpoConfig, PolicyConfig) {
    (
        PpoConfig {
            steps_per_env: 32,
            epochs: 2,
            minibatches: 2,
            ..PpoConfig::default()
        },
        PolicyConfig {
            actor_hidden: vec![16],
            critic_hidden: vec![16],
            ..PolicyConfig::default()
        },
    )
}

fn run(seed: u64) -> (Vec<String>, Vec<f32>) {
    let (cfg, pol) = small();
    let mut env = Pendulum::new(4);
    let mut ppo = Ppo::new(cfg, &pol, env.spec(), seed).unwrap();
    let mut obs = env.reset(seed).unwrap();
    let mut log = Vec::new();
    for _ in 0..3 {
        let r = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs).unwrap();
        let s = ppo.update(&r).unwrap();
        log.push(format!(
            "{:?} {:?}",
            r.advantages.iter().take(5).collect::<Vec<_>>(),
            s
        ));
    }
    (log, ppo.act_deterministic(&obs.actor).unwrap())
}

#[test]
fn same_seed_same_training_different_seed_different_training() {
    let a = run(7);
    let b = run(7);
    assert_eq!(a, b);
    let c = run(8);
    assert_ne!(a.1, c.1);
}

#[test]
fn action_std_stays_within_its_bounds() {
    let varmap = VarMap::new();
    let cfg = PolicyConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        init_std: 1.0,
        min_std: 0.05,
        max_std: 5.0,
        ..PolicyConfig::default()
    };
    let ac = ActorCritic::new(
        &cfg,
        3,
        3,
        2,
        1,
        VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu),
    )
    .unwrap();
    let log_std = varmap
        .data()
        .lock()
        .unwrap()
        .get("log_std")
        .unwrap()
        .clone();
    for (v, want) in [(100.0f32, 5.0f32), (-100.0, 0.05), (0.0, 1.0)] {
        log_std
            .set(&Tensor::new(&[v, v], &Device::Cpu).unwrap())
            .unwrap();
        let s: Vec<f32> = ac.std().unwrap().to_vec1().unwrap();
        assert!(s.iter().all(|x| (x - want).abs() < 1e-6), "{s:?}");
    }
    assert!(
        PolicyConfig {
            min_std: 0.0,
            ..cfg.clone()
        }
        .validate()
        .is_err()
    );
    assert!(
        PolicyConfig {
            min_std: 2.0,
            ..cfg.clone()
        }
        .validate()
        .is_err()
    );
}

#[test]
fn per_action_initial_std_is_what_the_optimiser_starts_from() {
    let build = |per_action: Vec<f32>, actions: usize| {
        let varmap = VarMap::new();
        let cfg = PolicyConfig {
            actor_hidden: vec![8],
            critic_hidden: vec![8],
            init_std_per_action: per_action,
            ..PolicyConfig::default()
        };
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        ActorCritic::new(&cfg, 3, 3, actions, 1, vb).map(|ac| (ac, varmap))
    };
    let (ac, varmap) = build(vec![1.0, 0.3, 0.5], 3).unwrap();
    let s: Vec<f32> = ac.std().unwrap().to_vec1().unwrap();
    for (got, want) in s.iter().zip([1.0f32, 0.3, 0.5]) {
        assert!((got - want).abs() < 1e-6, "{s:?}");
    }
    // The trainable variable itself holds the values (not a copy).
    let var: Vec<f32> = varmap.data().lock().unwrap()["log_std"]
        .as_tensor()
        .to_vec1()
        .unwrap();
    assert!((var[1] - 0.3f32.ln()).abs() < 1e-6, "{var:?}");
    // Wrong length and out-of-bounds values are errors naming the field.
    let e = build(vec![1.0, 0.3], 3)
        .err()
        .expect("length mismatch")
        .to_string();
    assert!(
        e.contains("init_std_per_action") && e.contains("3 actions"),
        "{e}"
    );
    let e = build(vec![1.0, 0.01, 1.0], 3)
        .err()
        .expect("below min_std")
        .to_string();
    assert!(e.contains("init_std_per_action"), "{e}");
}

#[test]
fn pendulum_follows_gymnasium_equations() {
    let mut env = Pendulum::new(1);
    env.reset(0).unwrap();
    env.set_state(0, 0.3, -0.5);
    let s = env.step(&[3.0]).unwrap(); // clipped to 2
    let (th, thdot) = (0.3f64, -0.5f64);
    let want_r = -(th * th + 0.1 * thdot * thdot + 0.001 * 4.0);
    let new_thdot = thdot + (15.0 * th.sin() + 3.0 * 2.0) * 0.05;
    assert!((s.rewards[0] as f64 - want_r).abs() < 1e-6);
    let (t1, d1) = env.state(0);
    assert!((d1 - new_thdot).abs() < 1e-12 && (t1 - (th + new_thdot * 0.05)).abs() < 1e-12);
    assert_eq!(
        s.obs.actor,
        vec![t1.cos() as f32, t1.sin() as f32, d1 as f32]
    );
    assert!((angle_normalize(3.0 * std::f64::consts::PI) + std::f64::consts::PI).abs() < 1e-12);
    // 200-step episodes are truncated (never terminated) and report their pre-reset observation.
    let mut truncated_at = None;
    for t in 1..=200 {
        let s = env.step(&[0.0]).unwrap();
        if s.truncated[0] {
            truncated_at = Some(t);
            assert!(!s.terminated[0] && s.final_critic_obs.len() == 1);
        }
    }
    assert_eq!(truncated_at, Some(199)); // 1 step above + 199 = 200
    assert!(env.step(&[f32::NAN]).is_err());
    assert!(env.step(&[0.0, 0.0]).is_err());
}

#[test]
fn invalid_ppo_config_is_an_error() {
    let env = Pendulum::new(2);
    let (cfg, pol) = small();
    assert!(
        Ppo::new(
            PpoConfig {
                epochs: 0,
                ..cfg.clone()
            },
            &pol,
            env.spec(),
            0
        )
        .is_err()
    );
    let e = toml_like_unknown_field();
    assert!(e.contains("learning_rat"), "{e}");
}

#[test]
fn compute_device_parses_and_names_a_missing_cuda_build() {
    use pfg::config::TrainConfig;
    use pfg::rl::ComputeDevice;
    let c = TrainConfig::from_toml_str("[ppo]\ndevice = \"cpu\"\n", "d.toml", &[]).unwrap();
    assert_eq!(c.ppo.device, ComputeDevice::Cpu);
    let c = TrainConfig::from_toml_str("[ppo]\ndevice = { cuda = 1 }\n", "d.toml", &[]).unwrap();
    assert_eq!(c.ppo.device, ComputeDevice::Cuda(1));
    let e = TrainConfig::from_toml_str("[ppo]\ndevice = \"gpu\"\n", "d.toml", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("gpu"), "{e}");
    // An explicit CPU device builds a learner; CUDA in a CPU-only build is a named error.
    let (cfg, pol) = small();
    let env = Pendulum::new(4);
    let explicit = PpoConfig {
        device: ComputeDevice::Cpu,
        ..cfg.clone()
    };
    assert!(Ppo::new(explicit, &pol, env.spec(), 0).is_ok());
    if !cfg!(feature = "cuda") {
        let e = Ppo::new(
            PpoConfig {
                device: ComputeDevice::Cuda(0),
                ..cfg
            },
            &pol,
            env.spec(),
            0,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.contains("ppo.device") && e.contains("--features cuda"),
            "{e}"
        );
    }
}

/// Unknown config fields are rejected by name (serde `deny_unknown_fields`).
fn toml_like_unknown_field() -> String {
    serde_json::from_str::<PpoConfig>(r#"{"learning_rat": 0.1}"#)
        .unwrap_err()
        .to_string()
}

mod resume {
    use super::*;
    use pfg::rl::{Runner, RunnerConfig};
    use std::path::PathBuf;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pfg-test-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn runner(d: PathBuf) -> Runner<Pendulum> {
        runner_with(d, false)
    }

    fn runner_with(d: PathBuf, reward_scaling: bool) -> Runner<Pendulum> {
        let (mut cfg, pol) = small();
        cfg.steps_per_env = 50;
        cfg.reward_scaling = reward_scaling;
        Runner::new(
            Pendulum::new(4),
            cfg,
            pol,
            RunnerConfig {
                dir: d,
                checkpoint_every: 0,
                seed: 5,
                progress: false,
            },
        )
        .unwrap()
    }

    #[test]
    fn resume_reproduces_the_uninterrupted_run_exactly() {
        let (da, db) = (dir("a"), dir("b"));
        let mut a = runner(da.clone());
        a.train(8).unwrap();
        let mut b = runner(db.clone());
        b.train(4).unwrap();
        drop(b);
        let mut c = Runner::resume(&db, Pendulum::new(4)).unwrap();
        c.train(4).unwrap();
        assert_eq!(a.history(), c.history());
        assert!(a.history().iter().any(|r| r.mean_return[0].is_some()));
        let probe = [1.0f32, 0.0, 0.5, 0.0, 1.0, -2.0];
        assert_eq!(
            a.ppo().act_deterministic(&probe).unwrap(),
            c.ppo().act_deterministic(&probe).unwrap()
        );
        // Per-term sums (the pendulum has one term) agree with the stream return the learner
        // accumulated from the rewards.
        for rec in a.history().iter().filter(|r| r.mean_return[0].is_some()) {
            let term = rec
                .episode_terms
                .iter()
                .find(|(n, _)| n == "reward")
                .unwrap()
                .1;
            assert!(
                (term - rec.mean_return[0].unwrap()).abs() < 1e-3 * (1.0 + term.abs()),
                "{term} vs {:?}",
                rec.mean_return
            );
        }
        // TensorBoard scalars mirror the log.
        let ev = std::fs::read_dir(&da)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.to_string_lossy().contains("tfevents"))
            .unwrap();
        let tb: Vec<(i64, f32)> = pfg::rl::tensorboard::read_scalars(&ev)
            .unwrap()
            .into_iter()
            .filter(|(_, t, _)| t == "return/reward")
            .map(|(s, _, v)| (s, v))
            .collect();
        let logged: Vec<(i64, f32)> = a
            .history()
            .iter()
            .filter_map(|r| r.mean_return[0].map(|v| (r.iteration as i64, v as f32)))
            .collect();
        assert_eq!(tb, logged);
        // The CSV log continues across the resume: header + 8 rows.
        let csv = std::fs::read_to_string(db.join("log.csv")).unwrap();
        assert_eq!(csv.lines().count(), 9, "{csv}");
        let _ = std::fs::remove_dir_all(&da);
        let _ = std::fs::remove_dir_all(&db);
    }

    /// A run folder copied elsewhere and resumed there continues in the copy: its log and
    /// checkpoints grow, the original's stay as they were, and the continued run is the
    /// uninterrupted one.
    #[test]
    fn a_copied_run_folder_resumes_into_the_copy() {
        let (da, db, dc) = (dir("copy-a"), dir("copy-b"), dir("copy-c"));
        let mut a = runner(da.clone());
        a.train(6).unwrap();
        let mut b = runner(db.clone());
        b.train(3).unwrap();
        drop(b);
        std::fs::create_dir_all(&dc).unwrap();
        for e in std::fs::read_dir(&db).unwrap() {
            let p = e.unwrap().path();
            std::fs::copy(&p, dc.join(p.file_name().unwrap())).unwrap();
        }
        let listing = |d: &PathBuf| {
            let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(d)
                .unwrap()
                .map(|e| {
                    let p = e.unwrap().path();
                    let name = p.file_name().unwrap().to_string_lossy().into_owned();
                    (name, std::fs::read(&p).unwrap())
                })
                .collect();
            v.sort();
            v
        };
        let original = listing(&db);
        let mut c = Runner::resume(&dc, Pendulum::new(4)).unwrap();
        c.train(3).unwrap();
        assert_eq!(listing(&db), original, "the original folder was written to");
        assert_eq!(a.history(), c.history());
        let csv = std::fs::read_to_string(dc.join("log.csv")).unwrap();
        assert_eq!(csv.lines().count(), 7, "{csv}");
        let meta = std::fs::read_to_string(dc.join("checkpoint.json")).unwrap();
        let meta: serde_json::Value = serde_json::from_str(&meta).unwrap();
        assert_eq!(
            meta["iteration"], 6,
            "the copy's checkpoint is the continued run's"
        );
        for d in [&da, &db, &dc] {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    /// Reward scaling: the return statistics and per-env discounted returns are checkpoint
    /// state, so a resumed run matches the uninterrupted one exactly; the episode returns in
    /// the log stay raw (Pendulum's are in the hundreds) while the value targets are scaled.
    #[test]
    fn reward_scaling_resumes_exactly_and_logs_raw_returns() {
        let scaled = |d: PathBuf| runner_with(d, true);
        let (da, db) = (dir("scaled-a"), dir("scaled-b"));
        let mut a = scaled(da.clone());
        a.train(8).unwrap();
        let mut b = scaled(db.clone());
        b.train(4).unwrap();
        drop(b);
        let mut c = Runner::resume(&db, Pendulum::new(4)).unwrap();
        c.train(4).unwrap();
        assert_eq!(a.history(), c.history());
        let raw: Vec<f64> = a
            .history()
            .iter()
            .filter_map(|r| r.mean_return[0])
            .collect();
        assert!(
            !raw.is_empty() && raw.iter().all(|r| *r < -100.0),
            "{raw:?}"
        );
        let _ = std::fs::remove_dir_all(&da);
        let _ = std::fs::remove_dir_all(&db);
    }

    /// With scaling the stored rewards are `r / std(R)`: Pendulum's rewards (−16…0 per step,
    /// discounted returns of order −100) become order one, and every value target shrinks
    /// by the same factor per step.
    #[test]
    fn reward_scaling_divides_by_the_return_std() {
        let collect = |scaling: bool| {
            let (mut cfg, pol) = small();
            cfg.steps_per_env = 100;
            cfg.reward_scaling = scaling;
            let mut env = Pendulum::new(8);
            let mut ppo = Ppo::new(cfg, &pol, env.spec(), 3).unwrap();
            let mut obs = env.reset(3).unwrap();
            pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs).unwrap()
        };
        let (plain, scaled) = (collect(false), collect(true));
        let max = |v: &[f32]| v.iter().fold(0f32, |m, x| m.max(x.abs()));
        assert!(max(&plain.returns) > 20.0, "{}", max(&plain.returns));
        assert!(max(&scaled.returns) < 20.0, "{}", max(&scaled.returns));
        // The same seed acts the same (scaling touches no action), so the raw episode returns agree.
        assert_eq!(plain.actions, scaled.actions);
    }

    #[test]
    fn missing_or_corrupt_checkpoints_are_clear_errors() {
        let d = dir("missing");
        let e = Runner::resume(&d, Pendulum::new(4)).err().unwrap();
        assert!(e.to_string().contains("checkpoint.json"), "{e}");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("checkpoint.json"), "{not json").unwrap();
        let e = Runner::resume(&d, Pendulum::new(4)).err().unwrap();
        assert!(e.to_string().contains("checkpoint.json"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    /// A checkpoint written for 4 envs, loaded into a learner for 6: the error names the
    /// mismatched field instead of a panic in the next rollout; Adam refuses extra moments.
    #[test]
    fn a_checkpoint_of_another_size_is_a_named_error() {
        let (cfg, pol) = small();
        let d = dir("sizes");
        std::fs::create_dir_all(&d).unwrap();
        let tensors = d.join("state.safetensors");
        let four = Ppo::new(cfg.clone(), &pol, Pendulum::new(4).spec(), 1).unwrap();
        let state = four.save_state(&tensors).unwrap();
        let mut six = Ppo::new(cfg.clone(), &pol, Pendulum::new(6).spec(), 1).unwrap();
        let e = six.load_state(&tensors, &state).unwrap_err().to_string();
        assert!(
            e.contains("episode_acc") && e.contains("has 4 values where this learner has 6"),
            "{e}"
        );
        // Evaluation and deployment load the learner for any number of envs.
        six.load_learner(&tensors, &state).unwrap();
        assert_eq!(six.normalizers().0, four.normalizers().0);
        // The same size loads.
        let mut again = Ppo::new(cfg, &pol, Pendulum::new(4).spec(), 2).unwrap();
        again.load_state(&tensors, &state).unwrap();
        // A normaliser of another width.
        let mut bad = state.clone();
        bad["actor_normalizer"]["mean"] = serde_json::json!([0.0, 0.0]);
        bad["actor_normalizer"]["m2"] = serde_json::json!([0.0, 0.0]);
        let e = again.load_state(&tensors, &bad).unwrap_err().to_string();
        assert!(
            e.contains("actor_normalizer") && e.contains("has 2 values"),
            "{e}"
        );
        bad["actor_normalizer"]["m2"] = serde_json::json!([0.0]);
        let e = again.load_state(&tensors, &bad).unwrap_err().to_string();
        assert!(e.contains("inconsistent normaliser"), "{e}");
        let _ = std::fs::remove_dir_all(&d);

        let vm = VarMap::new();
        let lin = candle_nn::linear(2, 3, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))
            .unwrap();
        let _ = lin;
        let vars = vm.all_vars();
        let mut adam = pfg::rl::optim::Adam::new(vars.clone(), 1e-3, 0.0).unwrap();
        let z = |v: &candle_core::Var| v.as_tensor().zeros_like().unwrap();
        let mut m: Vec<Tensor> = vars.iter().map(z).collect();
        m.push(Tensor::zeros(7, DType::F32, &Device::Cpu).unwrap());
        let v: Vec<Tensor> = vars.iter().map(z).collect();
        let e = adam.set_moments(m, v).unwrap_err().to_string();
        assert!(
            e.contains("3 first and 2 second moments for 2 parameters"),
            "{e}"
        );
    }
}

/// A deployed policy handles a bad observation row as training does: replaced by the
/// normaliser's mean (the actions of that row are those of the mean observation), counted,
/// and the other rows untouched.
#[test]
fn deployed_policy_replaces_bad_observation_rows_like_training() {
    use pfg::rl::DeployedPolicy;
    let (cfg, pol) = small();
    let mut env = Pendulum::new(4);
    let mut ppo = Ppo::new(cfg, &pol, env.spec(), 2).unwrap();
    let mut obs = env.reset(2).unwrap();
    // One rollout and update so the normaliser's mean is not zero.
    let r = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs).unwrap();
    ppo.update(&r).unwrap();
    let mean: Vec<f32> = ppo
        .normalizers()
        .0
        .mean()
        .iter()
        .map(|m| *m as f32)
        .collect();
    assert!(mean.iter().any(|m| *m != 0.0));
    let good = [0.5f32, -0.3, 1.2];
    let mut policy = DeployedPolicy::new(&ppo, 3, 3);
    let mut rows = Vec::new();
    rows.extend_from_slice(&good);
    rows.extend_from_slice(&[f32::NAN, 0.0, 0.0]);
    rows.extend_from_slice(&[0.0, 1e9, 0.0]);
    let a = policy.act(&rows).unwrap();
    assert!(a.iter().all(|v| v.is_finite()), "{a:?}");
    assert_eq!(policy.replaced_rows(), 2);
    let reference = ppo
        .act_deterministic(&[good.as_slice(), &mean, &mean].concat())
        .unwrap();
    assert_eq!(a, reference);
    // Wrong sizes stay errors naming the shape.
    assert!(policy.act(&[0.0; 4]).is_err());
}

/// Every parameter of `ppo` as bits, by name.
fn parameter_bits(ppo: &Ppo) -> Vec<(String, Vec<u32>)> {
    let data = ppo.varmap().data().lock().unwrap();
    let mut v: Vec<(String, Vec<u32>)> = data
        .iter()
        .map(|(k, var)| {
            let x: Vec<f32> = var.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            (k.clone(), x.iter().map(|f| f.to_bits()).collect())
        })
        .collect();
    v.sort();
    v
}

/// Three rollouts and updates of a seed-3 learner on `env`, with the separate or the summed
/// backward: the parameters' bits and the logged statistics.
fn train_with_backward<E: VecEnv>(
    mut env: E,
    cfg: &PpoConfig,
    pol: &PolicyConfig,
    separate: bool,
) -> (Vec<(String, Vec<u32>)>, Vec<String>) {
    let mut ppo = Ppo::new(cfg.clone(), pol, env.spec(), 3).unwrap();
    ppo.set_separate_backward(separate);
    let mut obs = env.reset(3).unwrap();
    let mut stats = Vec::new();
    for _ in 0..3 {
        let r = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs).unwrap();
        stats.push(format!("{:?}", ppo.update(&r).unwrap()));
    }
    (parameter_bits(&ppo), stats)
}

/// The update differentiates the actor's and the critic's losses separately, on two rayon tasks
/// at once; the summed loss in one backward pass is the reference. On a 2-thread pool, after
/// three rollouts and updates, every parameter and every logged statistic is bit for bit the
/// same: on the pendulum (one value head), and on the loco-manipulation task with two reward
/// streams, advantage mixing and per-action entropy coefficients.
#[test]
fn separate_actor_and_critic_backward_gives_the_summed_loss_gradients() {
    use pfg::rl::AdvantageMixing;
    use pfg::task::{LocoManip, LocoManipConfig};
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let (cfg, pol) = small();
    let check = |name: &str,
                 a: (Vec<(String, Vec<u32>)>, Vec<String>),
                 b: (Vec<(String, Vec<u32>)>, Vec<String>)| {
        assert!(a.0.len() >= 5, "{name}");
        assert_eq!(a.0.len(), b.0.len(), "{name}: parameter count");
        assert_eq!(a.1, b.1, "{name}: statistics");
        for ((var, x), (var_b, y)) in a.0.iter().zip(&b.0) {
            assert_eq!(var, var_b, "{name}");
            assert!(x == y, "{name}: {var} differs");
        }
    };
    pool.install(|| {
        check(
            "pendulum",
            train_with_backward(Pendulum::new(4), &cfg, &pol, true),
            train_with_backward(Pendulum::new(4), &cfg, &pol, false),
        );
        let mixed = PpoConfig {
            steps_per_env: 8,
            advantage_mixing: Some(AdvantageMixing {
                ramp_iterations: 2,
                ..AdvantageMixing::default()
            }),
            entropy_coef_per_action: [vec![0.01; 12], vec![0.0; 6]].concat(),
            ..cfg.clone()
        };
        let mut task = LocoManipConfig::default();
        task.rewards.split_streams = true;
        let env = || LocoManip::new(task.clone(), 2).unwrap();
        check(
            "loco_manip, mixed",
            train_with_backward(env(), &mixed, &pol, true),
            train_with_backward(env(), &mixed, &pol, false),
        );
        // The soft-feasibility configuration at its network sizes (one stream).
        let file = pfg::config::TrainConfig::load(
            std::path::Path::new("configs/aac_pfg_soft_legent.toml"),
            &["ppo.steps_per_env=8".into()],
        )
        .unwrap();
        let env = || LocoManip::new(file.env.clone(), 16).unwrap();
        check(
            "aac_pfg_soft_legent",
            train_with_backward(env(), &file.ppo, &file.policy, true),
            train_with_backward(env(), &file.ppo, &file.policy, false),
        );
    });
}

#[test]
fn std_ceiling_falls_linearly_over_its_window() {
    use pfg::rl::StdCeiling;
    let c = StdCeiling {
        actions: vec![0],
        from: 1.0,
        to: 0.3,
        start_iteration: 10,
        end_iteration: 20,
        ..StdCeiling::default()
    };
    for (t, want) in [
        (0, 1.0f32),
        (10, 1.0),
        (15, 0.65),
        (19, 0.37),
        (20, 0.3),
        (500, 0.3),
    ] {
        assert!((c.at(t) - want).abs() < 1e-6, "c({t}) = {}", c.at(t));
    }
    // start = end: a step.
    let step = StdCeiling {
        start_iteration: 5,
        end_iteration: 5,
        ..c
    };
    assert_eq!((step.at(5), step.at(6)), (1.0, 0.3));
}

#[test]
fn std_ceiling_caps_only_its_dims_and_stops_their_gradient() {
    let varmap = VarMap::new();
    let cfg = PolicyConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        init_std: 0.8,
        std_ceiling: pfg::rl::StdCeiling {
            actions: vec![2],
            from: 1.0,
            to: 0.3,
            start_iteration: 0,
            end_iteration: 4,
            ..pfg::rl::StdCeiling::default()
        },
        ..PolicyConfig::default()
    };
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let ac = ActorCritic::new(&cfg, 3, 3, 3, 1, vb).unwrap();
    for (t, want) in [
        (0u64, [0.8f32, 0.8, 0.8]),
        (2, [0.8, 0.8, 0.65]),
        (4, [0.8, 0.8, 0.3]),
    ] {
        let s: Vec<f32> = ac.std_at(t).unwrap().to_vec1().unwrap();
        for (g, w) in s.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "t = {t}: {s:?}");
        }
    }
    // d Σ std / d log_std = std below the ceiling, 0 on it.
    let log_std = varmap.data().lock().unwrap()["log_std"].clone();
    let grads = ac.std_at(4).unwrap().sum_all().unwrap().backward().unwrap();
    let g: Vec<f32> = grads.get(log_std.as_tensor()).unwrap().to_vec1().unwrap();
    assert!(
        (g[0] - 0.8).abs() < 1e-6 && (g[1] - 0.8).abs() < 1e-6 && g[2] == 0.0,
        "{g:?}"
    );
    // Bad settings are errors naming the field.
    let vb = VarBuilder::from_varmap(&VarMap::new(), DType::F32, &Device::Cpu);
    let mut bad = cfg.clone();
    bad.std_ceiling.actions = vec![3];
    let e = ActorCritic::new(&bad, 3, 3, 3, 1, vb)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("std_ceiling.actions") && e.contains("3 actions"),
        "{e}"
    );
    let mut bad = cfg.clone();
    bad.std_ceiling.to = 0.01;
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("std_ceiling") && e.contains("0.01"), "{e}");
    let mut bad = cfg;
    bad.std_ceiling.start_iteration = 9;
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("start_iteration = 9"), "{e}");
}

#[test]
fn std_ceiling_moves_each_listed_dim_between_its_own_values() {
    let cfg = PolicyConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        init_std: 0.8,
        std_ceiling: pfg::rl::StdCeiling {
            actions: vec![0, 2],
            from: 1.0,
            from_per_action: vec![1.0, 0.6],
            to: 0.3,
            to_per_action: vec![0.5, 0.2],
            start_iteration: 0,
            end_iteration: 4,
        },
        ..PolicyConfig::default()
    };
    let vb = VarBuilder::from_varmap(&VarMap::new(), DType::F32, &Device::Cpu);
    let ac = ActorCritic::new(&cfg, 3, 3, 3, 1, vb).unwrap();
    // Dim 2 starts under its own ceiling 0.6; halfway the ceilings are 0.75 and 0.4; at the
    // end 0.5 and 0.2; dim 1 is not listed.
    for (t, want) in [
        (0u64, [0.8f32, 0.8, 0.6]),
        (2, [0.75, 0.8, 0.4]),
        (4, [0.5, 0.8, 0.2]),
    ] {
        let s: Vec<f32> = ac.std_at(t).unwrap().to_vec1().unwrap();
        for (g, w) in s.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "t = {t}: {s:?}");
        }
    }
    let mut bad = cfg.clone();
    bad.std_ceiling.to_per_action = vec![0.5];
    let e = bad.validate().unwrap_err().to_string();
    assert!(
        e.contains("policy.std_ceiling.to_per_action") && e.contains("1 values for 2"),
        "{e}"
    );
    let mut bad = cfg.clone();
    bad.std_ceiling.from_per_action = vec![1.0, 0.6, 0.6];
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("policy.std_ceiling.from_per_action"), "{e}");
    let mut bad = cfg;
    bad.std_ceiling.to_per_action = vec![0.5, 0.001];
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("std_ceiling") && e.contains("0.001"), "{e}");
}

#[test]
fn rollouts_act_under_the_std_ceiling_of_their_iteration() {
    let (cfg, mut pol) = small();
    pol.std_ceiling = pfg::rl::StdCeiling {
        actions: vec![0],
        from: 0.9,
        to: 0.2,
        start_iteration: 0,
        end_iteration: 2,
        ..pfg::rl::StdCeiling::default()
    };
    let mut env = Pendulum::new(4);
    let mut ppo = Ppo::new(cfg, &pol, env.spec(), 3).unwrap();
    let mut obs = env.reset(3).unwrap();
    for want in [0.9f32, 0.55, 0.2, 0.2] {
        let r = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs).unwrap();
        let learned: f32 = ppo.policy().std().unwrap().to_vec1::<f32>().unwrap()[0];
        assert!(
            (r.std[0] - want.min(learned)).abs() < 1e-6,
            "acted with {} under the ceiling {want} (learned {learned})",
            r.std[0]
        );
        ppo.update(&r).unwrap();
    }
}
