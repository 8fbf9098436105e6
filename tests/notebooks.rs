//! The notebooks (`notebooks/*.ipynb`) compiled and run by `cargo test`: their Rust cells, turned
//! into one function per notebook (`tests/notebooks/convert.rs`), live in
//! `tests/notebooks/generated.rs`; each runs as a test in a scratch folder, so a change of the
//! crate that breaks a notebook fails to compile or fails here. A notebook edited without
//! regenerating that file fails `tests/notebook_codegen.rs`, which names the command that
//! regenerates it (a separate test binary, so it runs even when the generated code does not
//! compile).

#[path = "notebooks/generated.rs"]
mod generated;

use std::sync::Mutex;

/// The working directory is one per process: the notebooks run one at a time.
static CWD: Mutex<()> = Mutex::new(());

/// Runs a notebook's `run` in its own empty scratch folder (the notebooks write their figures
/// into the working directory), then goes back.
fn run_notebook(stem: &str, run: fn() -> Result<(), Box<dyn std::error::Error>>) {
    let _guard = CWD.lock().unwrap_or_else(|e| e.into_inner());
    let scratch = std::env::temp_dir().join(format!("pfg-notebook-{stem}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch).unwrap();
    let back = std::env::current_dir().unwrap();
    std::env::set_current_dir(&scratch).unwrap();
    let result = std::panic::catch_unwind(run);
    std::env::set_current_dir(back).unwrap();
    match result {
        Ok(Ok(())) => {}
        Ok(Err(e)) => panic!("notebook {stem} returned an error: {e}"),
        Err(p) => std::panic::resume_unwind(p),
    }
    let _ = std::fs::remove_dir_all(&scratch);
}
