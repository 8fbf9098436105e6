//! Episode statistics of the envs that ended in a step: the mean per-episode sum of every
//! weighted reward term, the IK solution rate and the velocity-tracking reward (the Fig. 5
//! curves), logged by the runner as `terms.csv`.

use super::rewards::Term;
use super::state::EnvTask;
use crate::math::{NnReal, Real};

/// An episode's mean per-step velocity-tracking reward: its `linear_velocity` term's sum,
/// unweighted, over its steps (`None` when the term is absent, or weighted 0 in an episode
/// resumed from a checkpoint that predates the unweighted sum, where the weighted sum over
/// the current weight stands in).
pub(super) fn velocity_tracking_reward(terms: &[Term], t: &EnvTask) -> Option<Real> {
    let l = terms.iter().position(|t| t.name == "linear_velocity")?;
    let steps = t.steps.max(1) as Real;
    match t.velocity_sum {
        Some(sum) => Some(sum / steps),
        None => {
            let w = terms[l].weight;
            (w != 0.0).then(|| t.term_sums[l] / w / steps)
        }
    }
}

/// The means over `ended` of each term's weighted episode sum (log order), then
/// `ik_solution_rate` (the fraction of steps where FS held) and `velocity_tracking_reward`
/// (the unweighted per-step `linear_velocity` term).
pub(super) fn episode_terms(terms: &[Term], ended: &[&EnvTask]) -> Vec<(String, NnReal)> {
    let mut sums = vec![0.0; terms.len()];
    let (mut rate, mut vel) = (0.0, 0.0);
    for t in ended {
        for (k, v) in t.term_sums.iter().enumerate() {
            sums[k] += v;
        }
        rate += t.feasible_steps as Real / t.steps.max(1) as Real;
        vel += velocity_tracking_reward(terms, t).unwrap_or(0.0);
    }
    let m = ended.len() as Real;
    let mut out: Vec<(String, NnReal)> = terms
        .iter()
        .zip(&sums)
        .map(|(t, s)| (t.name.clone(), (s / m) as NnReal))
        .collect();
    out.push(("ik_solution_rate".into(), (rate / m) as NnReal));
    out.push(("velocity_tracking_reward".into(), (vel / m) as NnReal));
    out
}
