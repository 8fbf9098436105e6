//! What leaves training: the deployed policy ([`DeployedPolicy`](crate::rl::DeployedPolicy):
//! the normalised, deterministic actor with its ROA history), its ONNX export ([`onnx`]) and the
//! runtime that runs an exported file ([`onnx_runtime`], feature `onnx`).

pub(super) mod deploy;
pub mod onnx;
#[cfg(feature = "onnx")]
pub mod onnx_runtime;
