//! Robustness of the loaders on stable Rust: arbitrary and mutated URDF text, TOML configs and
//! checkpoint bytes must give `Ok` or an error, never a panic. A few hundred cases each in the
//! normal run; `cargo test --release --test fuzz_loaders -- --ignored` runs 10 000 each and prints
//! the counts. The hand-made bad files of `tests/bad_inputs/` must all be refused.

use pfg::config::TrainConfig;
use pfg::kinematics::RobotModel;
use pfg::rl::envs::Pendulum;
use pfg::rl::{Runner, RunnerConfig, VecEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

const SEED_URDF: &str = include_str!("bad_inputs/seed.urdf");
const SEED_TOML: &str = include_str!("../configs/aac_pfg_soft.toml");

/// One random edit of `text`: delete, duplicate or replace a span, or insert bytes that matter to
/// the format (tags, quotes, digits, signs, brackets).
fn mutate(text: &str, rng: &mut ChaCha8Rng) -> String {
    let mut b: Vec<u8> = text.as_bytes().to_vec();
    let pieces: [&[u8]; 14] = [
        b"<",
        b">",
        b"\"",
        b"/>",
        b"=",
        b"-",
        b"1e309",
        b"nan",
        b"[",
        b"]",
        b"0",
        b"\n",
        b"<joint",
        b" type=\"x\"",
    ];
    for _ in 0..rng.random_range(1..6) {
        if b.is_empty() {
            b.extend_from_slice(pieces[rng.random_range(0..pieces.len())]);
            continue;
        }
        let i = rng.random_range(0..b.len());
        let j = (i + rng.random_range(0..40)).min(b.len());
        match rng.random_range(0..4) {
            0 => {
                b.drain(i..j);
            }
            1 => {
                let span = b[i..j].to_vec();
                b.splice(i..i, span);
            }
            2 => {
                let p = pieces[rng.random_range(0..pieces.len())];
                b.splice(i..j, p.iter().copied());
            }
            _ => b[i] = rng.random(),
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

fn random_text(rng: &mut ChaCha8Rng) -> String {
    let n = rng.random_range(0..200);
    (0..n)
        .map(|_| {
            let c: u8 = rng.random_range(0..96);
            (c + 32) as char
        })
        .collect()
}

/// Runs `f` on `cases` inputs; returns (ok, err) counts and panics with the input that panicked.
fn fuzz(
    cases: usize,
    seed: u64,
    input: impl Fn(&mut ChaCha8Rng) -> String,
    f: impl Fn(&str) -> bool,
) -> (usize, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut ok, mut err) = (0, 0);
    for _ in 0..cases {
        let text = input(&mut rng);
        match catch_unwind(AssertUnwindSafe(|| f(&text))) {
            Ok(true) => ok += 1,
            Ok(false) => err += 1,
            Err(_) => panic!("the loader panicked on:\n{text}"),
        }
    }
    (ok, err)
}

fn urdf_cases(cases: usize) -> (usize, usize) {
    fuzz(
        cases,
        1,
        |rng| {
            if rng.random_bool(0.8) {
                mutate(SEED_URDF, rng)
            } else {
                random_text(rng)
            }
        },
        |t| match RobotModel::from_urdf_str(t, "fuzz") {
            Ok(m) => {
                // A model that loads must also survive the chain and simulator builders.
                let _ = pfg::kinematics::Chain::from_model(&m, "base", "tip");
                let _ = pfg::sim::SimRobot::new(&m, &pfg::sim::RobotOptions::default());
                true
            }
            Err(_) => false,
        },
    )
}

fn toml_cases(cases: usize) -> (usize, usize) {
    fuzz(
        cases,
        2,
        |rng| {
            if rng.random_bool(0.8) {
                mutate(SEED_TOML, rng)
            } else {
                random_text(rng)
            }
        },
        |t| TrainConfig::from_toml_str(t, "fuzz", &[]).is_ok(),
    )
}

/// A small checkpoint to corrupt.
fn checkpoint_dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("pfg-fuzz-ckpt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let cfg = pfg::rl::PpoConfig {
        steps_per_env: 8,
        epochs: 1,
        minibatches: 1,
        ..Default::default()
    };
    let pol = pfg::rl::PolicyConfig {
        actor_hidden: vec![4],
        critic_hidden: vec![4],
        ..Default::default()
    };
    let rc = RunnerConfig {
        dir: d.clone(),
        checkpoint_every: 0,
        seed: 1,
        progress: false,
    };
    let mut r = Runner::new(Pendulum::new(2), cfg, pol, rc).unwrap();
    r.train(1).unwrap();
    d
}

fn checkpoint_cases(cases: usize) -> (usize, usize) {
    let good = checkpoint_dir();
    let json = std::fs::read(good.join("checkpoint.json")).unwrap();
    let meta: serde_json::Value = serde_json::from_slice(&json).unwrap();
    let tensors_name = meta["tensors"].as_str().unwrap().to_string();
    let tensors = std::fs::read(good.join(&tensors_name)).unwrap();
    let work = good.with_extension("work");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut ok, mut err) = (0, 0);
    for k in 0..cases {
        let _ = std::fs::remove_dir_all(&work);
        std::fs::create_dir_all(&work).unwrap();
        // Corrupt the tensors (bytes flipped, truncated) or the JSON (text mutations).
        let mut t = tensors.clone();
        let mut j = String::from_utf8_lossy(&json).into_owned();
        if k % 2 == 0 {
            for _ in 0..rng.random_range(1..8) {
                let i = rng.random_range(0..t.len());
                t[i] = rng.random();
            }
            if rng.random_bool(0.3) {
                t.truncate(rng.random_range(0..t.len()));
            }
        } else {
            j = mutate(&j, &mut rng);
        }
        std::fs::write(work.join(&tensors_name), &t).unwrap();
        std::fs::write(work.join("checkpoint.json"), &j).unwrap();
        let res = catch_unwind(AssertUnwindSafe(|| {
            let a = Runner::resume(&work, Pendulum::new(2)).is_ok();
            let b = pfg::rl::load_run(&work, Pendulum::new(2).spec()).is_ok();
            a && b
        }));
        match res {
            Ok(true) => ok += 1,
            Ok(false) => err += 1,
            Err(_) => panic!("a corrupted checkpoint panicked the loader (case {k})"),
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    let _ = std::fs::remove_dir_all(&good);
    (ok, err)
}

#[test]
fn loaders_do_not_panic_on_mutated_input() {
    let (u, t, c) = (urdf_cases(300), toml_cases(300), checkpoint_cases(100));
    // Most mutations break the input; some leave it valid: both paths are exercised.
    assert!(u.1 > 0 && t.1 > 0 && c.1 > 0, "{u:?} {t:?} {c:?}");
    assert!(u.0 > 0 && t.0 > 0, "{u:?} {t:?}");
}

#[test]
#[ignore = "10 000 cases per loader; run with --ignored"]
fn loaders_do_not_panic_on_ten_thousand_inputs_each() {
    let u = urdf_cases(10_000);
    let t = toml_cases(10_000);
    let c = checkpoint_cases(10_000);
    println!(
        "URDF: {} loaded, {} refused; TOML: {} loaded, {} refused; checkpoints: {} loaded, {} refused",
        u.0, u.1, t.0, t.1, c.0, c.1
    );
}

#[test]
fn the_hand_made_bad_files_are_refused_with_their_name() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad_inputs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if name == "seed.urdf" {
            continue;
        }
        let e = match p.extension().and_then(|e| e.to_str()) {
            Some("urdf") => RobotModel::from_urdf_file(&p).err().map(|e| e.to_string()),
            Some("toml") => TrainConfig::load(&p, &[]).err().map(|e| e.to_string()),
            _ => continue,
        };
        let e = e.unwrap_or_else(|| panic!("{name} was accepted"));
        assert!(
            e.contains(&name),
            "{name}: the error does not name the file: {e}"
        );
        n += 1;
    }
    assert!(n >= 8, "{n} bad files");
}
