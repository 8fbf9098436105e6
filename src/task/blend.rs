//! A smooth blend of reward-term scales over training (the walk-and-reach issue's staged
//! schedule: the legs learn under the arm's motion first, then the pose rewards are blended in
//! over a window, as RoboDuet ramps its reward scales, rather than switched on in one step).

use crate::error::{Error, Result};
use crate::math::Real;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `[env.rewards.blend]`: the listed terms' weights are multiplied by
/// `s = from + (to − from) · h(x)`, `x = (iteration − start_iteration) / (end_iteration −
/// start_iteration)` clamped to \[0, 1\], `h(x) = 3x² − 2x³` (smoothstep: no kink where the
/// window opens or closes; `start_iteration = end_iteration` is a step). A term named in
/// `to_by_term` ends at its own scale there, `s_t = from + (to_t − from) · h(x)`, over the same
/// window. The scale follows from the iterations done, so a resumed run continues it; `s` (of
/// `to`) is logged per iteration as `reward_blend` in `terms.csv`, and the per-term sums there
/// are of the scaled weights (what the policy was paid). Off by default.
///
/// ```toml
/// [env.rewards.blend]            # yaw rate and pose doubled, linear velocity × 1.5
/// enabled = true
/// terms = ["angular_velocity", "pose_tracking", "linear_velocity"]
/// from = 1.0
/// to = 2.0
/// to_by_term = { linear_velocity = 1.5 }
/// start_iteration = 2000
/// end_iteration = 2200
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardBlend {
    /// Master switch (default false).
    pub enabled: bool,
    /// The blended terms, by name (default: `pose_tracking`, Table II's pose term).
    pub terms: Vec<String>,
    /// Scale before the window (default 0).
    pub from: Real,
    /// Scale after it (default 1).
    pub to: Real,
    /// Scales after the window of some of `terms`, by name, in place of `to` (default none).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub to_by_term: BTreeMap<String, Real>,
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
            to_by_term: BTreeMap::new(),
            start_iteration: 0,
            end_iteration: 0,
        }
    }
}

impl RewardBlend {
    /// The scale of the terms that end at `to`, after `iteration` training iterations (1 when
    /// off).
    pub fn scale(&self, iteration: usize) -> Real {
        self.scale_towards(self.to, iteration)
    }

    /// The scale of term `name` after `iteration` training iterations: towards its
    /// `to_by_term` entry, else `to` (1 when off).
    pub fn term_scale(&self, name: &str, iteration: usize) -> Real {
        self.scale_towards(self.term_to(name), iteration)
    }

    /// Term `name`'s scale after the window.
    pub fn term_to(&self, name: &str) -> Real {
        self.to_by_term.get(name).copied().unwrap_or(self.to)
    }

    /// Sets the blended terms' weights in `rewards` for `iteration`: each `(index, configured
    /// weight)` of `blended` times its [`RewardBlend::term_scale`]. Returns the scale of `to`
    /// (the logged `reward_blend`).
    pub(crate) fn apply(
        &self,
        rewards: &mut super::rewards::RewardSet,
        blended: &[(usize, Real)],
        iteration: usize,
    ) -> Real {
        for &(k, w) in blended {
            let scale = self.term_scale(&rewards.terms()[k].name, iteration);
            rewards.set_weight(k, w * scale);
        }
        self.scale(iteration)
    }

    /// `from + (to − from) · h(x)` after `iteration` iterations (1 when off).
    fn scale_towards(&self, to: Real, iteration: usize) -> Real {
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
        self.from + (to - self.from) * x * x * (3.0 - 2.0 * x)
    }

    /// Checks the window and scales, that every term is one of `known` (the env's terms) and
    /// every `to_by_term` name one of `terms`; returns the blended terms' indices in `known`.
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
        for (name, &to) in &self.to_by_term {
            if !(to.is_finite() && to >= 0.0) {
                return bad(
                    &format!("to_by_term.{name}"),
                    format!("must be finite and ≥ 0, got {to}"),
                );
            }
            if !self.terms.contains(name) {
                return bad(
                    &format!("to_by_term.{name}"),
                    format!(
                        "'{name}' is not one of the blended terms ({}): add it to terms",
                        self.terms.join(", ")
                    ),
                );
            }
        }
        let mut out = Vec::with_capacity(self.terms.len());
        for name in &self.terms {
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
    fn a_term_s_own_target_follows_the_same_window() {
        let b = RewardBlend {
            terms: vec!["pose_tracking".into(), "linear_velocity".into()],
            to_by_term: [("linear_velocity".to_string(), 0.6)].into(),
            ..blend()
        };
        for it in [0, 100, 150, 200, 250, 300, 400] {
            assert_eq!(b.term_scale("pose_tracking", it), b.scale(it));
            // Same h(x): (s_t − from) / (to_t − from) = (s − from) / (to − from).
            let h = (b.scale(it) - 0.2) / 0.8;
            assert!((b.term_scale("linear_velocity", it) - (0.2 + 0.4 * h)).abs() < 1e-12);
        }
        assert_eq!(b.term_scale("linear_velocity", 300), 0.6);
        assert_eq!(b.term_to("linear_velocity"), 0.6);
        assert_eq!(b.term_to("pose_tracking"), 1.0);
        let off = RewardBlend {
            enabled: false,
            ..b
        };
        assert_eq!(off.term_scale("linear_velocity", 300), 1.0);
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
        let lin = RewardBlend {
            terms: vec!["linear_velocity".into()],
            ..blend()
        };
        assert_eq!(lin.validate(&known).unwrap(), vec![0]);
        let e = err(RewardBlend {
            to_by_term: [("kinematics".to_string(), 1.5)].into(),
            ..blend()
        });
        assert!(
            e.contains("env.rewards.blend.to_by_term.kinematics")
                && e.contains("not one of the blended terms (pose_tracking)"),
            "{e}"
        );
        let e = err(RewardBlend {
            to_by_term: [("pose_tracking".to_string(), Real::NAN)].into(),
            ..blend()
        });
        assert!(e.contains("to_by_term.pose_tracking"), "{e}");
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
