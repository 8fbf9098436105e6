//! Executes evcxr notebooks headless, cell by cell, and stops at the first failing cell.
//!
//! ```text
//! cargo run --release --example run_notebooks -- notebooks/*.ipynb
//! ```
//!
//! (`notebooks/run_all.sh` does this from the right folder and installs `evcxr_repl` first when
//! it is missing.) Each notebook runs in a fresh `evcxr --disable-readline --ide-mode` process
//! started in the notebook's folder; every code cell is sent as one input (lines joined by
//! U+2028, which evcxr turns back into newlines), its output is echoed, and evcxr's success
//! (U+0091) or failure (U+0092) marker decides whether to go on. Exit status 1 names the
//! notebook and cell that failed. evcxr builds in `target/evcxr` (or `$EVCXR_TMPDIR`), kept
//! between notebooks and runs. The same cells, compiled as a program, run in seconds under
//! `cargo test --release --test notebooks` (`tests/notebooks.rs`).

use std::io::{Read, Write};
use std::process::{Command, Stdio};

/// The notebook parser `cargo test` uses too (`tests/notebooks.rs` compiles the same cells).
#[path = "../tests/notebooks/convert.rs"]
#[allow(dead_code)]
mod convert;

fn code_cells(path: &std::path::Path) -> Result<Vec<String>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    convert::code_cells(&text, &path.display().to_string())
}

fn run_notebook(path: &std::path::Path) -> Result<(), String> {
    let cells = code_cells(path)?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    // One build folder for every notebook and run, so the crate and its dependencies are
    // compiled once (evcxr otherwise builds in a fresh temporary folder each session).
    let build = std::env::var_os("EVCXR_TMPDIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/evcxr")
        });
    std::fs::create_dir_all(&build).map_err(|e| format!("{}: {e}", build.display()))?;
    let mut child = Command::new("evcxr")
        .args(["--disable-readline", "--ide-mode"])
        .env("EVCXR_TMPDIR", &build)
        .current_dir(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| {
            format!("cannot start evcxr ({e}); install it with `cargo install evcxr_repl --locked`")
        })?;
    let mut stdin = child.stdin.take().ok_or("no stdin")?;
    let mut stdout = std::io::BufReader::new(child.stdout.take().ok_or("no stdout")?);
    for (k, cell) in cells.iter().enumerate() {
        println!("--- {} cell {} ---", path.display(), k + 1);
        let line = cell.trim_end().replace('\n', "\u{2028}");
        writeln!(stdin, "{line}").map_err(|e| e.to_string())?;
        stdin.flush().map_err(|e| e.to_string())?;
        // Read until evcxr's success or failure marker.
        let mut buf = Vec::new();
        let ok = loop {
            let mut byte = [0u8; 1];
            match stdout.read(&mut byte) {
                Ok(0) => break None,
                Ok(_) => buf.push(byte[0]),
                Err(e) => return Err(e.to_string()),
            }
            let s = String::from_utf8_lossy(&buf);
            if s.ends_with('\u{0091}') {
                break Some(true);
            }
            if s.ends_with('\u{0092}') {
                break Some(false);
            }
        };
        let text = String::from_utf8_lossy(&buf);
        for l in text.lines() {
            // Inline images are base64 blobs; show their size instead.
            if l.len() > 200 && !l.contains(' ') {
                println!("[{} bytes of inline image data]", l.len());
            } else {
                println!("{}", l.trim_end_matches(['\u{0091}', '\u{0092}']));
            }
        }
        match ok {
            Some(true) => {}
            Some(false) => {
                let _ = child.kill();
                return Err(format!("{}: cell {} failed", path.display(), k + 1));
            }
            None => {
                return Err(format!(
                    "{}: evcxr exited during cell {}",
                    path.display(),
                    k + 1
                ));
            }
        }
    }
    drop(stdin);
    let _ = child.wait();
    Ok(())
}

fn main() {
    let paths: Vec<std::path::PathBuf> = std::env::args().skip(1).map(Into::into).collect();
    if paths.is_empty() {
        eprintln!("usage: run_notebooks NOTEBOOK.ipynb ...");
        std::process::exit(2);
    }
    for p in &paths {
        let started = std::time::Instant::now();
        if let Err(e) = run_notebook(p) {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
        println!(
            "=== {} passed in {:.0} s",
            p.display(),
            started.elapsed().as_secs_f64()
        );
    }
}
