//! Reference environments for testing the trainer.

mod pendulum;

pub use self::pendulum::{PENDULUM_EPISODE_STEPS, Pendulum, angle_normalize};
