//! Where the networks and the PPO update run.
//!
//! Rollouts always run on the CPU (the simulator is rapier); the actor is evaluated there each
//! control step on the device chosen here and the update's minibatches are moved to it.

use crate::error::{Error, Result};
use candle_core::Device;
use serde::{Deserialize, Serialize};

/// The compute device of the learner. In TOML: `device = "cpu"` (default) or
/// `device = { cuda = 0 }` (GPU 0; needs `--features cuda`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ComputeDevice {
    /// The CPU (bit-reproducible for a seed and thread count).
    #[default]
    Cpu,
    /// The CUDA GPU with this ordinal.
    Cuda(usize),
}

impl ComputeDevice {
    /// The candle device; a clear error when CUDA was asked for but is not compiled in or
    /// the GPU cannot be opened.
    pub fn device(&self) -> Result<Device> {
        match self {
            ComputeDevice::Cpu => Ok(Device::Cpu),
            ComputeDevice::Cuda(i) => {
                if !cfg!(feature = "cuda") {
                    return Err(Error::InvalidArgument {
                        what: "ppo.device".into(),
                        message: format!(
                            "{{ cuda = {i} }} needs pfg built with `--features cuda` \
                             (this build is CPU-only); use device = \"cpu\""
                        ),
                    });
                }
                Device::new_cuda(*i).map_err(|e| Error::InvalidArgument {
                    what: "ppo.device".into(),
                    message: format!("cannot open CUDA device {i}: {e}"),
                })
            }
        }
    }
}
