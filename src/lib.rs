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

/// The guides of `docs/`, compiled and run as doc-tests so that their code stays true to the
/// crate (only under `cargo test`; they are Markdown files to read, not API docs).
#[cfg(doctest)]
pub mod guides {
    #[doc = include_str!("../docs/train-and-evaluate.md")]
    pub struct TrainAndEvaluate;
    #[doc = include_str!("../docs/reward-terms-and-observations.md")]
    pub struct RewardTermsAndObservations;
    #[doc = include_str!("../docs/ablations.md")]
    pub struct Ablations;
    #[doc = include_str!("../docs/deploy.md")]
    pub struct Deploy;
    #[doc = include_str!("../docs/own-robot.md")]
    pub struct OwnRobot;
    #[doc = include_str!("../docs/simulator.md")]
    pub struct Simulator;
    #[doc = include_str!("../docs/extensions.md")]
    pub struct Extensions;
    #[doc = include_str!("../docs/performance.md")]
    pub struct Performance;
    #[doc = include_str!("../docs/distributed.md")]
    pub struct Distributed;
    #[doc = include_str!("../docs/examples.md")]
    pub struct Examples;
    #[doc = include_str!("../docs/README.md")]
    pub struct Index;
}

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
