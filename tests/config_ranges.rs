//! The range table of `pfg::ranges`: every numeric field of the configuration has a range, every
//! range refuses a value outside it with an error naming the field, and the probes a new user
//! tried are refused before any work starts.

use pfg::config::TrainConfig;
use pfg::ranges::{Checker, FieldKind, check_train_config, every_section_on as everything_on};
use std::collections::BTreeSet;

/// The numeric fields (numbers and lists holding numbers) of a configuration.
fn numeric_leaves(cfg: &TrainConfig) -> BTreeSet<String> {
    let number = |v: &toml::Value| matches!(v, toml::Value::Integer(_) | toml::Value::Float(_));
    cfg.leaves()
        .unwrap()
        .into_iter()
        .filter(|(_, v)| match v {
            toml::Value::Array(a) => a.iter().any(number),
            v => number(v),
        })
        .map(|(k, _)| k)
        .collect()
}

fn shipped_configs() -> Vec<(String, TrainConfig)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let cfg =
                TrainConfig::load(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            out.push((path.display().to_string(), cfg));
        }
    }
    assert!(out.len() >= 5, "configs/ holds {} files", out.len());
    out
}

#[test]
fn every_numeric_field_has_a_range() {
    let mut configs = vec![
        TrainConfig::default(),
        everything_on(),
        pfg::ranges::robot_section_on(),
    ];
    configs.extend(shipped_configs().into_iter().map(|(_, c)| c));
    for cfg in &configs {
        let leaves = numeric_leaves(cfg);
        let mut c = Checker::new();
        check_train_config(cfg, &mut c);
        let checked: BTreeSet<String> = c.fields().iter().map(|f| f.path.clone()).collect();
        let missing: Vec<&String> = leaves.difference(&checked).collect();
        assert!(missing.is_empty(), "fields without a range: {missing:?}");
        // Nothing is checked under a path the file does not have (a typo in the table).
        let unknown: Vec<&String> = checked.difference(&leaves).collect();
        assert!(unknown.is_empty(), "ranges for unknown fields: {unknown:?}");
    }
}

#[test]
fn every_range_refuses_a_value_outside_it() {
    let base = everything_on();
    let text = base.to_toml().unwrap();
    let tree: toml::Table = toml::from_str(&text).unwrap();
    let mut c = Checker::new();
    check_train_config(&base, &mut c);
    let (mut refused, mut unbounded) = (0, Vec::new());
    for f in c.fields() {
        let (lo, hi) = (f.range.lo, f.range.hi);
        let bad: String = match f.kind {
            FieldKind::Integer if lo.is_finite() && lo >= 1.0 => format!("{}", lo as i64 - 1),
            FieldKind::Integer if hi.is_finite() => format!("{}", hi as i64 + 1),
            FieldKind::Integer => {
                unbounded.push(f.path.clone());
                continue;
            }
            FieldKind::Real if lo.is_finite() => {
                format!("{:?}", if f.range.lo_closed { lo - 1.0 } else { lo })
            }
            FieldKind::Real if hi.is_finite() => format!("{:?}", hi + 1.0),
            FieldKind::Real => "nan".into(),
        };
        // Lists get the bad value in every element, keeping their length.
        let mut node = toml::Value::Table(tree.clone());
        for k in f.path.split('.') {
            node = node.get(k).unwrap().clone();
        }
        let value = match node {
            toml::Value::Array(a) => format!("[{}]", vec![bad.as_str(); a.len()].join(", ")),
            _ => bad,
        };
        let assignment = format!("{}={value}", f.path);
        let err = TrainConfig::from_toml_str(&text, "test", std::slice::from_ref(&assignment))
            .err()
            .unwrap_or_else(|| panic!("{assignment} was accepted (range {})", f.range));
        let msg = err.to_string();
        assert!(
            msg.contains(&f.path) && msg.contains(&f.range.to_string()),
            "{assignment}: the error does not name the field and its range: {msg}"
        );
        refused += 1;
    }
    assert!(refused > 100, "only {refused} ranges probed");
    // Seeds, iteration counts and action indices that may be anything from 0 up.
    for p in &unbounded {
        assert!(
            [
                "seed",
                "reg_start",
                "reg_end",
                "ramp_iterations",
                "curriculum_iterations",
                "start_iteration",
                "end_iteration",
                "from_iteration",
                "checkpoint_every",
                // Action indices: bounded by the robot's action count, checked when the
                // learner is built (`std_ceiling_caps_only_its_dims_and_stops_their_gradient`).
                "std_ceiling.actions"
            ]
            .iter()
            .any(|s| p.ends_with(s)),
            "{p} has no bound"
        );
    }
}

#[test]
fn the_probes_of_a_new_user_are_refused_with_the_field_named() {
    let cases: [(&[&str], &str); 5] = [
        (&["ppo.learning_rate=-1.0"], "ppo.learning_rate = -1"),
        (&["ppo.learning_rate=nan"], "ppo.learning_rate = NaN"),
        (
            &[
                "task.num_envs=1",
                "ppo.steps_per_env=2",
                "ppo.minibatches=64",
            ],
            "ppo.minibatches = 64: more minibatches than the 2 samples",
        ),
        (
            &["env.sim.sim.dt=0.0"],
            "env.sim.sim.dt = 0: outside (0, 0.1]",
        ),
        (
            &["env.commands.vx=[1.0, -1.0]"],
            "env.commands.vx = [1.0, -1.0]: the low end exceeds the high end",
        ),
    ];
    for (sets, expected) in cases {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let err = TrainConfig::from_toml_str("", "probe", &sets)
            .unwrap_err()
            .to_string();
        assert!(err.contains(expected), "{sets:?}: {err}");
    }
    // Several bad fields are reported together.
    let sets = vec!["ppo.gamma=2.0".to_string(), "ppo.clip=0.0".to_string()];
    let err = TrainConfig::from_toml_str("", "probe", &sets)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("ppo.gamma = 2") && err.contains("ppo.clip = 0"),
        "{err}"
    );
}

#[test]
fn every_shipped_config_parses_and_validates() {
    for (path, cfg) in shipped_configs() {
        cfg.validate().unwrap_or_else(|e| panic!("{path}: {e}"));
    }
}
