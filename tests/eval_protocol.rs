//! The evaluation protocol: its options refused before any work when they cannot give a
//! result, the conditions of each protocol, the report files named by protocol, and what a
//! report on file stops from being replaced.

use pfg::task::{EvalOptions, EvalProtocol, LocoManipConfig};
use pfg::workflow::{EvalOutput, Held, Trained};

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("pfg-eval-protocol-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn options_that_cannot_give_a_result_are_refused_by_name() {
    assert!(EvalOptions::default().validate().is_ok());
    let cases: [(EvalOptions, &str); 6] = [
        (
            EvalOptions {
                targets: 0,
                ..Default::default()
            },
            "targets = 0",
        ),
        (
            EvalOptions {
                commands: 0,
                ..Default::default()
            },
            "commands = 0",
        ),
        (
            EvalOptions {
                command_range: f64::NAN,
                ..Default::default()
            },
            "command_range = NaN",
        ),
        (
            EvalOptions {
                target_duration_s: 0.0,
                ..Default::default()
            },
            "target_duration_s = 0",
        ),
        (
            EvalOptions {
                target_hold_s: -1.0,
                ..Default::default()
            },
            "target_hold_s = -1",
        ),
        (
            EvalOptions {
                measure_s: 4.0,
                ..Default::default()
            },
            "measure_s = 4 is longer",
        ),
    ];
    for (o, want) in cases {
        let e = o.validate().unwrap_err().to_string();
        assert!(
            e.contains(want) && e.contains("evaluation options"),
            "{want}: {e}"
        );
    }
    // Each half checks only what it uses.
    let no_targets = EvalOptions {
        targets: 0,
        ..Default::default()
    };
    assert!(no_targets.validate_velocity().is_ok() && no_targets.validate_pose().is_err());
}

#[test]
fn the_nominal_protocol_turns_off_randomization_perturbations_noise_and_latency() {
    let trained = LocoManipConfig::default();
    assert!(trained.sim.randomization.enabled && trained.sim.perturbation.enabled);
    assert!(trained.noise.enabled && trained.latency_steps == [0, 1]);
    let r = EvalProtocol::Randomized.env_config(&trained);
    assert!(r.sim.randomization.enabled && r.sim.perturbation.enabled && r.noise.enabled);
    assert_eq!(r.latency_steps, trained.latency_steps);
    let n = EvalProtocol::Nominal.env_config(&trained);
    assert!(!n.sim.randomization.enabled && !n.sim.perturbation.enabled && !n.noise.enabled);
    assert_eq!(n.latency_steps, [0, 0]);
    // Both: no time-outs and no command resampling within a round; the rest as trained.
    for e in [&r, &n] {
        assert!(e.episode_length_s >= 1e6 && e.commands.resample_s > 1e6);
        assert_eq!(e.rewards, trained.rewards);
        assert_eq!(e.sim.reset_noise, trained.sim.reset_noise);
    }
    assert_eq!(
        "nominal".parse::<EvalProtocol>().unwrap(),
        EvalProtocol::Nominal
    );
    let e = "exact".parse::<EvalProtocol>().unwrap_err().to_string();
    assert!(e.contains("`exact`") && e.contains("randomized"), "{e}");
}

#[test]
fn report_files_are_named_by_protocol_and_the_paper_protocol_keeps_eval() {
    let paper = EvalOptions::default();
    assert!(paper.is_paper_protocol());
    assert_eq!(paper.file_stem(), "eval");
    let small = EvalOptions {
        targets: 256,
        commands: 64,
        ..Default::default()
    };
    assert_eq!(small.file_stem(), "eval_randomized_256t_64c_seed2024");
    let nominal = EvalOptions {
        protocol: EvalProtocol::Nominal,
        ..Default::default()
    };
    assert_eq!(nominal.file_stem(), "eval_nominal_5000t_1000c_seed2024");
    let seeded = EvalOptions {
        seed: 7,
        ..Default::default()
    };
    assert_eq!(seeded.file_stem(), "eval_randomized_5000t_1000c_seed7");
    let timed = EvalOptions {
        command_s: 4.0,
        ..Default::default()
    };
    assert_eq!(
        timed.file_stem(),
        "eval_randomized_5000t_1000c_seed2024_custom"
    );
    let out = EvalOutput::new("runs/x");
    assert_eq!(
        out.json_path(&paper),
        std::path::Path::new("runs/x/eval.json")
    );
    assert_eq!(
        out.workspace_map_path(&nominal),
        std::path::Path::new("runs/x/eval_nominal_5000t_1000c_seed2024_workspace_map.png")
    );
    assert_eq!(
        out.workspace_map_path(&paper),
        std::path::Path::new("runs/x/workspace_map.png")
    );
}

/// Reports written before the protocol field read as the randomized protocol (which they were).
#[test]
fn options_on_file_without_a_protocol_read_as_randomized() {
    let o: EvalOptions = serde_json::from_str(r#"{"targets": 8, "commands": 4}"#).unwrap();
    assert_eq!(o.protocol, EvalProtocol::Randomized);
    assert_eq!(o.seed, 2024);
}

const T10: Trained = Trained {
    iterations: 10,
    env_steps: 100,
};

/// The committed AAC+PFG report (written before the env count was recorded) as the file on
/// hand: a look of the same options at its checkpoint is refused until its env count is known,
/// then accepted as the same evaluation; another checkpoint at the same iterations (other env
/// steps) is refused.
#[test]
fn a_report_on_file_is_replaced_only_by_the_same_evaluation() {
    let dir = temp_dir("same");
    let committed =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("results/aac_pfg/eval.json");
    let text = std::fs::read_to_string(committed).unwrap();
    let mut reports: Vec<serde_json::Value> = serde_json::from_str(&text).unwrap();
    let options: EvalOptions = serde_json::from_value(reports[0]["options"].clone()).unwrap();
    let trained = Trained {
        iterations: reports[0]["iterations"].as_u64().unwrap() as usize,
        env_steps: reports[0]["env_steps"].as_u64().unwrap() as usize,
    };
    let out = EvalOutput::new(&dir);
    let path = out.json_path(&options);
    std::fs::write(&path, &text).unwrap();
    let e = out.check(&options, trained, 256).unwrap_err().to_string();
    assert!(e.contains("env count is not recorded"), "{e}");
    reports[0]["eval_envs"] = serde_json::json!(256);
    std::fs::write(&path, serde_json::to_string(&reports).unwrap()).unwrap();
    assert_eq!(out.check(&options, trained, 256).unwrap(), Held::Same);
    let other = Trained {
        env_steps: trained.env_steps + 1,
        ..trained
    };
    let e = out.check(&options, other, 256).unwrap_err().to_string();
    assert!(e.contains("env steps") && e.contains("--overwrite"), "{e}");
    let e = out.check(&options, trained, 64).unwrap_err().to_string();
    assert!(e.contains("evaluated on 256 envs"), "{e}");
    let mut forced = out.clone();
    forced.overwrite = true;
    assert_eq!(forced.check(&options, other, 256).unwrap(), Held::Other);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_file_that_is_not_a_report_is_not_replaced_without_overwrite() {
    let dir = temp_dir("not-a-report");
    let options = EvalOptions {
        targets: 8,
        commands: 4,
        ..Default::default()
    };
    let mut out = EvalOutput::new(&dir);
    assert_eq!(out.check(&options, T10, 4).unwrap(), Held::Nothing);
    let path = out.json_path(&options);
    std::fs::write(&path, "{\"notes\": \"mine\"}").unwrap();
    let e = out.check(&options, T10, 4).unwrap_err();
    assert!(matches!(e, pfg::Error::WouldOverwrite { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("not one run's evaluation report") && msg.contains("--overwrite"),
        "{msg}"
    );
    out.overwrite = true;
    assert!(out.check(&options, T10, 4).is_ok());
    let _ = std::fs::remove_dir_all(dir);
}
