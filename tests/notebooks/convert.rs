//! evcxr notebooks as Rust: the code cells of an `.ipynb` file, and those cells turned into one
//! function of an ordinary program, so `cargo test` compiles and runs every notebook against the
//! crate (`tests/notebooks.rs`, generated and checked by `tests/notebook_codegen.rs`) and `examples/run_notebooks.rs` feeds the same cells to evcxr.
//!
//! The translation keeps a notebook's meaning for the cells this project writes: the cells run in
//! order in one scope (evcxr keeps every variable between cells), evcxr's commands (`:dep`,
//! `:opt`, any line that starts with `:`) are dropped, and a cell that ends in an expression
//! (evcxr shows its value) prints it with `{:?}` instead. A `:dep` on a crate that is not one of
//! pfg's dependencies is an error: the compiled program can only use those.

use std::fmt::Write as _;

/// The non-empty code cells of a notebook, in order, each its source joined into one string.
pub fn code_cells(text: &str, what: &str) -> Result<Vec<String>, String> {
    let nb: serde_json::Value =
        serde_json::from_str(text).map_err(|e| format!("{what}: not JSON: {e}"))?;
    let cells = nb["cells"]
        .as_array()
        .ok_or_else(|| format!("{what}: no 'cells' array"))?;
    let mut out = Vec::new();
    for (k, c) in cells.iter().enumerate() {
        if c["cell_type"] != "code" {
            continue;
        }
        let source = match &c["source"] {
            serde_json::Value::Array(lines) => lines
                .iter()
                .map(|l| {
                    l.as_str()
                        .ok_or_else(|| format!("{what}: cell {}: a source line is not text", k + 1))
                })
                .collect::<Result<String, String>>()?,
            serde_json::Value::String(s) => s.clone(),
            _ => return Err(format!("{what}: cell {}: no 'source'", k + 1)),
        };
        if !source.trim().is_empty() {
            out.push(source);
        }
    }
    Ok(out)
}

/// The crate named by an evcxr `:dep` line (`:dep candle-core = "0.11"` → `candle-core`).
fn dep_name(line: &str) -> Option<&str> {
    let rest = line.trim().strip_prefix(":dep")?.trim();
    let end = rest
        .find(|c: char| c == '=' || c.is_whitespace())
        .unwrap_or(rest.len());
    Some(&rest[..end])
}

/// The cell's code with its evcxr commands removed, and a trailing expression (no `;` or `}`
/// at the end) printed as evcxr would show it.
fn cell_body(cell: &str) -> String {
    let lines: Vec<&str> = cell
        .lines()
        .filter(|l| !l.trim_start().starts_with(':'))
        .collect();
    let mut body = lines.join("\n");
    let trimmed = body.trim_end();
    let last_line = trimmed.lines().last().unwrap_or("").trim();
    let is_expression = !trimmed.is_empty()
        && !trimmed.ends_with(';')
        && !trimmed.ends_with('}')
        && !last_line.starts_with("//");
    if is_expression {
        // The last line is the shown expression (the project's notebooks keep it on one line).
        let cut = trimmed.len() - trimmed.lines().last().unwrap_or("").len();
        let (head, expr) = trimmed.split_at(cut);
        body = format!("{head}println!(\"{{:?}}\", {});", expr.trim());
    }
    body
}

/// One notebook as a module `name` holding `pub fn run() -> Result<(), Box<dyn Error>>`, whose
/// body is the cells in order (each under a `// cell k` line). `dependencies` are the crates
/// the program can use (pfg's own dependencies and `pfg`); a `:dep` on another is an error.
pub fn notebook_module(
    name: &str,
    cells: &[String],
    dependencies: &[String],
) -> Result<String, String> {
    let mut out = String::new();
    let _ = writeln!(out, "#[rustfmt::skip]");
    let _ = writeln!(out, "#[allow(unused, clippy::all)]");
    let _ = writeln!(out, "pub mod {name} {{");
    let _ = writeln!(
        out,
        "pub fn run() -> Result<(), Box<dyn std::error::Error>> {{"
    );
    for (k, cell) in cells.iter().enumerate() {
        for line in cell.lines() {
            if let Some(dep) = dep_name(line)
                && !dependencies.iter().any(|d| d == dep)
            {
                return Err(format!(
                    "{name}: cell {}: `:dep {dep}` is not a dependency of pfg, so the compiled \
                     notebook cannot use it (add it to Cargo.toml or drop it)",
                    k + 1
                ));
            }
        }
        let _ = writeln!(out, "// cell {}", k + 1);
        let _ = writeln!(out, "{}", cell_body(cell));
    }
    let _ = writeln!(out, "Ok(())");
    let _ = writeln!(out, "}}");
    let _ = writeln!(out, "}}");
    Ok(out)
}

/// A module name for a notebook file stem (`05_training_logs` → `nb_05_training_logs`).
pub fn module_name(stem: &str) -> String {
    let clean: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    format!("nb_{clean}")
}

/// The dependency names of a `Cargo.toml` (`[dependencies]` only) and the crate itself.
pub fn crate_dependencies(cargo_toml: &str) -> Vec<String> {
    let mut deps = vec!["pfg".to_string()];
    let mut inside = false;
    for line in cargo_toml.lines() {
        let t = line.trim();
        if t.starts_with('[') {
            inside = t == "[dependencies]";
            continue;
        }
        if inside && let Some((name, _)) = t.split_once('=') {
            let name = name.trim();
            if !name.is_empty() && !name.starts_with('#') {
                deps.push(name.to_string());
            }
        }
    }
    deps
}

/// The whole generated file for `notebooks` (`(file stem, .ipynb text)`, in order): one module
/// per notebook and one `#[test]` per notebook that runs it through `runner` (a function of the
/// test crate taking the notebook's stem and its `run`).
pub fn generated_file(
    notebooks: &[(String, String)],
    dependencies: &[String],
    runner: &str,
) -> Result<String, String> {
    let mut out = String::new();
    out.push_str(
        "// @generated from notebooks/*.ipynb by tests/notebooks/convert.rs: do not edit.\n\
         // Regenerate after changing a notebook:\n\
         //     PFG_BLESS_NOTEBOOKS=1 cargo test --release --test notebook_codegen\n\n",
    );
    for (k, (stem, text)) in notebooks.iter().enumerate() {
        if k > 0 {
            let _ = writeln!(out);
        }
        let cells = code_cells(text, stem)?;
        let module = module_name(stem);
        out.push_str(&notebook_module(&module, &cells, dependencies)?);
        let _ = writeln!(out);
        let _ = writeln!(out, "#[test]");
        let _ = writeln!(out, "fn {module}_runs() {{");
        let _ = writeln!(out, "    {runner}({stem:?}, {module}::run);");
        let _ = writeln!(out, "}}");
    }
    Ok(out)
}
