//! Crash-safe checkpoints: a training child process that writes a checkpoint every iteration is
//! killed (SIGKILL) at random moments, repeatedly; after every kill the newest complete
//! checkpoint loads, resumes and is never older than the one before.

use pfg::rl::Runner;
use pfg::rl::envs::Pendulum;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;

fn train_child(dir: &std::path::Path, resume: bool) -> std::process::Child {
    let mut args: Vec<String> = vec!["train".into()];
    for s in [
        "task.num_envs=2",
        "task.iterations=1000000",
        "ppo.steps_per_env=8",
        "ppo.epochs=1",
        "ppo.minibatches=2",
        "policy.actor_hidden=[8]",
        "policy.critic_hidden=[8]",
        "runner.progress=false",
        "runner.checkpoint_every=1",
    ] {
        args.push("--set".into());
        args.push(s.into());
    }
    args.push("--set".into());
    args.push(format!("runner.dir=\"{}\"", dir.display()));
    if resume {
        args.push("--resume".into());
    }
    std::process::Command::new(env!("CARGO_BIN_EXE_pfg"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn a_killed_run_always_leaves_a_checkpoint_that_resumes() {
    let dir = std::env::temp_dir().join(format!("pfg-crash-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut last, mut kills, mut loaded) = (0usize, 0, 0);
    for _ in 0..8 {
        let resume = dir.join("checkpoint.json").is_file();
        let mut child = train_child(&dir, resume);
        std::thread::sleep(Duration::from_millis(rng.random_range(150..700)));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            kills += 1;
        }
        child.wait().unwrap();
        if !dir.join("checkpoint.json").is_file() {
            continue; // killed before the first checkpoint
        }
        let runner = Runner::resume(&dir, Pendulum::new(2))
            .unwrap_or_else(|e| panic!("the checkpoint left by a kill does not load: {e}"));
        let it = runner.history().len();
        assert!(
            it >= last,
            "checkpoint went back from {last} to {it} iterations"
        );
        last = it;
        loaded += 1;
    }
    assert!(kills >= 6 && loaded >= 6, "{kills} kills, {loaded} loads");
    assert!(last > 0);
    // The last one trains on.
    let mut runner = Runner::resume(&dir, Pendulum::new(2)).unwrap();
    runner.train(1).unwrap();
    assert_eq!(runner.history().len(), last + 1);
    // Kills between writing tensors and committing the JSON leave orphans; the next committed
    // save removes them: one tensors file remains, the one the JSON names.
    let tensors: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".safetensors") || n.ends_with(".tmp"))
        .collect();
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("checkpoint.json")).unwrap()).unwrap();
    assert_eq!(tensors, vec![meta["tensors"].as_str().unwrap().to_string()]);
    let _ = std::fs::remove_dir_all(&dir);
}
