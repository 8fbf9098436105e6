#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod config;
pub mod diffsim;
pub mod error;
pub mod json_real;
pub mod kinematics;
pub mod laps;
pub mod math;
pub mod memory;
pub mod plot;
pub mod ranges;
pub mod render;
pub mod rl;
pub mod sim;
pub mod task;
pub mod threads;
pub mod workflow;

pub use error::{Error, Result};

/// The process settings of pfg's CPU path, in one call: candle's own elementwise thread pool off
/// ([`threads::use_one_candle_thread`]) and freed memory kept mapped for reuse
/// ([`memory::keep_freed_memory`]). `pfg`'s binary, its examples and `benches/ppo.rs` call it
/// first thing; a program or notebook that trains through the library may do the same.
///
/// # Safety
///
/// It writes the process environment and glibc's allocator settings: call it at the start of
/// `main`, before any other thread exists (or, between criterion targets, while rayon's
/// workers are parked).
pub unsafe fn use_cpu_process_settings() {
    // SAFETY: the caller's guarantee, passed on.
    unsafe {
        threads::use_one_candle_thread();
        memory::keep_freed_memory();
    }
}
