//! An exported policy run from its ONNX file (feature `onnx`, on by default; the runtime is
//! tract): [`OnnxPolicy`] gives the actions of the file for raw actor observations, the ROA
//! history fed back between calls, as [`crate::rl::DeployedPolicy`] gives them from the checkpoint.
//! The file's metadata ([`crate::rl::onnx::onnx_metadata`]) names its sizes and, for a
//! loco-manipulation run, its action map (`pfg.action_map`).

use crate::error::{Error, Result};
use crate::math::NnReal;
use crate::rl::deploy::ActionSource;
use crate::rl::onnx::onnx_metadata;
use std::path::{Path, PathBuf};
use tract_onnx::prelude::*;

type Plan = TypedRunnableModel<TypedModel>;

/// An ONNX policy for `num_envs` rows per call.
pub struct OnnxPolicy {
    path: PathBuf,
    plan: Plan,
    num_envs: usize,
    actor_dim: usize,
    actions: usize,
    /// The ROA history state `(N, H·D)` fed to the next call (empty without ROA).
    history: Vec<f32>,
    history_width: usize,
    metadata: Vec<(String, String)>,
}

fn runtime_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::InvalidArgument {
        what: path.display().to_string(),
        message: format!("ONNX runtime: {e}"),
    }
}

impl OnnxPolicy {
    /// Loads an ONNX file written by `pfg export` for batches of `num_envs` rows. Its sizes come
    /// from its metadata (`pfg.actor_dim`, `pfg.actions`, `pfg.history_len`); a file without
    /// them is an error naming the file.
    pub fn load(path: &Path, num_envs: usize) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let metadata = onnx_metadata(&bytes).map_err(|m| Error::InvalidArgument {
            what: path.display().to_string(),
            message: m,
        })?;
        let size = |key: &str| -> Result<Option<usize>> {
            match metadata.iter().find(|(k, _)| k == key) {
                None => Ok(None),
                Some((_, v)) => v.parse().map(Some).map_err(|_| Error::InvalidArgument {
                    what: path.display().to_string(),
                    message: format!("metadata {key} = {v:?} is not a size"),
                }),
            }
        };
        let missing = |key: &str| Error::InvalidArgument {
            what: path.display().to_string(),
            message: format!("no {key} in the metadata: not a file of `pfg export`"),
        };
        let actor_dim = size("pfg.actor_dim")?.ok_or_else(|| missing("pfg.actor_dim"))?;
        let actions = size("pfg.actions")?.ok_or_else(|| missing("pfg.actions"))?;
        let history_len = size("pfg.history_len")?.unwrap_or(0);
        let bad_meta = |m: String| Error::InvalidArgument {
            what: path.display().to_string(),
            message: m,
        };
        if actor_dim == 0 || actor_dim > 1 << 20 || actions == 0 || actions > 1 << 20 {
            return Err(bad_meta(format!(
                "metadata sizes pfg.actor_dim = {actor_dim}, pfg.actions = {actions} out of range"
            )));
        }
        let history_width = history_len
            .checked_mul(actor_dim)
            .filter(|w| *w <= 1 << 24)
            .ok_or_else(|| {
                bad_meta(format!(
                    "metadata pfg.history_len = {history_len} out of range"
                ))
            })?;
        if num_envs == 0 {
            return Err(Error::InvalidArgument {
                what: "OnnxPolicy num_envs".into(),
                message: "must be at least 1".into(),
            });
        }
        let model = tract_onnx::onnx()
            .model_for_read(&mut bytes.as_slice())
            .map_err(|e| runtime_err(path, e))?;
        let want = if history_width > 0 { 2 } else { 1 };
        if model.inputs.len() != want || model.outputs.len() != want {
            return Err(bad_meta(format!(
                "the graph has {} inputs and {} outputs; its metadata (pfg.history_len = \
                 {history_len}) says {want} of each",
                model.inputs.len(),
                model.outputs.len()
            )));
        }
        let mut model = model
            .with_input_fact(0, f32::fact([num_envs, actor_dim]).into())
            .map_err(|e| runtime_err(path, e))?;
        if history_width > 0 {
            model = model
                .with_input_fact(1, f32::fact([num_envs, history_width]).into())
                .map_err(|e| runtime_err(path, e))?;
        }
        let plan = model
            .into_optimized()
            .and_then(|m| m.into_runnable())
            .map_err(|e| runtime_err(path, e))?;
        Ok(OnnxPolicy {
            path: path.to_path_buf(),
            plan,
            num_envs,
            actor_dim,
            actions,
            history: vec![0.0; num_envs * history_width],
            history_width,
            metadata,
        })
    }

    /// The file's metadata entries (`pfg.*` keys), in file order.
    pub fn metadata(&self) -> &[(String, String)] {
        &self.metadata
    }

    /// The value of one metadata key.
    pub fn metadata_value(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// Actor observation size `D`.
    pub fn actor_dim(&self) -> usize {
        self.actor_dim
    }
}

impl ActionSource for OnnxPolicy {
    fn actions(&mut self, actor_obs: &[NnReal]) -> Result<Vec<NnReal>> {
        let (n, d) = (self.num_envs, self.actor_dim);
        if actor_obs.len() != n * d {
            return Err(Error::len_mismatch(
                "ONNX policy observations (num_envs × actor_dim)",
                n * d,
                actor_obs.len(),
            ));
        }
        let obs = tract_ndarray::Array2::from_shape_vec((n, d), actor_obs.to_vec())
            .map_err(|e| runtime_err(&self.path, e))?;
        let mut inputs: TVec<TValue> = tvec!(Tensor::from(obs).into());
        if self.history_width > 0 {
            let h = tract_ndarray::Array2::from_shape_vec(
                (n, self.history_width),
                self.history.clone(),
            )
            .map_err(|e| runtime_err(&self.path, e))?;
            inputs.push(Tensor::from(h).into());
        }
        let out = self
            .plan
            .run(inputs)
            .map_err(|e| runtime_err(&self.path, e))?;
        let view = out
            .first()
            .ok_or_else(|| runtime_err(&self.path, "no actions output"))?
            .to_array_view::<f32>()
            .map_err(|e| runtime_err(&self.path, e))?;
        let actions: Vec<NnReal> = view.iter().copied().collect();
        if actions.len() != n * self.actions {
            return Err(Error::len_mismatch(
                "ONNX policy actions",
                n * self.actions,
                actions.len(),
            ));
        }
        if self.history_width > 0 {
            let h = out
                .get(1)
                .ok_or_else(|| runtime_err(&self.path, "no history_out output"))?
                .to_array_view::<f32>()
                .map_err(|e| runtime_err(&self.path, e))?;
            let h: Vec<f32> = h.iter().copied().collect();
            if h.len() != self.history.len() {
                return Err(Error::len_mismatch(
                    "ONNX policy history_out",
                    self.history.len(),
                    h.len(),
                ));
            }
            self.history = h;
        }
        Ok(actions)
    }

    fn reset_envs(&mut self, ids: &[usize]) {
        let w = self.history_width;
        for &i in ids.iter().filter(|&&i| i < self.num_envs) {
            self.history[i * w..(i + 1) * w].fill(0.0);
        }
    }
}
