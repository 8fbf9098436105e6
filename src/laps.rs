//! A lap timer for per-stage wall-clock sums (the task step's and the rollout's stage times).

use std::time::Instant;

/// Measures consecutive laps: each [`Laps::add_to`] adds the seconds since the previous call
/// (or since [`Laps::start`]) to a sum and starts the next lap.
#[derive(Clone, Copy, Debug)]
pub struct Laps(Instant);

impl Laps {
    /// Starts the first lap now.
    pub fn start() -> Self {
        Laps(Instant::now())
    }

    /// Adds the current lap's seconds to `sum` and starts the next lap.
    pub fn add_to(&mut self, sum: &mut f64) {
        let now = Instant::now();
        *sum += (now - self.0).as_secs_f64();
        self.0 = now;
    }
}
