//! Data-parallel training over several processes (DD-PPO, Wijmans et al. 2020; rsl_rl's
//! multi-GPU mode): every process — a *rank* — simulates its own `num_envs` worlds with its own
//! seed stream and computes the gradients of its own minibatch rows; the ranks agree on every
//! quantity the update reads, so their parameters stay equal without ever being sent:
//!
//! - **gradients**: before every optimiser step, `ḡ = (1/R) Σ_r g_r` (the minibatch mean loss
//!   over the union of the ranks' equal-sized minibatches), then clipped by its global norm;
//! - **advantage normalisation**: the minibatch mean and std over the union, from the ranks'
//!   `(n, Σa, Σa²)`;
//! - **KL** of the adaptive learning rate: the mean over the ranks (so every rank keeps the same
//!   rate), and a minibatch step is skipped on every rank when the summed loss or the averaged
//!   gradient is not finite on any;
//! - **observation and return normalisers**: each step's batch moments `(n, μ, M2)` gathered and
//!   combined in rank order with Chan's rule, so every rank merges the statistics of the union;
//! - **logs**: episode returns, per-term sums and fault counts pooled on rank 0, which alone
//!   writes `log.csv`, TensorBoard, the checkpoint (with every rank's own env, RNG and per-env
//!   state) and the config snapshot.
//!
//! The transport is a [`Collective`]: MPI through the `mpi` crate (rsmpi, over the system's
//! Open MPI) with the `mpi` feature (`MpiWorld`). Without a collective (the one-process
//! case) none of this code runs.
//!
//! What each rank does differently is only its seed stream: rank `r` resets its envs and draws
//! its actions from [`rank_seed`]`(seed, r)` (rank 0 from `seed` itself); the weights of every
//! rank are drawn from `seed`.

use crate::error::{Error, Result};
use crate::math::NnReal;
use crate::rl::normalizer::{BatchMoments, RunningNormalizer};

#[cfg(feature = "mpi")]
mod mpi_world;
#[cfg(feature = "mpi")]
pub use mpi_world::{MpiWorld, launched_by_mpirun};

/// The collective operations data-parallel training needs. Every rank must make the same calls
/// in the same order (as SPMD code does); each call returns the same values on every rank.
pub trait Collective: Send + Sync {
    /// This process's rank, `0..size()`.
    fn rank(&self) -> usize;
    /// The number of ranks.
    fn size(&self) -> usize;
    /// Element-wise sum over the ranks, in place (all-reduce).
    fn sum_f64(&self, values: &mut [f64]) -> Result<()>;
    /// Element-wise sum over the ranks, in place (all-reduce).
    fn sum_f32(&self, values: &mut [f32]) -> Result<()>;
    /// Every rank's `bytes` on rank 0, in rank order; `None` on the other ranks.
    fn gather_bytes(&self, bytes: &[u8]) -> Result<Option<Vec<Vec<u8>>>>;
    /// Payload bytes this rank has handed to collective operations so far (the data it
    /// contributes; what the transport moves depends on its algorithm).
    fn payload_bytes(&self) -> u64;
}

/// The number of processes the MPI launcher that started this process says it started
/// (`OMPI_COMM_WORLD_SIZE` of Open MPI, `PMI_SIZE` of MPICH/PMI, or `PMIX_RANK` present:
/// unknown count, `Some(0)`); `None` when no launcher started it. Read without MPI, so that a
/// build without the `mpi` feature can refuse a multi-process launch.
pub fn launcher_ranks() -> Option<usize> {
    for var in ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"] {
        if let Some(v) = std::env::var_os(var) {
            return Some(v.to_str().and_then(|s| s.parse().ok()).unwrap_or(0));
        }
    }
    std::env::var_os("PMIX_RANK").map(|_| 0)
}

/// The seed of rank `rank`'s envs and action sampling: `seed` for rank 0 (so rank 0 of a
/// distributed run draws as a one-process run of the same seed), a SplitMix64 hash of
/// `(seed, rank)` for the others.
pub fn rank_seed(seed: u64, rank: usize) -> u64 {
    if rank == 0 {
        return seed;
    }
    let mut z = seed ^ (rank as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Every rank's `local` values, in rank order, on every rank (an all-gather through
/// [`Collective::sum_f64`]: each rank fills its own slot of a zeroed buffer, which adds exactly).
/// All ranks must pass slices of one length.
pub fn all_gather_f64(comm: &dyn Collective, local: &[f64]) -> Result<Vec<Vec<f64>>> {
    let (n, size) = (local.len(), comm.size());
    let mut buf = vec![0.0; n * size];
    buf[comm.rank() * n..(comm.rank() + 1) * n].copy_from_slice(local);
    comm.sum_f64(&mut buf)?;
    Ok(buf
        .chunks(n.max(1))
        .take(size)
        .map(<[f64]>::to_vec)
        .collect())
}

/// Errors unless every rank passes the same `values` (bit for bit), naming `what` and the
/// first rank that differs from rank 0.
pub fn check_agreement(comm: &dyn Collective, what: &str, values: &[f64]) -> Result<()> {
    let all = all_gather_f64(comm, values)?;
    match all.iter().position(|v| {
        v.iter()
            .zip(&all[0])
            .any(|(a, b)| a.to_bits() != b.to_bits())
    }) {
        None => Ok(()),
        Some(r) => Err(Error::Distributed {
            rank: comm.rank(),
            size: comm.size(),
            message: format!(
                "the ranks disagree on {what}: rank 0 has {:?}, rank {r} has {:?}",
                all[0], all[r]
            ),
        }),
    }
}

/// The moments of the union of every rank's batch: the ranks' `local` moments gathered and
/// combined in rank order with Chan's rule (the same result on every rank).
pub fn pooled_moments(comm: &dyn Collective, local: &BatchMoments) -> Result<BatchMoments> {
    let all = all_gather_f64(comm, &local.to_flat())?;
    let d = local.dim();
    let mut pooled = BatchMoments::empty(d);
    for flat in &all {
        pooled = pooled.combine(&BatchMoments::from_flat(flat, d)?);
    }
    Ok(pooled)
}

/// [`RunningNormalizer::update`] with the batch of every rank: each rank passes its own
/// `batch` and every rank's normaliser merges the pooled moments.
pub fn update_normalizer(
    comm: &dyn Collective,
    norm: &mut RunningNormalizer,
    batch: &[NnReal],
) -> Result<()> {
    let local = norm.batch_moments(batch)?;
    norm.merge(&pooled_moments(comm, &local)?)
}

/// Mean and std `(μ, √(Σ(a−μ)²/n) + 1e-8)` of values spread over the ranks, from each rank's
/// `(n, Σa, Σa²)` per quantity (`local` holds three entries per quantity): the statistics
/// advantage normalisation takes over the union of the ranks' minibatches.
pub fn pooled_mean_std(comm: &dyn Collective, local: &mut [f64]) -> Result<Vec<(f32, f32)>> {
    comm.sum_f64(local)?;
    Ok(local
        .chunks(3)
        .map(|c| {
            let n = c[0].max(1.0);
            let mean = c[1] / n;
            let var = (c[2] / n - mean * mean).max(0.0);
            (mean as f32, (var.sqrt() + 1e-8) as f32)
        })
        .collect())
}

/// Replaces the gradient of every variable in `vars` by its mean over the ranks, `ḡ = (1/R)
/// Σ_r g_r` (a variable without a gradient on a rank counts zero there; one without a gradient
/// on every rank gets none), in one all-reduce of the flattened gradients in `vars`' order.
pub fn average_gradients(
    comm: &dyn Collective,
    vars: &[candle_core::Var],
    grads: &mut candle_core::backprop::GradStore,
) -> Result<()> {
    let total: usize = vars.iter().map(|v| v.elem_count()).sum();
    // The gradients, then one flag per variable: how many ranks had a gradient for it.
    let mut flat: Vec<NnReal> = Vec::with_capacity(total + vars.len());
    for var in vars {
        match grads.get(var) {
            Some(g) => flat.extend(g.flatten_all()?.to_vec1::<NnReal>()?),
            None => flat.extend(std::iter::repeat_n(0.0, var.elem_count())),
        }
    }
    flat.extend(
        vars.iter()
            .map(|v| NnReal::from(u8::from(grads.get(v).is_some()))),
    );
    comm.sum_f32(&mut flat)?;
    let size = comm.size() as NnReal;
    let mut offset = 0;
    for (i, var) in vars.iter().enumerate() {
        let n = var.elem_count();
        // A variable no rank has a gradient for stays without one (the optimiser skips it, as
        // in one process).
        if flat[total + i] > 0.0 {
            let mean: Vec<NnReal> = flat[offset..offset + n].iter().map(|g| g / size).collect();
            grads.insert(
                var,
                candle_core::Tensor::from_vec(mean, var.shape(), var.device())?,
            );
        }
        offset += n;
    }
    Ok(())
}

/// `(n, Σa, Σa²)` of `values`, in f64 (one quantity of [`pooled_mean_std`]'s input).
pub fn sums(values: impl Iterator<Item = f32>) -> [f64; 3] {
    values.fold([0.0; 3], |[n, s, q], v| {
        let v = v as f64;
        [n + 1.0, s + v, q + v * v]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_zero_keeps_the_seed_and_the_others_differ() {
        assert_eq!(rank_seed(7, 0), 7);
        let seeds: Vec<u64> = (0..16).map(|r| rank_seed(7, r)).collect();
        for (i, a) in seeds.iter().enumerate() {
            for b in &seeds[i + 1..] {
                assert_ne!(a, b);
            }
        }
        assert_ne!(rank_seed(7, 1), rank_seed(8, 1));
    }

    #[test]
    fn sums_give_the_population_moments() {
        let v = [1.0f32, 2.0, 4.0, 9.0];
        let s = sums(v.iter().copied());
        assert_eq!(s, [4.0, 16.0, 102.0]);
        // μ = 4, Σ(a−μ)²/n = (9 + 4 + 0 + 25)/4 = 9.5.
        let (n, mean) = (s[0], s[1] / s[0]);
        assert!((s[2] / n - mean * mean - 9.5).abs() < 1e-12);
    }
}
