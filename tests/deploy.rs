//! The whole controller exported and deployed: the committed documented runs (joint offsets:
//! `results/aac_pfg`; IK-prior residuals: `results/unified`) exported as `pfg export` does, run
//! from the ONNX file through `task::Controller` in a 1000-step closed loop beside the native
//! policy, give the same joint PD targets within 1e-5 rad; the action map round-trips through
//! the file's metadata; `pfg play --onnx` drives the simulator from the file.

use pfg::math::{NnReal, Real};
use pfg::rl::onnx_runtime::OnnxPolicy;
use pfg::rl::{DeployedPolicy, OnnxOptions, VecEnv, load_run};
use pfg::task::observations::item_range;
use pfg::task::planner::proj_frame;
use pfg::task::{ArmAction, Controller, IkPrior, LocoManip, PriorView, estimated_trunk_in_proj};
use pfg::workflow;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A copy of a committed run's config and checkpoint in a scratch folder (the export writes
/// `action_map.json` into the run folder, and a test does not write into `results/`).
fn scratch_copy(run: &str, tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "pfg-deploy-{tag}-{}-{}",
        run.replace('/', "_"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for f in std::fs::read_dir(root().join(run)).unwrap() {
        let p = f.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if name == "config.toml" || name.starts_with("checkpoint") {
            std::fs::copy(&p, dir.join(&name)).unwrap();
        }
    }
    dir
}

/// Runs `steps` closed-loop steps of `run` on `n` envs: the native policy's actions drive the
/// env, and the controller (ONNX file, action map from its metadata, IK prior beside it) gives
/// its PD targets from the same observations; returns the largest difference from the targets
/// the env applied (envs that ended in a step are compared up to that step) and the count.
fn closed_loop(run: &str, want_mode: ArmAction, steps: usize, n: usize) -> (Real, usize) {
    closed_loop_view(run, want_mode, steps, n, PriorView::Privileged)
}

/// [`closed_loop`] with the run's config set to solve the IK prior from `view`: under
/// [`PriorView::Actor`] the controller is given the trunk pose the robot estimates from its
/// own actor observation and the planner's reference in {Proj}.
fn closed_loop_view(
    run: &str,
    want_mode: ArmAction,
    steps: usize,
    n: usize,
    view: PriorView,
) -> (Real, usize) {
    let dir = scratch_copy(run, &format!("loop-{view:?}"));
    if view == PriorView::Actor {
        let path = dir.join("config.toml");
        let mut t: toml::Table = std::fs::read_to_string(&path).unwrap().parse().unwrap();
        t["env"]
            .as_table_mut()
            .unwrap()
            .insert("ik_prior_view".into(), "actor".into());
        std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
    }
    let onnx = dir.join("policy.onnx");
    let exported = workflow::export_run(&dir, &onnx, &OnnxOptions::default()).unwrap();
    let (mode, map_file) = exported.action_map.clone().unwrap();
    assert_eq!(mode, want_mode);
    let cfg = workflow::loco_manip_config(&dir).unwrap();
    assert_eq!(cfg.env.ik_prior_view, view);
    let mut env = LocoManip::new(cfg.env.clone(), n).unwrap();
    let on_disk: pfg::task::ActionMapSpec =
        serde_json::from_str(&std::fs::read_to_string(&map_file).unwrap()).unwrap();
    assert_eq!(
        &on_disk,
        env.action_map(),
        "action_map.json is the env's map"
    );
    let saved = load_run(&dir, env.spec()).unwrap();
    let mut native = DeployedPolicy::new(&saved.ppo, n, env.spec().actor_obs);
    let file = OnnxPolicy::load(&onnx, n).unwrap();
    let meta_mode = file.metadata_value("pfg.action_mode").unwrap().to_string();
    let map = workflow::action_map_from_metadata(file.metadata(), "policy.onnx").unwrap();
    assert_eq!(
        &map,
        env.action_map(),
        "the metadata's map is the env's map"
    );
    let prior = (map.mode == ArmAction::IkResidual).then(|| {
        let q0: Vec<Real> = map.arm_joints.iter().map(|&j| map.q_nominal[j]).collect();
        IkPrior::new(env.soft_model().unwrap().clone(), n, &q0).unwrap()
    });
    assert_eq!(
        meta_mode,
        if prior.is_some() {
            "ik_residual"
        } else {
            "joint_offset"
        }
    );
    let mut ctl = Controller::new(file, map.clone(), n, prior).unwrap();
    assert_eq!(map.prior_view, view);
    let arm = map.arm_joints.clone();
    let da = env.spec().actor_obs;
    let rp = item_range(env.actor_layout(), "roll_pitch").unwrap();
    let jp = item_range(env.actor_layout(), "joint_pos").unwrap();
    let restart =
        |ctl: &mut Controller<OnnxPolicy>, env: &LocoManip, actor: &[NnReal], ended: &[usize]| {
            for &i in ended {
                let q = &env.sim().readout(i).q;
                let q_arm: Vec<Real> = arm.iter().map(|&j| q[j]).collect();
                ctl.reset_env(i, &q_arm).unwrap();
            }
            let (trunks, refs): (Vec<_>, Vec<_>) = match view {
                PriorView::Privileged => (
                    (0..n).map(|i| env.sim().readout(i).trunk_pose).collect(),
                    (0..n).map(|i| env.ee_target(i).0).collect(),
                ),
                // What the robot knows: its attitude and joints as observed, and its plan.
                PriorView::Actor => (0..n)
                    .map(|i| {
                        let row = &actor[i * da..(i + 1) * da];
                        let q: Vec<Real> = row[jp.clone()]
                            .iter()
                            .zip(&map.q_nominal)
                            .map(|(d, q0)| *d as Real + q0)
                            .collect();
                        let (roll, pitch) = (row[rp.start] as Real, row[rp.start + 1] as Real);
                        let trunk = estimated_trunk_in_proj(env.sim().robot(), roll, pitch, &q);
                        let world = env.sim().readout(i).trunk_pose;
                        (trunk, proj_frame(&world).inverse() * env.ee_target(i).0)
                    })
                    .unzip(),
            };
            ctl.update_prior(&trunks, &refs).unwrap();
        };
    let mut obs = env.reset(5).unwrap();
    restart(&mut ctl, &env, &obs.actor, &(0..n).collect::<Vec<_>>());
    let (mut worst, mut compared, mut off_plain_map): (Real, usize, usize) = (0.0, 0, 0);
    for t in 0..steps {
        let a: Vec<NnReal> = native.act(&obs.actor).unwrap();
        let targets = ctl.pd_targets(&obs.actor).unwrap();
        let da = a
            .iter()
            .zip(ctl.last_actions())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(
            da < 1e-5,
            "step {t}: ONNX actions {da} from the native ones"
        );
        let step = env.step(&a).unwrap();
        let ended: Vec<usize> = (0..n)
            .filter(|&i| step.terminated[i] || step.truncated[i])
            .collect();
        for i in (0..n).filter(|i| !ended.contains(i)) {
            let applied = env.sim().world(i).targets();
            for j in 0..18 {
                let d = (targets[i * 18 + j] - applied[j]).abs();
                assert!(
                    d <= 1e-5,
                    "{run} step {t} env {i} joint {j}: controller {} vs env {}",
                    targets[i * 18 + j],
                    applied[j]
                );
                worst = worst.max(d);
                compared += 1;
                // Under the IK prior the arm's targets are not the plain offsets.
                let plain =
                    (map.q_nominal[j] + map.scales[j] * a[i * 18 + j] as Real).clamp(-1e9, 1e9);
                if arm.contains(&j) && (plain - applied[j]).abs() > 1e-3 {
                    off_plain_map += 1;
                }
            }
        }
        native.reset_envs(&ended);
        restart(&mut ctl, &env, &step.obs.actor, &ended);
        obs = step.obs;
    }
    if want_mode == ArmAction::IkResidual {
        assert!(
            off_plain_map > compared / 10,
            "the prior moved only {off_plain_map} targets"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    (worst, compared)
}

#[test]
fn exported_joint_offset_controller_gives_the_native_targets_over_1000_steps() {
    let (worst, compared) = closed_loop("results/aac_pfg", ArmAction::JointOffset, 1000, 2);
    println!("joint_offset: {compared} targets, largest difference {worst:.2e} rad");
    assert!(compared > 30_000);
}

#[test]
fn exported_ik_residual_controller_gives_the_native_targets_over_1000_steps() {
    let (worst, compared) = closed_loop("results/unified", ArmAction::IkResidual, 1000, 2);
    println!("ik_residual: {compared} targets, largest difference {worst:.2e} rad");
    assert!(compared > 30_000);
}

#[test]
fn exported_controller_with_the_actors_prior_gives_the_native_targets_over_300_steps() {
    let (worst, compared) = closed_loop_view(
        "results/unified",
        ArmAction::IkResidual,
        300,
        2,
        PriorView::Actor,
    );
    println!("ik_residual, actor's view: {compared} targets, largest difference {worst:.2e} rad");
    assert!(compared > 9_000);
}

#[test]
fn a_file_without_an_action_map_is_refused_by_name() {
    let meta = vec![("pfg.actor_dim".to_string(), "77".to_string())];
    let e = workflow::action_map_from_metadata(&meta, "old.onnx")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("old.onnx") && e.contains("pfg.action_map"),
        "{e}"
    );
    let bad = vec![(
        workflow::ACTION_MAP_KEY.to_string(),
        "{\"mode\": 3}".to_string(),
    )];
    let e = workflow::action_map_from_metadata(&bad, "x.onnx")
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.onnx metadata pfg.action_map"), "{e}");
}

#[test]
fn metadata_reads_back_what_the_export_wrote_and_malformed_bytes_are_named() {
    let extra = vec![("k".to_string(), "v with ünïcode".to_string())];
    let dir = scratch_copy("results/aac_pfg", "meta");
    let cfg = workflow::loco_manip_config(&dir).unwrap();
    let env = LocoManip::new(cfg.env, 1).unwrap();
    let saved = load_run(&dir, env.spec()).unwrap();
    let (bytes, _) = pfg::rl::onnx::onnx_model_with_metadata(
        &saved.ppo,
        env.spec().actor_obs,
        &OnnxOptions::default(),
        &extra,
    )
    .unwrap();
    let meta = pfg::rl::onnx::onnx_metadata(&bytes).unwrap();
    let keys: Vec<&str> = meta.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(
        keys,
        ["pfg.actor_dim", "pfg.actions", "pfg.normalizer", "k"]
    );
    assert_eq!(meta[0].1, "77");
    assert_eq!(meta[3].1, "v with ünïcode");
    let e = pfg::rl::onnx::onnx_metadata(&bytes[..bytes.len() - 3]).unwrap_err();
    assert!(
        e.contains("past the end") || e.contains("inside a varint"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `pfg play --onnx` drives the simulator from the exported file; a file of another run (its
/// action map differs) is refused.
#[test]
fn cli_play_runs_the_exported_file() {
    let pfg_bin = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_pfg"))
            .args(args)
            .output()
            .unwrap()
    };
    let unified = scratch_copy("results/unified", "cli");
    let onnx = unified.join("policy.onnx");
    let (u, o) = (unified.display().to_string(), onnx.display().to_string());
    let out = pfg_bin(&["export", "--run", &u, "--onnx", &o]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("IkResidual") && text.contains("action_map.json"),
        "{text}"
    );
    let args = [
        "play",
        "--run",
        &u,
        "--onnx",
        &o,
        "--seconds",
        "0.5",
        "--num-envs",
        "2",
    ];
    let out = pfg_bin(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.trim_start().starts_with("0.50"))
        .count();
    assert_eq!(rows, 1);
    // The AAC+PFG run's folder with the unified run's file: another action map.
    let aac = scratch_copy("results/aac_pfg", "cli");
    let a = aac.display().to_string();
    let out = pfg_bin(&["play", "--run", &a, "--onnx", &o, "--seconds", "0.1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("action map differs"), "{err}");
    for d in [unified, aac] {
        let _ = std::fs::remove_dir_all(Path::new(&d));
    }
}

/// Malformed deployment inputs are errors, never panics: an action map with swapped or
/// infinite arm limits, a prior of the wrong size for the controller, a reset of a robot the
/// controller does not have, and an ONNX file whose metadata promises a history the graph does
/// not have.
#[test]
fn bad_deployment_inputs_are_refused_by_name() {
    let dir = scratch_copy("results/unified", "bad");
    let cfg = workflow::loco_manip_config(&dir).unwrap();
    let env = LocoManip::new(cfg.env, 2).unwrap();
    let map = env.action_map().clone();
    let mut swapped = map.clone();
    swapped.arm_lower[2] = swapped.arm_upper[2] + 1.0;
    let e = swapped.validate().unwrap_err().to_string();
    assert!(
        e.contains("arm joint 14 (joint3)") && e.contains("lower <= upper"),
        "{e}"
    );
    let mut inf = map.clone();
    inf.arm_upper[0] = f64::INFINITY;
    assert!(inf.validate().is_err());
    let saved = load_run(&dir, env.spec()).unwrap();
    let soft = env.soft_model().unwrap().clone();
    let q0 = [0.0; 6];
    let one = IkPrior::new(soft.clone(), 1, &q0).unwrap();
    let native = DeployedPolicy::new(&saved.ppo, 2, env.spec().actor_obs);
    let e = Controller::new(native, map.clone(), 2, Some(one))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("the IK prior has 1 robots"), "{e}");
    let native = DeployedPolicy::new(&saved.ppo, 2, env.spec().actor_obs);
    let two = IkPrior::new(soft, 2, &q0).unwrap();
    let mut ctl = Controller::new(native, map, 2, Some(two)).unwrap();
    let e = ctl.reset_env(5, &q0).unwrap_err().to_string();
    assert!(e.contains("no robot 5"), "{e}");
    // A plain policy's file claiming a 3-step history, or an absurd one, in its metadata.
    let onnx = dir.join("lying.onnx");
    for (history_len, want) in [
        ("3", "the graph has 1 inputs"),
        ("99999999999999", "out of range"),
    ] {
        let extra = vec![("pfg.history_len".to_string(), history_len.to_string())];
        pfg::rl::onnx::export_onnx_with_metadata(
            &saved.ppo,
            env.spec().actor_obs,
            &onnx,
            &OnnxOptions::default(),
            &extra,
        )
        .unwrap();
        let e = OnnxPolicy::load(&onnx, 2).err().unwrap().to_string();
        assert!(e.contains(want) && e.contains("lying.onnx"), "{e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
