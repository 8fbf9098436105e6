//! Helpers shared by the example programs (not an example itself).
#![allow(dead_code)]

/// Creates the folder that will hold `path`.
pub fn ensure_parent(path: &std::path::Path) -> pfg::Result<()> {
    match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => std::fs::create_dir_all(dir).map_err(|source| pfg::Error::Io {
            path: dir.to_path_buf(),
            source,
        }),
        None => Ok(()),
    }
}

/// Runs `run`, printing its error and exiting with status 1 on failure; first turns off
/// candle's own elementwise thread pool (`pfg::threads::use_one_candle_thread`).
pub fn main_with(run: fn() -> pfg::Result<()>) {
    // SAFETY: called first thing in main, before any other thread exists.
    unsafe { pfg::threads::use_one_candle_thread() };
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
