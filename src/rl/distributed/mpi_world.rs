//! [`Collective`] over MPI (feature `mpi`): the `mpi` crate (rsmpi) on the system's MPI
//! library (Open MPI on Debian: `apt-get install libopenmpi-dev openmpi-bin`).

use super::Collective;
use crate::error::{Error, Result};
use mpi::collective::SystemOperation;
use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// `MPI_COMM_WORLD` of a process started by `mpirun`, initialised at
/// `MPI_THREAD_SERIALIZED` (the learner's update runs on a rayon thread; the calls are
/// serialised by a lock). Dropping it finalises MPI.
pub struct MpiWorld {
    world: SimpleCommunicator,
    lock: Mutex<()>,
    payload: AtomicU64,
    // Declared last: finalises MPI after the communicator is gone.
    _universe: Universe,
}

// SAFETY: MPI is initialised at MPI_THREAD_SERIALIZED, which allows calls from any thread as
// long as no two are concurrent; every call through `MpiWorld` holds `lock`.
unsafe impl Send for MpiWorld {}
// SAFETY: as for `Send`: shared references only reach MPI through `lock`.
unsafe impl Sync for MpiWorld {}

/// Whether this process was started by an MPI launcher (`mpirun`, `mpiexec`, `srun`): its
/// environment carries the rank variables of Open MPI or of PMI/PMIx (what the launchers set
/// for each process; a Slurm batch job's own variables do not count).
pub fn launched_by_mpirun() -> bool {
    super::launcher_ranks().is_some()
}

impl MpiWorld {
    /// Initialises MPI. Errors if it is already initialised in this process or the library
    /// cannot give `MPI_THREAD_SERIALIZED`.
    pub fn init() -> Result<Self> {
        let (universe, threading) = mpi::initialize_with_threading(mpi::Threading::Serialized)
            .ok_or_else(|| Error::Distributed {
                rank: 0,
                size: 0,
                message: "MPI is already initialised in this process".into(),
            })?;
        let world = universe.world();
        if threading < mpi::Threading::Serialized {
            return Err(Error::Distributed {
                rank: world.rank() as usize,
                size: world.size() as usize,
                message: format!(
                    "the MPI library gives thread level {threading:?}; the learner needs \
                     Serialized (calls from one thread at a time, not always the main one)"
                ),
            });
        }
        Ok(MpiWorld {
            world,
            lock: Mutex::new(()),
            payload: AtomicU64::new(0),
            _universe: universe,
        })
    }

    /// Ends every rank of the job with `code` (`MPI_Abort`): what a rank that failed calls
    /// after reporting its error, so that the others, waiting in a collective, do not hang.
    pub fn abort(&self, code: i32) -> ! {
        self.world.abort(code)
    }

    fn count(&self, bytes: usize) {
        self.payload.fetch_add(bytes as u64, Ordering::Relaxed);
    }

    /// `MPI_Allreduce` with `MPI_SUM` of `values` into themselves.
    fn sum_in_place<T: Equivalence + Copy>(&self, values: &mut [T]) -> Result<()> {
        let _g = self.guard();
        let send = values.to_vec();
        self.world
            .all_reduce_into(&send[..], values, SystemOperation::sum());
        self.count(std::mem::size_of_val(values));
        Ok(())
    }

    fn guard(&self) -> std::sync::MutexGuard<'_, ()> {
        // A poisoned lock only means another thread panicked holding it; the MPI state is fine.
        self.lock.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl Collective for MpiWorld {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    fn size(&self) -> usize {
        self.world.size() as usize
    }

    fn sum_f64(&self, values: &mut [f64]) -> Result<()> {
        self.sum_in_place(values)
    }

    fn sum_f32(&self, values: &mut [f32]) -> Result<()> {
        self.sum_in_place(values)
    }

    fn gather_bytes(&self, bytes: &[u8]) -> Result<Option<Vec<Vec<u8>>>> {
        let _g = self.guard();
        self.count(bytes.len());
        if self.rank() != 0 {
            self.world.process_at_rank(0).send(bytes);
            return Ok(None);
        }
        let mut all = vec![bytes.to_vec()];
        for r in 1..self.world.size() {
            let (v, _status) = self.world.process_at_rank(r).receive_vec::<u8>();
            all.push(v);
        }
        Ok(Some(all))
    }

    fn payload_bytes(&self) -> u64 {
        self.payload.load(Ordering::Relaxed)
    }
}
