//! ONNX export round trip: a run trained on the pendulum (plain and ROA), loaded back as `pfg
//! export` would, written as ONNX and run with tract on recorded observations, matches
//! `DeployedPolicy::act` within 1e-5, history resets and normaliser clipping included.

use pfg::rl::envs::Pendulum;
use pfg::rl::onnx::{self, NormalizerPrecision, OnnxOptions};
use pfg::rl::{
    DeployedPolicy, PolicyConfig, Ppo, PpoConfig, RoaConfig, Runner, RunnerConfig, VecEnv, load_run,
};
use std::path::{Path, PathBuf};
use tract_onnx::prelude::*;

const N: usize = 4;
const D: usize = 3;
const STEPS: usize = 40;
/// The step before which env 1's episode "ends" (its history is cleared).
const RESET_AT: usize = 15;

fn configs(roa: bool) -> (PpoConfig, PolicyConfig) {
    (
        PpoConfig {
            steps_per_env: 32,
            epochs: 2,
            minibatches: 2,
            roa: roa.then(|| RoaConfig {
                latent_dim: 4,
                history_len: 3,
                privileged_hidden: vec![8],
                history_hidden: vec![16, 8],
                reg_start: 0,
                reg_end: 5,
                reg_max: 0.1,
                adaptation_every: 1,
            }),
            ..PpoConfig::default()
        },
        PolicyConfig {
            actor_hidden: vec![32, 16],
            critic_hidden: vec![16],
            ..PolicyConfig::default()
        },
    )
}

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pfg-onnx-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Trains two updates, checkpoints, and loads the learner back (as `pfg export` does).
fn trained(roa: bool, d: &Path) -> Ppo {
    let (c, p) = configs(roa);
    let steps_per_env = c.steps_per_env;
    let run = RunnerConfig {
        dir: d.join("run"),
        checkpoint_every: 0,
        seed: 3,
        progress: false,
    };
    let mut r = Runner::new(Pendulum::new(N), c, p, run).unwrap();
    r.train(2).unwrap();
    drop(r);
    let ppo = load_run(&d.join("run"), Pendulum::new(N).spec())
        .unwrap()
        .ppo;
    // The actor normaliser saw every observation acted on: 2 updates × 32 steps × N envs
    // (the pendulum's observations are all finite and within the limit).
    let norm = ppo.normalizers().0;
    assert_eq!(norm.count(), (2 * steps_per_env * N) as f64);
    assert!(
        norm.mean().iter().any(|m| m.abs() > 1e-3),
        "{:?}",
        norm.mean()
    );
    assert!(
        norm.variance().iter().all(|v| (v - 1.0).abs() > 1e-3),
        "{:?}",
        norm.variance()
    );
    ppo
}

/// Observations met by the deployed policy on the pendulum and its actions, with env 1's
/// history cleared before step `RESET_AT` and env 3's observations scaled so that the
/// normaliser clips them on odd steps.
fn record(ppo: &Ppo) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
    let mut env = Pendulum::new(N);
    let mut policy = DeployedPolicy::new(ppo, N, D);
    let mut obs = env.reset(11).unwrap().actor;
    let (mut all_obs, mut all_actions) = (Vec::new(), Vec::new());
    for t in 0..STEPS {
        if t == RESET_AT {
            policy.reset_envs(&[1]);
        }
        if t % 2 == 1 {
            for v in &mut obs[3 * D..4 * D] {
                *v *= 60.0;
            }
        }
        // Env 2's sensors fail now and then: a NaN, an infinity, an entry beyond the limit.
        match t % 5 {
            1 => obs[2 * D] = f32::NAN,
            2 => obs[2 * D + 1] = f32::NEG_INFINITY,
            3 => obs[2 * D + 2] = 1e7,
            _ => {}
        }
        let a = policy.act(&obs).unwrap();
        assert!(a.iter().all(|v| v.is_finite()), "step {t}: {a:?}");
        all_obs.push(obs.clone());
        all_actions.push(a.clone());
        obs = env.step(&a).unwrap().obs.actor;
    }
    assert_eq!(
        policy.replaced_rows(),
        (0..STEPS).filter(|t| (1..=3).contains(&(t % 5))).count()
    );
    (all_obs, all_actions)
}

fn tensor(rows: usize, cols: usize, v: &[f32]) -> TValue {
    Tensor::from_shape(&[rows, cols], v).unwrap().into()
}

/// Runs the ONNX file on the recorded observations (feeding `history_out` back, clearing env 1's
/// row at `RESET_AT`); returns the actions and, under ROA, the last history slot of every step.
fn run_onnx(path: &Path, history: Option<usize>, obs: &[Vec<f32>]) -> Vec<(Vec<f32>, Vec<f32>)> {
    let model = tract_onnx::onnx().model_for_path(path).unwrap();
    let names: Vec<String> = model
        .input_outlets()
        .unwrap()
        .iter()
        .map(|o| model.node(o.node).name.clone())
        .collect();
    let outputs: Vec<String> = model
        .output_outlets()
        .unwrap()
        .iter()
        .map(|o| model.outlet_label(*o).unwrap_or_default().to_string())
        .collect();
    let mut model = model.with_input_fact(0, f32::fact([N, D]).into()).unwrap();
    match history {
        None => {
            assert_eq!(
                (names, outputs),
                (vec!["obs".into()], vec!["actions".into()])
            );
        }
        Some(h) => {
            assert_eq!(names, ["obs", "history"]);
            assert_eq!(outputs, ["actions", "history_out"]);
            model = model
                .with_input_fact(1, f32::fact([N, h * D]).into())
                .unwrap();
        }
    }
    let plan = model.into_optimized().unwrap().into_runnable().unwrap();
    let w = history.unwrap_or(0) * D;
    let mut state = vec![0.0f32; N * w];
    let mut out = Vec::new();
    for (t, o) in obs.iter().enumerate() {
        let mut inputs = tvec!(tensor(N, D, o));
        if history.is_some() {
            if t == RESET_AT {
                state[w..2 * w].fill(0.0);
            }
            inputs.push(tensor(N, w, &state));
        }
        let res = plan.run(inputs).unwrap();
        let actions = res[0].to_array_view::<f32>().unwrap();
        assert_eq!(actions.shape(), [N, 1]);
        let actions: Vec<f32> = actions.iter().copied().collect();
        let mut newest = Vec::new();
        if history.is_some() {
            state = res[1]
                .to_array_view::<f32>()
                .unwrap()
                .iter()
                .copied()
                .collect();
            assert_eq!(state.len(), N * w);
            for row in state.chunks(w) {
                newest.extend_from_slice(&row[w - D..]);
            }
        }
        out.push((actions, newest));
    }
    out
}

fn max_err(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let e = (x - y).abs();
            // f32::max would drop a NaN difference: count it as the largest error.
            if e.is_nan() { f32::INFINITY } else { e }
        })
        .fold(0.0, f32::max)
}

/// Weights and biases of a dense MLP `input → hidden… → output`: `in·out + out` per layer.
fn mlp_parameters(input: usize, hidden: &[usize], output: usize) -> usize {
    let mut sizes = vec![input];
    sizes.extend_from_slice(hidden);
    sizes.push(output);
    sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
}

/// The parameters an export holds, from the configured sizes: the actor `D (+ latent) →
/// actor_hidden → 1`, and under ROA the history encoder `H·D → history_hidden → latent` (the
/// privileged encoder and the critic stay behind).
fn exported_parameters(roa: bool) -> usize {
    let (c, p) = configs(roa);
    match c.roa {
        None => mlp_parameters(D, &p.actor_hidden, 1),
        Some(r) => {
            mlp_parameters(D + r.latent_dim, &p.actor_hidden, 1)
                + mlp_parameters(r.history_len * D, &r.history_hidden, r.latent_dim)
        }
    }
}

/// Elements of the file's `*.weight` and `*.bias` initializers (the normaliser's constants are
/// not network parameters).
fn file_parameters(path: &Path) -> usize {
    let proto = tract_onnx::onnx().proto_model_for_path(path).unwrap();
    proto
        .graph
        .unwrap()
        .initializer
        .iter()
        .filter(|t| t.name.ends_with(".weight") || t.name.ends_with(".bias"))
        .map(|t| t.dims.iter().product::<i64>() as usize)
        .sum()
}

/// Exports `ppo` with both normaliser precisions, runs both files on recorded observations and
/// checks them against the deployed policy.
fn round_trip(ppo: &Ppo, d: &Path, history: Option<usize>) {
    let (obs, expected) = record(ppo);
    // The scaled env 3 rows hit the clip.
    let clipped = ppo.normalize_actor(&obs[1]).unwrap();
    let clip = ppo.normalizers().0.clip as f32;
    assert!(
        clipped[3 * D..].iter().any(|v| v.abs() == clip),
        "{clipped:?}"
    );
    for precision in [NormalizerPrecision::F64, NormalizerPrecision::F32] {
        let path = d.join(format!("policy-{precision:?}.onnx"));
        let s = onnx::export_onnx_with(
            ppo,
            D,
            &path,
            &OnnxOptions {
                normalizer: precision,
            },
        )
        .unwrap();
        assert!(!d.join(format!("policy-{precision:?}.onnx.tmp")).exists());
        assert_eq!(s.bytes as u64, std::fs::metadata(&path).unwrap().len());
        assert_eq!((s.actor_dim, s.actions, s.history_len), (D, 1, history));
        assert_eq!(s.opset, onnx::OPSET);
        assert_eq!(s.parameters, exported_parameters(history.is_some()));
        assert_eq!(file_parameters(&path), s.parameters);
        let widths: Vec<_> = s.inputs.iter().map(|i| i.1).collect();
        match history {
            None => assert_eq!(widths, [D]),
            Some(h) => assert_eq!(widths, [D, h * D]),
        }
        let got = run_onnx(&path, history, &obs);
        let mut worst = 0.0f32;
        for (t, ((a, newest), want)) in got.iter().zip(&expected).enumerate() {
            let e = max_err(a, want);
            assert!(e <= 1e-5, "{precision:?} step {t}: {a:?} vs {want:?}");
            worst = worst.max(e);
            if history.is_some() {
                let mut sane = obs[t].clone();
                let mean: Vec<f32> = ppo
                    .normalizers()
                    .0
                    .mean()
                    .iter()
                    .map(|m| *m as f32)
                    .collect();
                for row in sane.chunks_mut(D) {
                    let limit = ppo.config().observation_limit;
                    if row
                        .iter()
                        .any(|v| !v.is_finite() || (*v as f64).abs() > limit)
                    {
                        row.copy_from_slice(&mean);
                    }
                }
                let norm = ppo.normalize_actor(&sane).unwrap();
                if precision == NormalizerPrecision::F64 {
                    // The f64 normaliser reproduces the crate's arithmetic bit for bit.
                    assert_eq!(newest, &norm, "step {t}");
                } else {
                    assert!(max_err(newest, &norm) <= 1e-5, "step {t}");
                }
            }
        }
        println!(
            "{precision:?} normaliser, history {history:?}: max |onnx - deployed| = {worst:e}"
        );
    }
    assert_eq!(
        onnx::onnx_bytes(ppo, D).unwrap(),
        std::fs::read(d.join("policy-F64.onnx")).unwrap()
    );
}

#[test]
fn plain_actor_onnx_matches_the_deployed_policy() {
    let d = dir("plain");
    let ppo = trained(false, &d);
    round_trip(&ppo, &d, None);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn roa_actor_onnx_with_history_matches_the_deployed_policy() {
    let d = dir("roa");
    let ppo = trained(true, &d);
    round_trip(&ppo, &d, Some(3));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_run_without_normaliser_exports_the_bare_actor() {
    let d = dir("bare");
    let (mut c, p) = configs(false);
    c.normalize_observations = false;
    let ppo = Ppo::new(c, &p, Pendulum::new(N).spec(), 5).unwrap();
    let s = onnx::export_onnx(&ppo, D, &d.join("bare.onnx")).unwrap();
    assert!(!s.normalized);
    assert_eq!(s.parameters, exported_parameters(false));
    assert_eq!(file_parameters(&d.join("bare.onnx")), s.parameters);
    // 3·32 + 32, 32·16 + 16, 16·1 + 1.
    assert_eq!(s.parameters, 128 + 528 + 17);
    let (obs, expected) = record(&ppo);
    for ((a, _), want) in run_onnx(&d.join("bare.onnx"), None, &obs)
        .iter()
        .zip(&expected)
    {
        assert!(max_err(a, want) <= 1e-5, "{a:?} vs {want:?}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn malformed_exports_are_errors() {
    let (c, p) = configs(true);
    let ppo = Ppo::new(c, &p, Pendulum::new(N).spec(), 5).unwrap();
    for wrong in [0, 2, 4, 12] {
        let e = onnx::onnx_bytes(&ppo, wrong).unwrap_err();
        assert!(e.to_string().contains("ONNX export"), "{e}");
    }
    let missing = std::env::temp_dir()
        .join(format!("pfg-onnx-none-{}", std::process::id()))
        .join("no/such/dir/policy.onnx");
    let e = onnx::export_onnx(&ppo, D, &missing).unwrap_err();
    assert!(matches!(e, pfg::Error::Io { .. }), "{e}");
}
