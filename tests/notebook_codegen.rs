//! The generated notebook code (`tests/notebooks/generated.rs`, run by `tests/notebooks.rs`) is
//! the code of `notebooks/*.ipynb`, and the translation itself on hand cases. Regenerate with
//! `PFG_BLESS_NOTEBOOKS=1 cargo test --release --test notebook_codegen`.

#[path = "notebooks/convert.rs"]
mod convert;

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn notebooks() -> Vec<(String, String)> {
    let dir = root().join("notebooks");
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "ipynb"))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| {
            let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
            (stem, std::fs::read_to_string(p).unwrap())
        })
        .collect()
}

fn dependencies() -> Vec<String> {
    convert::crate_dependencies(&std::fs::read_to_string(root().join("Cargo.toml")).unwrap())
}

#[test]
fn generated_code_matches_the_notebooks() {
    let want = convert::generated_file(&notebooks(), &dependencies(), "super::run_notebook")
        .unwrap_or_else(|e| panic!("{e}"));
    let path = root().join("tests/notebooks/generated.rs");
    if std::env::var_os("PFG_BLESS_NOTEBOOKS").is_some() {
        std::fs::write(&path, &want).unwrap();
        return;
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "{} is not the code of notebooks/*.ipynb: a notebook changed since it was generated; \
         regenerate it with `PFG_BLESS_NOTEBOOKS=1 cargo test --release --test notebook_codegen`",
        path.display()
    );
}

#[test]
fn every_notebook_has_a_generated_test() {
    let generated = std::fs::read_to_string(root().join("tests/notebooks/generated.rs")).unwrap();
    let nbs = notebooks();
    assert!(nbs.len() >= 5, "the five notebooks are there");
    for (stem, _) in &nbs {
        let test = format!("fn {}_runs()", convert::module_name(stem));
        assert!(generated.contains(&test), "{stem} has no test `{test}`");
    }
}

fn nb(cells: &[&str]) -> String {
    let cells: Vec<serde_json::Value> = cells
        .iter()
        .map(|c| serde_json::json!({"cell_type": "code", "source": c.split_inclusive('\n').collect::<Vec<_>>()}))
        .chain([serde_json::json!({"cell_type": "markdown", "source": ["# not code"]})])
        .collect();
    serde_json::json!({ "cells": cells }).to_string()
}

#[test]
fn cells_become_one_function_with_commands_dropped_and_the_last_value_printed() {
    let text = nb(&[
        ":opt 2\n:dep pfg = { path = \"..\" }\n:dep rand = \"0.9\"\n",
        "let x = 2 + 3;\n",
        "let y = x * 2;\ny",
        "   ",
    ]);
    let cells = convert::code_cells(&text, "hand").unwrap();
    assert_eq!(
        cells.len(),
        3,
        "the blank cell and the markdown cell are not code"
    );
    let deps = vec!["pfg".to_string(), "rand".to_string()];
    let module = convert::notebook_module("nb_hand", &cells, &deps).unwrap();
    assert!(!module.contains(":dep") && !module.contains(":opt"));
    assert!(module.contains("let x = 2 + 3;\n"));
    assert!(module.contains("let y = x * 2;\nprintln!(\"{:?}\", y);"));
    let cell3 = module.find("// cell 3").unwrap();
    assert!(module.find("// cell 2").unwrap() < cell3);
    assert!(module.trim_end().ends_with("Ok(())\n}\n}"));
}

#[test]
fn a_dep_that_is_not_a_dependency_is_refused_by_name() {
    let text = nb(&[":dep polars = \"0.40\"\n", "let a = 1;\n"]);
    let cells = convert::code_cells(&text, "hand").unwrap();
    let err = convert::notebook_module("nb_hand", &cells, &["pfg".into()]).unwrap_err();
    assert!(
        err.contains("`:dep polars`") && err.contains("cell 1"),
        "{err}"
    );
}

#[test]
fn malformed_notebooks_are_named() {
    let err = convert::code_cells("{not json", "bad.ipynb").unwrap_err();
    assert!(err.starts_with("bad.ipynb: not JSON"), "{err}");
    let err = convert::code_cells("{\"metadata\": {}}", "empty.ipynb").unwrap_err();
    assert!(err.contains("no 'cells' array"), "{err}");
}

#[test]
fn the_crate_dependencies_are_read_from_the_manifest() {
    let deps = dependencies();
    for d in ["pfg", "rand", "rand_chacha", "candle-core", "nalgebra"] {
        assert!(deps.iter().any(|x| x == d), "{d} in {deps:?}");
    }
    assert!(
        !deps.iter().any(|x| x == "criterion"),
        "dev-dependencies are not the notebooks'"
    );
    assert!(Path::new(&root().join("Cargo.toml")).exists());
}
