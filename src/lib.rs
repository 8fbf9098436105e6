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
