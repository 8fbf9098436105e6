//! Branching a run (`pfg train --branch-from RUN`, `workflow::train_branched`): on the
//! pendulum (whose state the checkpoint holds whole) a branch with the source's own
//! configuration is the uninterrupted run, row for row and tensor for tensor; on the
//! loco-manipulation task two branches of one source are identical, and one under a changed
//! reward weight pays that term more (every other alike) on the same first rollout; a branch
//! under a new std ceiling acts under it and is the uninterrupted run of its configuration;
//! what a branch may not change is refused, naming the field.

use pfg::config::TrainConfig;
use pfg::workflow::{prepare_branch, train_branched, train_configured};
use std::path::{Path, PathBuf};

fn base() -> PathBuf {
    let d = std::env::temp_dir().join(format!("pfg-branch-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small loco-manipulation run into `dir`, trained `iterations` in total, with `extra`
/// overrides.
fn config(dir: &Path, iterations: usize, extra: &[&str]) -> TrainConfig {
    small("loco_manip", dir, iterations, extra)
}

/// A small run of `task` into `dir`.
fn small(task: &str, dir: &Path, iterations: usize, extra: &[&str]) -> TrainConfig {
    let mut o: Vec<String> = [
        "task.num_envs=3",
        "ppo.steps_per_env=6",
        "ppo.epochs=1",
        "ppo.minibatches=2",
        "policy.actor_hidden=[16]",
        "policy.critic_hidden=[16]",
        "runner.progress=false",
        "runner.checkpoint_every=0",
        "runner.seed=7",
        // Episodes of 0.1 s (5 control steps) end inside every rollout: terms.csv has rows.
        "env.episode_length_s=0.1",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    o.push(format!("task.name=\"{task}\""));
    o.push(format!("task.iterations={iterations}"));
    o.push(format!("runner.dir=\"{}\"", dir.display()));
    o.extend(extra.iter().map(|s| s.to_string()));
    TrainConfig::from_toml_str("", "<test>", &o).unwrap()
}

/// `log.csv` without its timing columns (wall clock, not training).
fn log_rows(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("log.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !header[i].ends_with("_seconds"))
        .collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

/// The checkpoint's tensors file, as bytes.
fn tensors(dir: &Path) -> Vec<u8> {
    let s = pfg::rl::checkpoint_summary(dir).unwrap();
    std::fs::read(dir.join(s.tensors)).unwrap()
}

/// The branch folder's `branch.json`.
fn branch_record(dir: &Path) -> pfg::workflow::BranchRecord {
    serde_json::from_str(&std::fs::read_to_string(dir.join("branch.json")).unwrap()).unwrap()
}

/// One column of `log.csv`, a value per iteration.
fn log_column(dir: &Path, column: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(dir.join("log.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let c = header.iter().position(|h| *h == column).unwrap();
    lines
        .map(|l| l.split(',').nth(c).unwrap().parse().unwrap())
        .collect()
}

/// The `column` of `terms.csv` in the row of `iteration`.
fn term(dir: &Path, column: &str, iteration: usize) -> f64 {
    let text = std::fs::read_to_string(dir.join("terms.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let c = header.iter().position(|h| *h == column).unwrap();
    let row = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .find(|r| r[0] == iteration.to_string())
        .unwrap();
    row[c].parse().unwrap()
}

#[test]
fn a_branch_with_the_source_configuration_is_the_uninterrupted_run() {
    let b = base().join("same");
    let (whole, stage1, branch) = (b.join("whole"), b.join("stage1"), b.join("branch"));
    let pendulum = |dir: &Path, n| small("pendulum", dir, n, &[]);
    train_configured(&pendulum(&whole, 6), false).unwrap();
    train_configured(&pendulum(&stage1, 3), false).unwrap();
    train_branched(&stage1, &pendulum(&branch, 6)).unwrap();
    assert_eq!(log_rows(&branch).len(), 6);
    assert_eq!(log_rows(&branch), log_rows(&whole));
    assert_eq!(
        tensors(&branch),
        tensors(&whole),
        "the branch's weights differ"
    );
    let s = pfg::rl::checkpoint_summary(&branch).unwrap();
    assert_eq!((s.iteration, s.env_steps), (6, 6 * 3 * 6));
    let record = branch_record(&branch);
    assert_eq!(record.iteration, 3);
    assert_eq!(record.differences, ["task.iterations: 3 → 6"]);
    // The source is left as it was.
    assert_eq!(log_rows(&stage1).len(), 3);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn a_branch_under_a_new_std_ceiling_acts_and_resumes_under_it() {
    let b = base().join("ceiling");
    let (stage1, branch, whole) = (b.join("stage1"), b.join("branch"), b.join("whole"));
    // A ceiling of 0.2 on the pendulum's one action from iteration 3: the source never had one.
    let ceiling = [
        "policy.std_ceiling.actions=[0]",
        "policy.std_ceiling.from=5.0",
        "policy.std_ceiling.to=0.2",
        "policy.std_ceiling.start_iteration=3",
        "policy.std_ceiling.end_iteration=3",
    ];
    let pendulum = |dir: &Path, n, extra: &[&str]| small("pendulum", dir, n, extra);
    train_configured(&pendulum(&stage1, 3, &[]), false).unwrap();
    train_branched(&stage1, &pendulum(&branch, 6, &ceiling)).unwrap();
    // The uninterrupted run of the branch's configuration is the branch (the ceiling is 5.0,
    // above the pendulum's std, until the branch point), row for row and tensor for tensor.
    train_configured(&pendulum(&whole, 6, &ceiling), false).unwrap();
    assert_eq!(log_rows(&branch), log_rows(&whole));
    assert_eq!(tensors(&branch), tensors(&whole));
    let s = log_column(&branch, "std");
    assert!(s[..3].iter().all(|&x| x > 0.2 + 1e-3), "{s:?}");
    assert!(s[3..].iter().all(|&x| (x - 0.2).abs() < 1e-6), "{s:?}");
    // The branch's checkpoint carries the ceiling, so a resume of it continues under it.
    let summary = pfg::rl::checkpoint_summary(&branch).unwrap();
    assert_eq!(summary.policy.std_ceiling.to, 0.2);
    assert_eq!(summary.policy.std_ceiling.actions, vec![0]);
    let record = branch_record(&branch);
    assert!(
        record
            .differences
            .contains(&"policy.std_ceiling.actions: [] → [0]".to_string()),
        "{:?}",
        record.differences
    );
    // A ceiling on an action the env lacks is refused before the folder is written.
    let bad = b.join("bad");
    let mut wrong = ceiling.to_vec();
    wrong[0] = "policy.std_ceiling.actions=[3]";
    let e = prepare_branch(&stage1, &pendulum(&bad, 6, &wrong))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("policy.std_ceiling.actions") && e.contains("action 3"),
        "{e}"
    );
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn a_branch_under_a_new_learning_rate_rule_learns_and_resumes_under_it() {
    let b = base().join("schedule");
    let (stage1, branch) = (b.join("stage1"), b.join("branch"));
    let pendulum = |dir: &Path, n, extra: &[&str]| small("pendulum", dir, n, extra);
    train_configured(&pendulum(&stage1, 3, &[]), false).unwrap();
    // Under the source's rule (KL target 0.01) the rate rises on this task; under a KL target
    // every update overshoots it falls at every iteration from the branch point on.
    let rule = ["ppo.schedule.kind=adaptive", "ppo.schedule.kl_target=1e-12"];
    train_branched(&stage1, &pendulum(&branch, 6, &rule)).unwrap();
    let (source, lr) = (
        log_column(&stage1, "learning_rate"),
        log_column(&branch, "learning_rate"),
    );
    assert_eq!(lr[..3], source[..]);
    assert!(source[1] > source[0] && source[2] > source[1], "{source:?}");
    assert!(lr[4] < lr[3] && lr[5] < lr[4], "{lr:?}");
    // The branch's checkpoint carries the rule, so a resume of it continues under it.
    let summary = pfg::rl::checkpoint_summary(&branch).unwrap();
    match summary.ppo.schedule {
        pfg::rl::LrSchedule::Adaptive { kl_target, .. } => assert_eq!(kl_target, 1e-12),
        other => panic!("{other:?}"),
    }
    let record = branch_record(&branch);
    assert!(
        record
            .differences
            .iter()
            .any(|d| d.starts_with("ppo.schedule.kl_target: 0.01 →")),
        "{:?}",
        record.differences
    );
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn a_branch_under_a_changed_reward_weight_pays_that_term_more_on_the_same_rollout() {
    let b = base().join("changed");
    let stage1 = b.join("stage1");
    let (same, again, yaw) = (b.join("same"), b.join("again"), b.join("yaw"));
    train_configured(&config(&stage1, 3, &[]), false).unwrap();
    train_branched(&stage1, &config(&same, 5, &[])).unwrap();
    train_branched(&stage1, &config(&again, 5, &[])).unwrap();
    let weight = ["env.rewards.weights.angular_velocity=2.0"];
    train_branched(&stage1, &config(&yaw, 5, &weight)).unwrap();
    // Reproducible: two branches of one source and configuration are one run.
    assert_eq!(log_rows(&same), log_rows(&again));
    assert_eq!(tensors(&same), tensors(&again));
    // Before the branch point every branch is the source.
    let (s, y) = (log_rows(&same), log_rows(&yaw));
    assert_eq!((s.len(), y.len()), (5, 5));
    assert_eq!(y[..3], log_rows(&stage1)[..]);
    // The first rollout after it is the same in both (same learner, same worlds): every other
    // term is paid alike, the yaw-rate term more — by 2.0 / 0.3 on the steps after the branch
    // point, by the old weight on those of the same episodes before it (an episode's sum is
    // logged when it ends).
    let ratio = term(&yaw, "angular_velocity", 3) / term(&same, "angular_velocity", 3);
    assert!(ratio > 1.5 && ratio <= 2.0 / 0.3 + 1e-6, "ratio {ratio}");
    assert_eq!(
        term(&yaw, "pose_tracking", 3),
        term(&same, "pose_tracking", 3)
    );
    // From the update on, the two train differently.
    assert_ne!(y[4], s[4]);
    let record = branch_record(&yaw);
    assert!(
        record
            .differences
            .contains(&"env.rewards.weights.angular_velocity: 0.3 → 2.0".to_string()),
        "{:?}",
        record.differences
    );
    // The branch's own config.toml is the configuration it trained to the end with.
    let saved = TrainConfig::load(&yaw.join("config.toml"), &[]).unwrap();
    assert_eq!(
        saved.env.rewards.weights.get("angular_velocity"),
        Some(&2.0)
    );
    assert_eq!(saved.task.iterations, 5);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn what_a_branch_may_not_change_is_refused_before_anything_is_written() {
    let b = base().join("refused");
    let stage1 = b.join("stage1");
    train_configured(&config(&stage1, 2, &[]), false).unwrap();
    let dest = b.join("branch");
    let message = |cfg: &TrainConfig| {
        let e = prepare_branch(&stage1, cfg).unwrap_err().to_string();
        assert!(!dest.exists(), "{e}: the branch folder was created");
        e
    };
    let e = message(&config(&dest, 4, &["ppo.learning_rate=0.01"]));
    assert!(e.contains("ppo.learning_rate"), "{e}");
    let e = message(&config(&dest, 4, &["policy.actor_hidden=[8]"]));
    assert!(e.contains("policy.actor_hidden"), "{e}");
    let e = message(&config(&dest, 4, &["runner.seed=8"]));
    assert!(
        e.contains("runner.seed = 7 in the source, 8 requested"),
        "{e}"
    );
    let e = message(&config(&dest, 4, &["task.num_envs=4"]));
    assert!(e.contains("task.num_envs"), "{e}");
    let e = message(&config(&dest, 2, &[]));
    assert!(
        e.contains("task.iterations") && e.contains("not beyond"),
        "{e}"
    );
    let e = message(&config(&stage1, 4, &[]));
    assert!(e.contains("is the run branched from"), "{e}");
    // An [env] change the checkpoint does not load into (an extension reward term, the actor's
    // lean item: other reward terms or observation sizes) is refused up front too.
    for env in [
        "env.rewards.weights.position_fine=0.3",
        "env.soft_feasibility.actor_lean=true",
    ] {
        let e = message(&config(&dest, 4, &[env]));
        assert!(
            e.contains("does not load into the branch's env"),
            "{env}: {e}"
        );
    }
    let missing = b.join("no-such-run");
    let e = prepare_branch(&missing, &config(&dest, 4, &[]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("checkpoint.json"), "{e}");
    // A folder that already holds a run is not replaced.
    let other = b.join("other");
    train_configured(&config(&other, 1, &[]), false).unwrap();
    let e = prepare_branch(&stage1, &config(&other, 4, &[]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("already holds a run"), "{e}");
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn pfg_train_branch_from_trains_the_branch_and_refuses_it_with_resume() {
    let b = base().join("cli");
    let stage1 = b.join("stage1");
    train_configured(&config(&stage1, 2, &[]), false).unwrap();
    let dest = b.join("branch");
    let cfg = config(&dest, 3, &["env.rewards.weights.clearance=0.5"]);
    let file = b.join("branch.toml");
    std::fs::write(&file, cfg.to_toml().unwrap()).unwrap();
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_pfg"))
            .arg("train")
            .arg("--config")
            .arg(&file)
            .arg("--branch-from")
            .arg(&stage1)
            .args(extra)
            .output()
            .unwrap()
    };
    let out = run(&["--resume"]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--resume"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = run(&[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(log_rows(&dest).len(), 3);
    assert_eq!(log_rows(&dest)[..2], log_rows(&stage1)[..]);
    for f in ["branch.json", "config.toml", "learning_curve.png"] {
        assert!(dest.join(f).is_file(), "{f} missing");
    }
    // The branch resumes as any run does.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_pfg"))
        .args([
            "train",
            "--resume",
            "--set",
            "task.iterations=1",
            "--config",
        ])
        .arg(dest.join("config.toml"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(log_rows(&dest).len(), 4);
    let _ = std::fs::remove_dir_all(&b);
}
