//! Process-wide thread settings of the CPU path.
//!
//! candle 0.11 runs its elementwise ops on 65 536 elements or more (the update's activation
//! gradients, their accumulation in the backward, the gradient norm and clipping) on a thread
//! pool of its own, `CANDLE_NUM_THREADS − 1` workers (default: one per core) that spin up to
//! 25 000 times after each op before they park. pfg's simulator, fused kernels and update run on
//! rayon's pool, which already has a thread per core, so on a small machine the two pools
//! oversubscribe the cores: in a `perf` profile of one PPO update of `configs/aac_pfg.toml`
//! (2 cores) a quarter of the samples were candle's workers spinning or the caller waiting
//! for them. With `CANDLE_NUM_THREADS=1` that pool has no workers and candle runs those ops on
//! the calling thread. The values are the same (the pool only splits elementwise maps, each
//! element computed alike), the update 2.1× faster there (docs/performance.md).
//!
//! [`use_one_candle_thread`] sets it; pfg's binary and its training examples and benchmarks
//! call it first thing, and a program or notebook that trains through the library can do the
//! same (or export the variable) before its first candle op.

/// The environment variable candle reads once, at its first parallel elementwise op.
pub const CANDLE_THREADS_VAR: &str = "CANDLE_NUM_THREADS";

/// Sets `CANDLE_NUM_THREADS=1` unless the variable is already set (a user's own choice wins);
/// returns whether it set it. It acts only before candle's first parallel elementwise op
/// (candle reads the variable once).
///
/// # Safety
///
/// It writes the process environment ([`std::env::set_var`]): call it at the start of `main`,
/// while no other thread can read or write the environment.
pub unsafe fn use_one_candle_thread() -> bool {
    if std::env::var_os(CANDLE_THREADS_VAR).is_some() {
        return false;
    }
    // SAFETY: the caller guarantees that no other thread touches the environment now.
    unsafe { std::env::set_var(CANDLE_THREADS_VAR, "1") };
    true
}
