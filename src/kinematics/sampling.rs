//! Reproducible IK problem sets: targets from FK of random configurations.
//!
//! The paper evaluates tracking on "5000 target poses randomly generated based on the forward
//! kinematics of the manipulator"; the IK tests and benchmarks use the same construction with
//! warm starts near the generating configuration.

use super::chain::Chain;
use crate::math::{Pose, Real};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `N` reachable targets and, per target, the configuration that produced it and a warm start.
#[derive(Clone, Debug)]
pub struct FkTargets {
    /// Tip poses in the chain's base frame, `FK(q_true[k])`.
    pub targets: Vec<Pose>,
    /// Generating configurations, row-major `(N, n)`.
    pub q_true: Vec<Real>,
    /// `q_true + U(-noise, noise)` clamped into the limits, row-major `(N, n)`.
    pub warm: Vec<Real>,
}

impl FkTargets {
    /// Draws `count` configurations uniformly within the limits with a ChaCha8 generator seeded
    /// by `seed`, and warm starts perturbed by `warm_noise` [rad or m] per joint.
    pub fn sample(chain: &Chain, count: usize, warm_noise: Real, seed: u64) -> FkTargets {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = chain.dof();
        let mut out = FkTargets {
            targets: Vec::with_capacity(count),
            q_true: Vec::with_capacity(count * n),
            warm: Vec::with_capacity(count * n),
        };
        for _ in 0..count {
            let q = chain.sample_uniform(&mut rng);
            out.targets.push(chain.forward_unchecked(&q));
            let mut w: Vec<Real> = q
                .iter()
                .map(|v| {
                    if warm_noise > 0.0 {
                        v + rng.random_range(-warm_noise..warm_noise)
                    } else {
                        *v
                    }
                })
                .collect();
            chain.clamp_to_limits(&mut w);
            out.q_true.extend_from_slice(&q);
            out.warm.extend(w);
        }
        out
    }

    /// Number of targets.
    pub fn len(&self) -> usize {
        self.targets.len()
    }

    /// Whether there are no targets.
    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    /// `count` copies of one configuration, row-major (a cold start for every target).
    pub fn repeated(q: &[Real], count: usize) -> Vec<Real> {
        (0..count).flat_map(|_| q.iter().copied()).collect()
    }
}
