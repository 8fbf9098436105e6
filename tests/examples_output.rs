//! Every example writes where its user points it, `runs/` by default: the default of each output
//! flag (`--out`, `--dir`) of `examples/*.rs` lies under `runs/`, so running an example never
//! writes over a committed figure in `results/` or into the working directory.

use std::path::PathBuf;

/// `(example, flag, default)` of every `#[arg(long, default_value = "…")]` whose field is named
/// `out` or `dir`.
fn output_defaults() -> Vec<(String, String, String)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples");
    let mut found = Vec::new();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "rs"))
        .collect();
    files.sort();
    for path in files {
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        for (k, l) in lines.iter().enumerate() {
            let Some(rest) = l.trim().strip_prefix("#[arg(long, default_value = \"") else {
                continue;
            };
            let default = rest.split('"').next().unwrap_or("").to_string();
            let field = lines
                .get(k + 1)
                .and_then(|n| n.trim().split(':').next())
                .unwrap_or("")
                .trim_start_matches("pub ")
                .to_string();
            if field == "out" || field == "dir" {
                let name = path.file_stem().unwrap().to_string_lossy().into_owned();
                found.push((name, field, default));
            }
        }
    }
    found
}

#[test]
fn every_example_output_defaults_to_runs() {
    let found = output_defaults();
    assert!(found.len() >= 7, "output flags found: {found:?}");
    for (example, flag, default) in &found {
        assert!(
            default.starts_with("runs/"),
            "examples/{example}.rs: --{flag} defaults to {default:?}, outside runs/"
        );
    }
    for want in [
        "sim_stand",
        "soft_feasibility",
        "figures",
        "command_planner",
        "ik_layer",
    ] {
        assert!(
            found.iter().any(|(e, _, _)| e == want),
            "{want} has no output flag"
        );
    }
}
