//! Process-wide allocator settings of the CPU path.
//!
//! A PPO train step allocates and frees the same large buffers every minibatch: each layer's
//! activations and gradients are fresh `Vec`s (4096 × 512 `f32` = 8 MiB in the reference train
//! step), because candle tensors own their storage. glibc's `malloc` serves blocks of that size
//! with `mmap` until its adaptive threshold has grown, and gives the top of its heaps back to the
//! kernel once more than `M_TRIM_THRESHOLD` (twice that threshold) is free there; either way the
//! next minibatch's buffers come back as new pages, each a page fault that the kernel zeroes. In
//! a `perf` profile of `benches/ppo.rs`'s `ppo_train_step_4096` (2 cores, glibc 2.36) the page
//! faults, zeroing and unmapping took ~11 % of the samples and `memset` another 3 %.
//!
//! [`keep_freed_memory`] sets `M_MMAP_THRESHOLD` to 32 MiB (the ceiling of glibc's own dynamic
//! threshold on 64-bit; `mallopt` takes larger values too: blocks below it come from the heap) and `M_TRIM_THRESHOLD` to 1 GiB, so freed buffers stay mapped and the next
//! minibatch reuses their pages. The process keeps up to its peak heap mapped: peak RSS 72 → 75 MB
//! for 10 iterations of `pfg train --config configs/unified.toml`, 132 → 146 MB for the bench. Values, seeds and results do not change: only where the bytes live.
//! `pfg`'s binary, its training examples and `benches/ppo.rs` call it first thing; a program
//! that trains through the library may do the same. `PFG_MALLOC_DEFAULTS=1` leaves glibc's
//! defaults (to measure the difference); on other C libraries it does nothing.

/// The environment variable that keeps glibc's own allocator settings when set (any value).
pub const MALLOC_DEFAULTS_VAR: &str = "PFG_MALLOC_DEFAULTS";

/// Largest block served from the heap rather than by its own `mmap`, in bytes (glibc's maximum on
/// 64-bit targets).
pub const MMAP_THRESHOLD: i32 = 32 << 20;

/// Free bytes at a heap's top before glibc gives them back to the kernel.
pub const TRIM_THRESHOLD: i32 = 1 << 30;

#[cfg(all(target_os = "linux", target_env = "gnu"))]
mod glibc {
    // <malloc.h>
    pub const M_TRIM_THRESHOLD: i32 = -1;
    pub const M_MMAP_THRESHOLD: i32 = -3;
    unsafe extern "C" {
        pub fn mallopt(param: i32, value: i32) -> i32;
    }
}

/// Keeps freed memory mapped for reuse (module docs) unless [`MALLOC_DEFAULTS_VAR`] is set;
/// returns whether both settings were applied (false off glibc, with the variable set, or if
/// glibc refused one).
///
/// # Safety
///
/// glibc documents `mallopt` as unsafe to call while other threads allocate: call it at the
/// start of `main`, before any other thread exists.
pub unsafe fn keep_freed_memory() -> bool {
    if std::env::var_os(MALLOC_DEFAULTS_VAR).is_some() {
        return false;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: the caller guarantees that no other thread runs; both are documented
        // parameters with values in their ranges.
        unsafe {
            let trim = glibc::mallopt(glibc::M_TRIM_THRESHOLD, TRIM_THRESHOLD);
            let mmap = glibc::mallopt(glibc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
            trim == 1 && mmap == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}
