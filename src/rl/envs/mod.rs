//! Reference environments for testing the trainer, and a fault-injecting wrapper.

mod faults;
mod pendulum;

pub use self::faults::{FaultCounts, FaultInjector, FaultOptions};
pub use self::pendulum::{PENDULUM_EPISODE_STEPS, Pendulum, angle_normalize};
