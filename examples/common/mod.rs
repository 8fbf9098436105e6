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
/// candle's own elementwise thread pool (`pfg::threads::use_one_candle_thread`) and keeps freed
/// memory mapped for reuse (`pfg::memory::keep_freed_memory`).
pub fn main_with(run: fn() -> pfg::Result<()>) {
    // SAFETY: called first thing in main, before any other thread exists.
    unsafe { pfg::use_cpu_process_settings() }
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// The speed flags of the simulator examples: how many worlds, and how the control steps/s
/// are timed.
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct SpeedFlags {
    /// Worlds stepped in parallel.
    #[arg(long, default_value_t = 256)]
    pub worlds: usize,
    /// Control steps per timed run.
    #[arg(long, default_value_t = 25)]
    pub steps: usize,
    /// Timed runs (the median is shown).
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
}

/// Median control steps/s of `step(k)` (one batched control step of `flags.worlds` worlds,
/// `k` counting up from 0 across calls): one untimed run of `flags.steps` calls, then
/// `flags.repeats` timed ones.
pub fn control_step_rate(
    flags: &SpeedFlags,
    mut step: impl FnMut(usize) -> pfg::Result<()>,
) -> pfg::Result<f64> {
    let mut k = 0;
    let mut run = |n: usize| -> pfg::Result<()> {
        for _ in 0..n {
            step(k)?;
            k += 1;
        }
        Ok(())
    };
    run(flags.steps)?;
    let mut times = Vec::with_capacity(flags.repeats);
    for _ in 0..flags.repeats.max(1) {
        let t = std::time::Instant::now();
        run(flags.steps)?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(|a, b| a.total_cmp(b));
    Ok((flags.worlds * flags.steps) as f64 / times[times.len() / 2])
}
