//! Generalised advantage estimation with terminations and time-outs kept apart.
//!
//! For a rollout of `T` steps over `N` envs (row-major `(T, N)` buffers),
//!
//! `δ_t = r_t + γ (1 - term_t) V(s_{t+1}) - V(s_t)`,
//! `A_t = δ_t + γ λ (1 - done_t) A_{t+1}`,  `done_t = term_t ∨ trunc_t`,  `R_t = A_t + V(s_t)`,
//!
//! where `V(s_{t+1})` is the value of the observation the step *produced*, before any auto-reset:
//! on a time-out (`trunc_t`) the episode did not end in the MDP, so its last state is
//! bootstrapped with its own value `V(s_{t+1})` — not with `V(s_t)`, the approximation rsl_rl
//! makes — while the λ-chain is still cut so no advantage leaks into the next episode. A true
//! termination contributes no bootstrap. (Schulman et al., arXiv 1506.02438, eq. 16; Pardo et
//! al., "Time Limits in Reinforcement Learning", 2018.)

use crate::error::{Error, Result};
use crate::math::NnReal;

/// One rollout's per-step quantities, all row-major `(T, N)`.
#[derive(Clone, Copy, Debug)]
pub struct GaeInputs<'a> {
    /// Rewards `r_t`.
    pub rewards: &'a [NnReal],
    /// `V(s_t)` of the observations the actions were taken from.
    pub values: &'a [NnReal],
    /// `V(s_{t+1})` of the observation each step produced (pre-reset on episode ends; for the
    /// last step, the bootstrap value of the final observation).
    pub next_values: &'a [NnReal],
    /// Whether step `t` ended its episode in a terminal state.
    pub terminated: &'a [bool],
    /// Whether step `t` ended its episode by the time limit (or another truncation).
    pub truncated: &'a [bool],
}

/// Advantages `A` and returns `R = A + V`, both `(T, N)`, for `num_envs = N`.
///
/// ```
/// # use pfg::rl::{gae, GaeInputs};
/// // One env, two steps, no episode end: A_1 = δ_1, A_0 = δ_0 + γλ δ_1.
/// let (a, r) = gae(GaeInputs { rewards: &[1.0, 1.0], values: &[0.5, 0.5], next_values: &[0.5, 0.5],
///     terminated: &[false, false], truncated: &[false, false] }, 1, 0.9, 0.5).unwrap();
/// let d = 1.0 + 0.9 * 0.5 - 0.5;
/// assert!((a[1] - d).abs() < 1e-6 && (a[0] - (d + 0.45 * d)).abs() < 1e-6);
/// assert!((r[0] - (a[0] + 0.5)).abs() < 1e-6);
/// ```
pub fn gae(
    x: GaeInputs<'_>,
    num_envs: usize,
    gamma: NnReal,
    lambda: NnReal,
) -> Result<(Vec<NnReal>, Vec<NnReal>)> {
    let len = x.rewards.len();
    if num_envs == 0 || len % num_envs != 0 {
        return Err(Error::InvalidArgument {
            what: "gae num_envs".into(),
            message: format!("{num_envs} does not divide the buffer length {len}"),
        });
    }
    for (what, l) in [
        ("values", x.values.len()),
        ("next_values", x.next_values.len()),
        ("terminated", x.terminated.len()),
        ("truncated", x.truncated.len()),
    ] {
        if l != len {
            return Err(Error::len_mismatch(format!("gae {what} (T x N)"), len, l));
        }
    }
    let steps = len / num_envs;
    let mut adv = vec![0.0; len];
    let mut ret = vec![0.0; len];
    for env in 0..num_envs {
        let mut next_adv: NnReal = 0.0;
        for t in (0..steps).rev() {
            let i = t * num_envs + env;
            let not_term = if x.terminated[i] { 0.0 } else { 1.0 };
            let cut = if x.terminated[i] || x.truncated[i] {
                0.0
            } else {
                1.0
            };
            let delta = x.rewards[i] + gamma * not_term * x.next_values[i] - x.values[i];
            next_adv = delta + gamma * lambda * cut * next_adv;
            adv[i] = next_adv;
            ret[i] = next_adv + x.values[i];
        }
    }
    Ok((adv, ret))
}
