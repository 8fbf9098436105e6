//! Typed configuration: TOML round trip, unknown fields named, overrides, the shipped files, and
//! the `pfg train` command end to end on a tiny run.

use pfg::config::TrainConfig;

#[test]
fn default_config_round_trips_through_toml() {
    let d = TrainConfig::default();
    let back = TrainConfig::from_toml_str(&d.to_toml().unwrap(), "<round trip>", &[]).unwrap();
    assert_eq!(back, d);
}

#[test]
fn unknown_fields_are_errors_naming_the_field() {
    let e = TrainConfig::from_toml_str("[ppo]\ngama = 0.9\n", "bad.toml", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("gama") && e.contains("bad.toml"), "{e}");
    let e = TrainConfig::from_toml_str("[polcy]\n", "bad.toml", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("polcy"), "{e}");
    let e = TrainConfig::from_toml_str("[ppo]\ngamma = \"high\"\n", "bad.toml", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("gamma") || e.contains("invalid type"), "{e}");
}

#[test]
fn overrides_apply_and_are_validated() {
    let c = TrainConfig::from_toml_str(
        "",
        "<none>",
        &[
            "ppo.gamma=0.5".into(),
            "policy.actor_hidden=[8, 8]".into(),
            "runner.dir=runs/x".into(),
        ],
    )
    .unwrap();
    assert_eq!(c.ppo.gamma, 0.5);
    assert_eq!(c.policy.actor_hidden, vec![8, 8]);
    assert_eq!(c.runner.dir, std::path::PathBuf::from("runs/x"));
    assert!(
        TrainConfig::from_toml_str("", "<none>", &["ppo.gammma=0.5".into()])
            .unwrap_err()
            .to_string()
            .contains("gammma")
    );
    assert!(TrainConfig::from_toml_str("", "<none>", &["no_equals_sign".into()]).is_err());
    assert!(TrainConfig::from_toml_str("", "<none>", &["policy.min_std=0".into()]).is_err());
}

/// Every file in configs/ (read from the directory) parses, round-trips through TOML, and
/// builds its environment and learner (so e.g. advantage mixing names streams the env has).
#[test]
fn a_learning_rate_rule_needs_only_its_kind_and_what_differs() {
    use pfg::rl::LrSchedule;
    // An override of one field beside the kind: the others keep rsl_rl's values.
    let sets = [
        "ppo.schedule.kind=\"adaptive\"".to_string(),
        "ppo.schedule.kl_target=0.02".to_string(),
    ];
    let cfg = TrainConfig::from_toml_str("", "lr.toml", &sets).unwrap();
    assert_eq!(
        cfg.ppo.schedule,
        LrSchedule::Adaptive {
            kl_target: 0.02,
            factor: 1.5,
            min: 1e-5,
            max: 1e-2,
            late: None
        }
    );
    assert_eq!(
        TrainConfig::default().ppo.schedule,
        LrSchedule::Adaptive {
            kl_target: 0.01,
            factor: 1.5,
            min: 1e-5,
            max: 1e-2,
            late: None
        }
    );
    // Without the kind the error names it and the table.
    let e = TrainConfig::from_toml_str("[ppo.schedule]\nkl_target = 0.02\n", "lr.toml", &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("kind") && e.contains("ppo.schedule"), "{e}");
    // A fixed rate takes no adaptive field.
    let e = TrainConfig::from_toml_str(
        "[ppo.schedule]\nkind = \"fixed\"\nkl_target = 0.02\n",
        "lr.toml",
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("kl_target"), "{e}");
}

#[test]
fn a_command_curriculum_that_ends_before_it_starts_is_an_error() {
    let text =
        "[env.commands.curriculum]\nenabled = true\nstart_iteration = 300\nend_iteration = 100\n";
    let e = TrainConfig::from_toml_str(text, "cur.toml", &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("env.commands.curriculum.end_iteration") && e.contains("start_iteration"),
        "{e}"
    );
    let e = TrainConfig::from_toml_str(
        text,
        "cur.toml",
        &["env.commands.curriculum.vx=[1.0, -1.0]".into()],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("env.commands.curriculum.vx"), "{e}");
    let e = TrainConfig::from_toml_str(
        "[env.commands.curriculum]\nenable = true\n",
        "cur.toml",
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("enable"), "{e}");
    let ok = TrainConfig::from_toml_str(
        "[env.commands.curriculum]\nenabled = true\nstart_iteration = 100\nend_iteration = 100\n",
        "cur.toml",
        &[],
    )
    .unwrap();
    assert!(ok.env.commands.curriculum.enabled);
}

#[test]
fn shipped_configs_parse() {
    use pfg::config::TaskName;
    use pfg::rl::{Ppo, VecEnv};
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut parsed = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if !path.is_file() {
            continue;
        }
        let c = TrainConfig::load(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let back = TrainConfig::from_toml_str(&c.to_toml().unwrap(), "<round trip>", &[]).unwrap();
        assert_eq!(back, c, "{}", path.display());
        let built = match c.task.name {
            TaskName::Pendulum => {
                let env = pfg::rl::envs::Pendulum::new(1);
                Ppo::new(c.ppo.clone(), &c.policy, env.spec(), 0).map(|_| ())
            }
            TaskName::LocoManip => pfg::task::LocoManip::new(c.env.clone(), 1)
                .and_then(|env| Ppo::new(c.ppo.clone(), &c.policy, env.spec(), 0).map(|_| ())),
        };
        built.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        parsed.push(path);
    }
    assert!(!parsed.is_empty(), "no files in {}", dir.display());
    let p = dir.join("pendulum.toml");
    assert!(parsed.contains(&p));
    let c = TrainConfig::load(&p, &[]).unwrap();
    assert_eq!(c.ppo.gamma, 0.9);
    assert!(
        TrainConfig::load(std::path::Path::new("/nonexistent.toml"), &[])
            .unwrap_err()
            .to_string()
            .contains("/nonexistent.toml")
    );
}

#[test]
fn pfg_train_runs_logs_checkpoints_and_resumes() {
    let dir = std::env::temp_dir().join(format!("pfg-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let set = |extra: &[&str]| {
        let mut args = vec!["train".to_string()];
        for s in [
            "task.num_envs=2",
            "task.iterations=2",
            "ppo.steps_per_env=8",
            "ppo.epochs=1",
            "ppo.minibatches=2",
            "policy.actor_hidden=[8]",
            "policy.critic_hidden=[8]",
            "runner.progress=false",
        ] {
            args.push("--set".into());
            args.push(s.into());
        }
        args.push("--set".into());
        args.push(format!("runner.dir=\"{}\"", dir.display()));
        args.extend(extra.iter().map(|s| s.to_string()));
        std::process::Command::new(env!("CARGO_BIN_EXE_pfg"))
            .args(args)
            .output()
            .unwrap()
    };
    let out = set(&[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "log.csv",
        "checkpoint.json",
        "checkpoint-000001.safetensors",
        "config.toml",
        "learning_curve.png",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let out = set(&["--resume"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("log.csv"))
            .unwrap()
            .lines()
            .count(),
        5
    ); // header + 2 + 2
    // Resume tells the truth: an override that would change the learner is an error naming the
    // field and both values, and config.toml stays the run's; one that may change is applied
    // and recorded.
    let saved = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let out = set(&[
        "--resume",
        "--set",
        "ppo.learning_rate=0.5",
        "--set",
        "ppo.epochs=3",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "a changed learning rate was accepted on resume"
    );
    assert!(
        err.contains("ppo.learning_rate = 0.001 in the run, 0.5 requested")
            && err.contains("ppo.epochs = 1 in the run, 3 requested"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("config.toml")).unwrap(),
        saved
    );
    let out = set(&[
        "--resume",
        "--set",
        "task.iterations=1",
        "--set",
        "runner.checkpoint_every=1",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let now = TrainConfig::load(&dir.join("config.toml"), &[]).unwrap();
    let before = TrainConfig::from_toml_str(&saved, "saved", &[]).unwrap();
    let diff: Vec<String> = before
        .differences(&now)
        .unwrap()
        .into_iter()
        .map(|d| d.path)
        .collect();
    assert_eq!(diff, ["runner.checkpoint_every", "task.iterations"]);
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_pfg"))
        .args(["train", "--set", "ppo.gama=1"])
        .output()
        .unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("gama"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The potential-based shaping's γ must be the learner's: a config whose
/// `env.soft_feasibility.gamma` differs from `ppo.gamma` under `reward = "potential"` is refused
/// naming both fields; the same γ, or another γ with the shaping off, loads.
#[test]
fn potential_shaping_with_another_discount_than_ppo_is_refused() {
    let sets = |soft_gamma: &str, ppo_gamma: &str, form: &str| -> Vec<String> {
        vec![
            format!("env.soft_feasibility.reward=\"{form}\""),
            format!("env.soft_feasibility.gamma={soft_gamma}"),
            format!("ppo.gamma={ppo_gamma}"),
        ]
    };
    let e = TrainConfig::from_toml_str("", "shaping.toml", &sets("0.99", "0.995", "potential"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("env.soft_feasibility.gamma = 0.99")
            && e.contains("ppo.gamma = 0.995")
            && e.contains("shaping.toml"),
        "{e}"
    );
    let same = TrainConfig::from_toml_str("", "s.toml", &sets("0.995", "0.995", "potential"));
    assert_eq!(same.unwrap().env.soft_feasibility.gamma, 0.995);
    assert!(TrainConfig::from_toml_str("", "s.toml", &sets("0.9", "0.995", "plain")).is_ok());
}

/// The gated and the scheduled command curricula are one or the other; the gate's fields have
/// ranges.
#[test]
fn gated_and_scheduled_command_curricula_together_are_refused() {
    let both = [
        "env.commands.gated.enabled=true".to_string(),
        "env.commands.curriculum.enabled=true".to_string(),
    ];
    let e = TrainConfig::from_toml_str("", "both.toml", &both)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("env.commands.gated and env.commands.curriculum"),
        "{e}"
    );
    let e = TrainConfig::from_toml_str("", "g.toml", &["env.commands.gated.threshold=1.5".into()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("env.commands.gated.threshold"), "{e}");
    let ok = TrainConfig::from_toml_str("", "g.toml", &["env.commands.gated.enabled=true".into()]);
    assert!(ok.unwrap().env.commands.gated.enabled);
}
