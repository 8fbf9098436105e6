//! The learner's checkpoint: parameters and Adam moments in a safetensors file (written
//! atomically), the rest as the derived [`LearnerState`] (JSON), and restoring both with every
//! size checked against the learner before anything is replaced.

use crate::error::{Error, Result};
use crate::rl::normalizer::RunningNormalizer;
use crate::rl::optim::Adam;
use crate::rl::ppo::Ppo;
use crate::rl::roa::HistoryBuffer;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The learner's state besides its tensors (parameters and Adam moments, in the safetensors
/// file): what `checkpoint.json` stores under `learner`. Field names are the JSON keys, in
/// the order the earlier hand-written JSON had (alphabetical).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LearnerState {
    /// The actor observations' running normaliser.
    pub actor_normalizer: RunningNormalizer,
    /// Adam's step count.
    pub adam_step: u64,
    /// The critic observations' running normaliser.
    pub critic_normalizer: RunningNormalizer,
    /// The discounted return of every env and stream `(N, heads)` (`reward_scaling`; absent in
    /// checkpoints written before it existed).
    #[serde(default)]
    pub discounted_return: Option<Vec<f64>>,
    /// Running episode return of every env and stream `(N, heads)`.
    pub episode_acc: Vec<f64>,
    /// Updates done.
    pub iterations: u64,
    /// The current learning rate.
    pub learning_rate: f64,
    /// Statistics of the discounted returns per stream (absent in older checkpoints).
    #[serde(default)]
    pub return_normalizer: Option<RunningNormalizer>,
    /// The action-sampling RNG.
    pub rng: ChaCha8Rng,
    /// The history encoder's Adam step count (ROA; `null` otherwise).
    pub roa_adam_step: Option<u64>,
    /// The observation histories (ROA; `null` otherwise), as a [`HistoryBuffer`]'s JSON:
    /// decoded only by a learner with ROA encoders, so a learner without them ignores it.
    pub roa_history: Option<serde_json::Value>,
}

impl Ppo {
    /// Writes parameters and Adam moments to `tensors` (safetensors, atomically) and returns the
    /// rest of the learner state (learning rate, Adam step, RNG, normalisers) as JSON.
    pub fn save_state(&self, tensors: &std::path::Path) -> Result<serde_json::Value> {
        let mut map = std::collections::HashMap::new();
        let mut groups = vec![(&self.names, &self.vars, &self.opt)];
        if let Some(r) = &self.roa {
            groups.push((&r.names, &r.vars, &r.opt));
        }
        for (names, vars, opt) in groups {
            let (m, v) = opt.moments();
            for (i, (name, var)) in names.iter().zip(vars).enumerate() {
                map.insert(format!("param.{name}"), var.as_tensor().clone());
                map.insert(format!("adam_m.{name}"), m[i].clone());
                map.insert(format!("adam_v.{name}"), v[i].clone());
            }
        }
        let tmp = tensors.with_extension("safetensors.tmp");
        candle_core::safetensors::save(&map, &tmp)?;
        std::fs::rename(&tmp, tensors).map_err(|source| Error::Io {
            path: tensors.into(),
            source,
        })?;
        serde_json::to_value(self.learner_state()).map_err(|e| Error::InvalidArgument {
            what: "learner state".into(),
            message: e.to_string(),
        })
    }

    /// The learner's state besides its tensors, as a checkpoint stores it.
    pub fn learner_state(&self) -> LearnerState {
        LearnerState {
            actor_normalizer: self.actor_norm.clone(),
            adam_step: self.opt.step,
            critic_normalizer: self.critic_norm.clone(),
            discounted_return: Some(self.discounted_return.clone()),
            episode_acc: self.episode_acc.clone(),
            iterations: self.iterations,
            learning_rate: self.lr,
            return_normalizer: Some(self.return_norm.clone()),
            rng: self.rng.clone(),
            roa_adam_step: self.roa.as_ref().map(|r| r.opt.step),
            roa_history: self
                .roa
                .as_ref()
                .and_then(|r| serde_json::to_value(&r.history).ok()),
        }
    }

    /// Restores what [`Ppo::save_state`] wrote. The learner must have been built with the same
    /// configuration (the tensors are checked by name and shape).
    ///
    /// For a resume: the per-env state (running episode returns, ROA histories) must match
    /// this learner's number of envs, else the error names the field.
    pub fn load_state(
        &mut self,
        tensors: &std::path::Path,
        state: &serde_json::Value,
    ) -> Result<()> {
        self.load(tensors, state, true)
    }

    /// As [`Ppo::load_state`] for a learner built for another number of envs (evaluation,
    /// deployment): parameters, Adam moments, normalisers, learning rate and RNG are restored;
    /// the per-env state (running episode returns, ROA histories) starts empty.
    pub fn load_learner(
        &mut self,
        tensors: &std::path::Path,
        state: &serde_json::Value,
    ) -> Result<()> {
        self.load(tensors, state, false)
    }

    fn load(
        &mut self,
        tensors: &std::path::Path,
        state: &serde_json::Value,
        per_env: bool,
    ) -> Result<()> {
        if !tensors.is_file() {
            return Err(Error::Io {
                path: tensors.into(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "checkpoint tensors not found",
                ),
            });
        }
        let map = candle_core::safetensors::load(tensors, &self.dev)?;
        let get = |key: String| {
            map.get(&key)
                .cloned()
                .ok_or_else(|| Error::InvalidArgument {
                    what: format!("checkpoint {}", tensors.display()),
                    message: format!("missing tensor '{key}'"),
                })
        };
        let restore = |names: &[String], vars: &[candle_core::Var], opt: &mut Adam| -> Result<()> {
            let mut m = Vec::new();
            let mut v = Vec::new();
            for (name, var) in names.iter().zip(vars) {
                let p = get(format!("param.{name}"))?;
                if p.dims() != var.as_tensor().dims() {
                    return Err(Error::Shape {
                        what: format!("checkpoint parameter '{name}'"),
                        expected: format!("{:?}", var.as_tensor().dims()),
                        got: format!("{:?}", p.dims()),
                    });
                }
                var.set(&p)?;
                m.push(get(format!("adam_m.{name}"))?);
                v.push(get(format!("adam_v.{name}"))?);
            }
            opt.set_moments(m, v)
        };
        // Decoded and size-checked before anything below is replaced.
        let LearnerState {
            actor_normalizer: actor_norm,
            adam_step,
            critic_normalizer: critic_norm,
            discounted_return,
            episode_acc,
            iterations,
            learning_rate: lr,
            return_normalizer: return_norm,
            rng,
            roa_adam_step,
            roa_history,
        } = self.decode_state(state)?;
        let size = |k: &str, got: usize, want: usize, means: &str| -> Result<()> {
            if got == want {
                Ok(())
            } else {
                Err(Error::InvalidArgument {
                    what: format!("checkpoint state field '{k}'"),
                    message: format!(
                        "has {got} values where this learner has {want} ({means}): the \
                         checkpoint was written for another configuration"
                    ),
                })
            }
        };
        if per_env {
            size(
                "episode_acc",
                episode_acc.len(),
                self.episode_acc.len(),
                "num_envs × reward streams",
            )?;
        }
        actor_norm.check("checkpoint state field 'actor_normalizer'")?;
        critic_norm.check("checkpoint state field 'critic_normalizer'")?;
        size(
            "actor_normalizer",
            actor_norm.dim(),
            self.actor_norm.dim(),
            "actor observation size",
        )?;
        size(
            "critic_normalizer",
            critic_norm.dim(),
            self.critic_norm.dim(),
            "critic observation size",
        )?;
        if let Some(n) = &return_norm {
            n.check("checkpoint state field 'return_normalizer'")?;
            size(
                "return_normalizer",
                n.dim(),
                self.return_norm.dim(),
                "reward streams",
            )?;
        }
        if let (true, Some(d)) = (per_env, &discounted_return) {
            size(
                "discounted_return",
                d.len(),
                self.discounted_return.len(),
                "num_envs × reward streams",
            )?;
        }
        let mut roa_state = None;
        if let Some(r) = self.roa.as_ref() {
            let missing = |k: &str| Error::InvalidArgument {
                what: "checkpoint state".into(),
                message: format!("missing field '{k}' (the learner has ROA encoders)"),
            };
            let step = roa_adam_step.ok_or_else(|| missing("roa_adam_step"))?;
            let history: HistoryBuffer =
                serde_json::from_value(roa_history.ok_or_else(|| missing("roa_history"))?)
                    .map_err(|e| Error::InvalidArgument {
                        what: "checkpoint state field 'roa_history'".into(),
                        message: e.to_string(),
                    })?;
            let (got, want) = (history.shape(), r.history.shape());
            if per_env && got != want {
                return Err(Error::InvalidArgument {
                    what: "checkpoint state field 'roa_history'".into(),
                    message: format!(
                        "(history length, observation size, values) = {got:?} where this learner \
                         has {want:?}: the checkpoint was written for another configuration"
                    ),
                });
            }
            roa_state = Some((step, history));
        }
        // The tensors (checked by name and shape), then the state.
        restore(&self.names, &self.vars, &mut self.opt)?;
        if let Some(r) = self.roa.as_mut() {
            restore(&r.names, &r.vars, &mut r.opt)?;
            if let Some((step, history)) = roa_state {
                r.opt.step = step;
                if per_env {
                    r.history = history;
                }
            }
        }
        self.lr = lr;
        self.opt.lr = lr;
        self.opt.step = adam_step;
        self.rng = rng;
        self.iterations = iterations;
        if per_env {
            self.episode_acc = episode_acc;
        }
        self.actor_norm = actor_norm;
        self.critic_norm = critic_norm;
        if let Some(n) = return_norm {
            self.return_norm = n;
        }
        if let (true, Some(d)) = (per_env, discounted_return) {
            self.discounted_return = d;
        }
        Ok(())
    }

    /// Decodes a checkpoint's learner state; a field that does not decode is named (found by
    /// swapping the checkpoint's fields one at a time into this learner's own, valid state).
    fn decode_state(&self, state: &serde_json::Value) -> Result<LearnerState> {
        let err = match serde_json::from_value::<LearnerState>(state.clone()) {
            Ok(s) => return Ok(s),
            Err(e) => e,
        };
        let own = serde_json::to_value(self.learner_state()).ok();
        if let (Some(obj), Some(serde_json::Value::Object(good))) = (state.as_object(), own) {
            for (k, v) in obj {
                let mut probe = good.clone();
                probe.insert(k.clone(), v.clone());
                if let Err(e) = serde_json::from_value::<LearnerState>(probe.into()) {
                    return Err(Error::InvalidArgument {
                        what: format!("checkpoint state field '{k}'"),
                        message: e.to_string(),
                    });
                }
            }
        }
        Err(Error::InvalidArgument {
            what: "checkpoint state".into(),
            message: err.to_string(),
        })
    }
}
