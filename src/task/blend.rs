//! A smooth blend of reward-term scales over training (the walk-and-reach issue's staged
//! schedule: the legs learn under the arm's motion first, then the pose rewards are blended in
//! over a window, as RoboDuet ramps its reward scales, rather than switched on in one step).

use crate::error::{Error, Result};
use crate::math::Real;
use serde::{Deserialize, Serialize};

/// `[env.rewards.blend]`: the listed terms' weights are multiplied by
/// `s = from + (to − from) · h(x)`, `x = (iteration − start_iteration) / (end_iteration −
/// start_iteration)` clamped to \[0, 1\], `h(x) = 3x² − 2x³` (smoothstep: no kink where the
/// window opens or closes; `start_iteration = end_iteration` is a step). The scale follows
/// from the iterations done, so a resumed run continues it; it is logged per iteration as
/// `reward_blend` in `terms.csv`, and the per-term sums there are of the scaled weights (what
/// the policy was paid). Off by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardBlend {
    /// Master switch (default false).
    pub enabled: bool,
    /// The blended terms, by name (default: `pose_tracking`, Table II's pose term;
    /// `linear_velocity` cannot be blended — the velocity-tracking logs and the gated
    /// curriculum read its weight).
    pub terms: Vec<String>,
    /// Scale before the window (default 0).
    pub from: Real,
    /// Scale after it (default 1).
    pub to: Real,
    /// Iterations done when the window opens (default 0).
    pub start_iteration: usize,
    /// Iterations done when it closes (default 0).
    pub end_iteration: usize,
}

impl Default for RewardBlend {
    fn default() -> Self {
        RewardBlend {
            enabled: false,
            terms: vec!["pose_tracking".into()],
            from: 0.0,
            to: 1.0,
            start_iteration: 0,
            end_iteration: 0,
        }
    }
}

impl RewardBlend {
    /// The scale after `iteration` training iterations (1 when off).
    pub fn scale(&self, iteration: usize) -> Real {
        if !self.enabled {
            return 1.0;
        }
        let x = if iteration >= self.end_iteration {
            1.0
        } else if iteration <= self.start_iteration {
            0.0
        } else {
            (iteration - self.start_iteration) as Real
                / (self.end_iteration - self.start_iteration) as Real
        };
        self.from + (self.to - self.from) * x * x * (3.0 - 2.0 * x)
    }

    /// Checks the window and scales, and that every term is one of `known` (the env's terms)
    /// and not `linear_velocity`; returns the blended terms' indices in `known`.
    pub fn validate(&self, known: &[&str]) -> Result<Vec<usize>> {
        let bad = |what: &str, message: String| {
            Err(Error::InvalidArgument {
                what: format!("env.rewards.blend.{what}"),
                message,
            })
        };
        if !(self.from.is_finite() && self.to.is_finite() && self.from >= 0.0 && self.to >= 0.0) {
            return bad(
                "from",
                format!(
                    "from and to must be finite and ≥ 0, got {} and {}",
                    self.from, self.to
                ),
            );
        }
        if self.end_iteration < self.start_iteration {
            return bad(
                "end_iteration",
                format!(
                    "{} is before start_iteration = {}",
                    self.end_iteration, self.start_iteration
                ),
            );
        }
        if self.terms.is_empty() {
            return bad("terms", "no term to blend".into());
        }
        let mut out = Vec::with_capacity(self.terms.len());
        for name in &self.terms {
            if name == "linear_velocity" {
                return bad(
                    "terms",
                    "linear_velocity cannot be blended: the velocity-tracking reward of the logs \
                     and of the gated command curriculum is its sum over its weight"
                        .into(),
                );
            }
            match known.iter().position(|k| k == name) {
                Some(i) if !out.contains(&i) => out.push(i),
                Some(_) => return bad("terms", format!("'{name}' is listed twice")),
                None => {
                    return bad(
                        "terms",
                        format!(
                            "'{name}' is not a reward term of this env (its terms: {})",
                            known.join(", ")
                        ),
                    );
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blend() -> RewardBlend {
        RewardBlend {
            enabled: true,
            start_iteration: 100,
            end_iteration: 300,
            from: 0.2,
            to: 1.0,
            ..RewardBlend::default()
        }
    }

    #[test]
    fn the_scale_is_a_smoothstep_over_the_window() {
        let b = blend();
        assert_eq!(b.scale(0), 0.2);
        assert_eq!(b.scale(100), 0.2);
        assert!((b.scale(200) - 0.6).abs() < 1e-12, "midpoint: h(1/2) = 1/2");
        // h(1/4) = 3/16 − 2/64 = 0.15625.
        assert!((b.scale(150) - (0.2 + 0.8 * 0.15625)).abs() < 1e-12);
        assert_eq!(b.scale(300), 1.0);
        assert_eq!(b.scale(5000), 1.0);
        // No kink at the ends: the first and last steps of the window move the scale by
        // O(1/n²), the middle ones by O(1/n).
        let d_first = b.scale(101) - b.scale(100);
        let d_mid = b.scale(201) - b.scale(200);
        assert!(d_first < 0.01 * d_mid, "{d_first} vs {d_mid}");
        let step = RewardBlend {
            start_iteration: 50,
            end_iteration: 50,
            ..blend()
        };
        assert_eq!((step.scale(49), step.scale(50)), (0.2, 1.0));
        assert_eq!(
            RewardBlend {
                enabled: false,
                ..blend()
            }
            .scale(0),
            1.0
        );
    }

    #[test]
    fn bad_blends_are_refused_by_field() {
        let known = ["linear_velocity", "pose_tracking", "kinematics"];
        assert_eq!(blend().validate(&known).unwrap(), vec![1]);
        let two = RewardBlend {
            terms: vec!["kinematics".into(), "pose_tracking".into()],
            ..blend()
        };
        assert_eq!(two.validate(&known).unwrap(), vec![2, 1]);
        let err = |b: RewardBlend| b.validate(&known).unwrap_err().to_string();
        let e = err(RewardBlend {
            terms: vec!["pose_trackng".into()],
            ..blend()
        });
        assert!(
            e.contains("'pose_trackng' is not a reward term") && e.contains("kinematics"),
            "{e}"
        );
        let e = err(RewardBlend {
            terms: vec!["linear_velocity".into()],
            ..blend()
        });
        assert!(e.contains("linear_velocity cannot be blended"), "{e}");
        let e = err(RewardBlend {
            end_iteration: 10,
            ..blend()
        });
        assert!(e.contains("env.rewards.blend.end_iteration"), "{e}");
        let e = err(RewardBlend {
            from: -1.0,
            ..blend()
        });
        assert!(e.contains("env.rewards.blend.from"), "{e}");
    }
}
