//! Data-parallel training over MPI (feature `mpi`; `.ci/run` installs Open MPI and runs these):
//! each test launches itself under `mpirun -np 2` (the ranks see `PFG_MPI_CHILD` and do the
//! test's rank work) and checks what the ranks did.
//!
//! ```sh
//! cargo test --release --features mpi --test mpi
//! ```
#![cfg(feature = "mpi")]

use pfg::rl::distributed::{Collective, MpiWorld, update_normalizer};
use pfg::rl::envs::{FaultInjector, FaultOptions, Pendulum};
use pfg::rl::{
    PolicyConfig, Ppo, PpoConfig, Rollout, Runner, RunnerConfig, RunningNormalizer, VecEnv,
    collect_rollout,
};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::process::{Command, Output, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

const CHILD: &str = "PFG_MPI_CHILD";

fn is_child() -> bool {
    std::env::var_os(CHILD).is_some()
}

/// Runs `program args` under `mpirun -np 2` (as root too), each rank on one rayon thread;
/// fails the test if it runs past `timeout` (a hang).
fn mpirun(program: &std::path::Path, args: &[&str], timeout: Duration) -> Output {
    let mut cmd = Command::new("mpirun");
    cmd.args(["--allow-run-as-root", "--oversubscribe", "-np", "2"])
        .args(["-x", CHILD, "-x", "RAYON_NUM_THREADS"])
        .arg(program)
        .args(args)
        .env(CHILD, "1")
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = cmd
        .spawn()
        .expect("cannot start mpirun: install Open MPI (Debian: openmpi-bin libopenmpi-dev)");
    let start = Instant::now();
    loop {
        if child.try_wait().expect("waiting for mpirun").is_some() {
            return child.wait_with_output().expect("mpirun's output");
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let out = child.wait_with_output().expect("mpirun's output");
            panic!(
                "mpirun ran past {timeout:?} (a hang):\n{}\n{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// This test binary's test `name` on two ranks; asserts every rank passed.
fn this_test_on_two_ranks(name: &str) -> Output {
    let exe = std::env::current_exe().expect("the test binary");
    mpirun(
        &exe,
        &[name, "--exact", "--nocapture", "--test-threads=1"],
        Duration::from_secs(300),
    )
}

fn text(out: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// The rows of envs `first..first + n` of a rollout of `num_envs` envs (rows `(T, N)`
/// row-major): what that slice of the envs would have collected on a rank of its own.
fn envs_of(r: &Rollout, num_envs: usize, first: usize, n: usize) -> Rollout {
    let rows = r.log_probs.len();
    let take = |v: &[f32]| -> Vec<f32> {
        if v.is_empty() {
            return Vec::new();
        }
        let w = v.len() / rows;
        (0..rows)
            .filter(|i| (first..first + n).contains(&(i % num_envs)))
            .flat_map(|i| v[i * w..(i + 1) * w].iter().copied())
            .collect()
    };
    Rollout {
        actor_obs: take(&r.actor_obs),
        critic_obs: take(&r.critic_obs),
        actions: take(&r.actions),
        log_probs: take(&r.log_probs),
        means: take(&r.means),
        std: r.std.clone(),
        values: take(&r.values),
        advantages: take(&r.advantages),
        group_log_probs: take(&r.group_log_probs),
        history: take(&r.history),
        returns: take(&r.returns),
        ..Default::default()
    }
}

/// Every parameter of a learner by name.
fn parameters(p: &Ppo) -> Vec<(String, Vec<f32>)> {
    let data = p.varmap().data().lock().expect("varmap");
    let mut v: Vec<(String, Vec<f32>)> = data
        .iter()
        .map(|(k, var)| {
            let t = var.as_tensor().flatten_all().expect("flatten");
            (k.clone(), t.to_vec1::<f32>().expect("values"))
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn two_ranks_update_equals_the_one_process_update_on_the_union() {
    if !is_child() {
        let out =
            this_test_on_two_ranks("two_ranks_update_equals_the_one_process_update_on_the_union");
        assert!(out.status.success(), "{}", text(&out));
        assert_eq!(
            text(&out).matches("max parameter difference").count(),
            2,
            "{}",
            text(&out)
        );
        return;
    }
    let world = MpiWorld::init().expect("MPI");
    let (rank, size) = (world.rank(), world.size());
    assert_eq!(size, 2);
    let (union_envs, local_envs, steps) = (16, 8, 8);
    let cfg = PpoConfig {
        steps_per_env: steps,
        epochs: 3,
        minibatches: 4,
        ..Default::default()
    };
    let policy = PolicyConfig {
        actor_hidden: vec![32, 32],
        critic_hidden: vec![32, 32],
        ..Default::default()
    };
    // The same rollout of 16 envs on both ranks, from one process's learner.
    let mut env = Pendulum::new(union_envs);
    let union_spec = env.spec().clone();
    let mut collector = Ppo::new(cfg.clone(), &policy, &union_spec, 3).expect("learner");
    let mut obs = env.reset(5).expect("reset");
    let union = collect_rollout(&mut collector, &mut env, &mut obs).expect("rollout");
    let local_spec = Pendulum::new(local_envs).spec().clone();
    // Each rank's minibatch partition: its own permutation per epoch.
    let local_rows = steps * local_envs;
    let orders_of = |r: usize| -> Vec<Vec<usize>> {
        let mut rng = ChaCha8Rng::seed_from_u64(11 + r as u64);
        (0..cfg.epochs)
            .map(|_| {
                let mut o: Vec<usize> = (0..local_rows).collect();
                o.shuffle(&mut rng);
                o
            })
            .collect()
    };
    let mb = local_rows / cfg.minibatches;
    // The one-process partition: minibatch k of the union is minibatch k of every rank.
    let union_orders: Vec<Vec<usize>> = (0..cfg.epochs)
        .map(|e| {
            let per_rank: Vec<Vec<Vec<usize>>> = (0..size).map(orders_of).collect();
            (0..cfg.minibatches)
                .flat_map(|k| {
                    let per_rank = &per_rank;
                    (0..size).flat_map(move |r| {
                        per_rank[r][e][k * mb..(k + 1) * mb].iter().map(move |&i| {
                            (i / local_envs) * union_envs + r * local_envs + i % local_envs
                        })
                    })
                })
                .collect()
        })
        .collect();
    let local = envs_of(&union, union_envs, rank * local_envs, local_envs);
    let mut ranked = Ppo::new(cfg.clone(), &policy, &local_spec, 3).expect("learner");
    ranked.set_collective(Arc::new(world)).expect("collective");
    let stats = ranked
        .update_with_orders(&local, &orders_of(rank))
        .expect("update");
    let mut single = Ppo::new(cfg, &policy, &union_spec, 3).expect("learner");
    let reference = single
        .update_with_orders(&union, &union_orders)
        .expect("update");
    let (a, b) = (parameters(&ranked), parameters(&single));
    assert_eq!(a.len(), b.len());
    let mut worst = 0.0f32;
    let mut moved = 0.0f32;
    let before =
        parameters(&Ppo::new(PpoConfig::default(), &policy, &local_spec, 3).expect("learner"));
    for (((na, va), (nb, vb)), (_, v0)) in a.iter().zip(&b).zip(&before) {
        assert_eq!(na, nb);
        for ((x, y), z) in va.iter().zip(vb).zip(v0) {
            worst = worst.max((x - y).abs());
            moved = moved.max((y - z).abs());
        }
    }
    println!(
        "rank {rank}: max parameter difference {worst:e} (the update moved them by up to {moved:e}); \
         lr {} vs {}; kl {} vs {}",
        ranked.learning_rate(),
        single.learning_rate(),
        stats.kl,
        reference.kl
    );
    assert!(
        moved > 1e-3,
        "the update must move the parameters ({moved})"
    );
    assert!(worst <= 1e-5, "rank {rank}: parameters differ by {worst}");
    assert_eq!(ranked.learning_rate(), single.learning_rate());
    assert!((stats.kl - reference.kl).abs() <= 1e-6 * (1.0 + reference.kl.abs()));
    assert!((stats.value - reference.value).abs() <= 1e-4 * (1.0 + reference.value.abs()));
}

#[test]
fn the_pooled_normaliser_equals_the_one_process_normaliser() {
    if !is_child() {
        let out = this_test_on_two_ranks("the_pooled_normaliser_equals_the_one_process_normaliser");
        assert!(out.status.success(), "{}", text(&out));
        assert_eq!(
            text(&out).matches("normaliser agrees").count(),
            2,
            "{}",
            text(&out)
        );
        return;
    }
    let world = MpiWorld::init().expect("MPI");
    let rank = world.rank();
    let d = 5;
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    // Two batches of 37 rows, split unevenly (20 / 17 rows) between the ranks.
    let batches: Vec<Vec<f32>> = (0..2)
        .map(|b| {
            (0..37 * d)
                .map(|i| (3.0 * (i % d) as f32 + b as f32) + rng.random_range(-2.0f32..2.0))
                .collect()
        })
        .collect();
    let mut pooled = RunningNormalizer::new(d);
    let mut single = RunningNormalizer::new(d);
    for batch in &batches {
        let rows = if rank == 0 { 0..20 } else { 20..37 };
        update_normalizer(&world, &mut pooled, &batch[rows.start * d..rows.end * d]).expect("pool");
        single.update(batch).expect("update");
    }
    assert_eq!(pooled.count(), single.count());
    for j in 0..d {
        let (m, s) = (pooled.mean()[j], single.mean()[j]);
        let (v, w) = (pooled.variance()[j], single.variance()[j]);
        assert!(
            (m - s).abs() <= 1e-12 * (1.0 + s.abs()),
            "mean {j}: {m} vs {s}"
        );
        assert!(
            (v - w).abs() <= 1e-12 * (1.0 + w.abs()),
            "variance {j}: {v} vs {w}"
        );
    }
    println!(
        "rank {rank}: normaliser agrees over {} rows",
        single.count()
    );
}

/// Trains `iterations` iterations of Pendulum on this rank; on an error reports it and ends
/// every rank (as `pfg train` does).
fn train_or_abort<E: VecEnv>(env: E, world: Arc<MpiWorld>, dir: &std::path::Path) {
    let run = RunnerConfig {
        dir: dir.to_path_buf(),
        checkpoint_every: 0,
        seed: 1,
        progress: false,
    };
    let cfg = PpoConfig {
        steps_per_env: 16,
        ..Default::default()
    };
    let comm: Arc<dyn Collective> = world.clone();
    let result = Runner::new_on(env, cfg, PolicyConfig::default(), run, Some(comm))
        .and_then(|mut r| r.train(4));
    match result {
        Ok(()) => println!("rank {} finished", world.rank()),
        Err(e) => {
            eprintln!("error on rank {} of {}: {e}", world.rank(), world.size());
            world.abort(3);
        }
    }
}

#[test]
fn a_failing_rank_stops_every_rank_with_its_error() {
    if !is_child() {
        let start = Instant::now();
        let out = this_test_on_two_ranks("a_failing_rank_stops_every_rank_with_its_error");
        let all = text(&out);
        assert!(!out.status.success(), "the job must fail:\n{all}");
        assert!(all.contains("error on rank 1 of 2"), "{all}");
        // Pendulum refuses the NaN action rank 1's env was given.
        assert!(all.to_lowercase().contains("finite"), "{all}");
        assert!(
            !all.contains("rank 0 finished"),
            "rank 0 must not go on alone:\n{all}"
        );
        assert!(start.elapsed() < Duration::from_secs(120));
        return;
    }
    let world = Arc::new(MpiWorld::init().expect("MPI"));
    let dir = std::env::temp_dir().join(format!("pfg-mpi-fail-{}", std::process::id()));
    if world.rank() == 1 {
        // Every action row gets a NaN entry, which Pendulum rejects with an error.
        let faults = FaultOptions {
            nan_action: 1.0,
            push: 0.0,
            corrupt_observation: 0.0,
            ..Default::default()
        };
        let env = FaultInjector::new(Pendulum::new(8), faults).expect("faults");
        train_or_abort(env, world, &dir);
    } else {
        train_or_abort(Pendulum::new(8), world, &dir);
    }
}

/// `log.csv` without its timing columns.
fn log_without_timings(dir: &std::path::Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("log.csv")).expect("log.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !header[i].ends_with("_seconds"))
        .collect();
    text.lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}

#[test]
fn pfg_train_on_two_ranks_logs_once_records_the_count_and_resumes_exactly() {
    if is_child() {
        return;
    }
    let pfg = std::path::Path::new(env!("CARGO_BIN_EXE_pfg"));
    let root = std::env::temp_dir().join(format!("pfg-mpi-train-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (whole, split) = (root.join("whole"), root.join("split"));
    let args = |dir: &std::path::Path, iterations: usize| -> Vec<String> {
        [
            "train",
            "--config",
            "configs/pendulum.toml",
            "--set",
            "task.num_envs=4",
            "--set",
            "ppo.steps_per_env=64",
            "--set",
            "runner.checkpoint_every=2",
            "--set",
            "runner.progress=false",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([
            "--set".into(),
            format!("task.iterations={iterations}"),
            "--set".into(),
            format!("runner.dir={}", dir.display()),
        ])
        .collect()
    };
    let run = |a: Vec<String>| {
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        let out = mpirun(pfg, &refs, Duration::from_secs(300));
        assert!(out.status.success(), "{}", text(&out));
        out
    };
    run(args(&whole, 6));
    run(args(&split, 3));
    let mut resume = args(&split, 3);
    resume.push("--resume".into());
    let out = run(resume.clone());
    assert!(text(&out).contains("rank 1 of 2"), "{}", text(&out));
    // One log, of the global samples: 2 ranks × 4 envs × 64 steps per iteration.
    let log = log_without_timings(&whole);
    assert_eq!(log.len(), 7, "{log:?}");
    assert!(log[1].starts_with("0,512,"), "{}", log[1]);
    // The resumed run continues exactly.
    assert_eq!(log, log_without_timings(&split));
    let config = std::fs::read_to_string(whole.join("config.toml")).expect("config.toml");
    assert!(config.contains("ranks = 2"), "{config}");
    // One process may not continue a two-rank run.
    let one = Command::new(pfg)
        .args(&resume)
        .env_remove("OMPI_COMM_WORLD_SIZE")
        .output()
        .expect("pfg");
    let msg = String::from_utf8_lossy(&one.stderr);
    assert!(!one.status.success());
    assert!(msg.contains("task.ranks") || msg.contains("rank"), "{msg}");
    let _ = std::fs::remove_dir_all(&root);
}
