//! ONNX export of a trained policy as deployed: the deterministic actor (the Gaussian means) with
//! the observation normaliser folded in and, for ROA policies, the history encoder `φ` and the
//! history update, so the file computes what [`DeployedPolicy::act`](crate::rl::DeployedPolicy::act)
//! computes from raw observations.
//!
//! The protobuf is written directly (a few varint and length-delimited fields of `onnx.proto`),
//! opset [`OPSET`] (13) of the default domain, IR version [`IR_VERSION`] (7), producer `pfg`.
//!
//! # Inputs and outputs
//!
//! All tensors are `float` (FLOAT, 32 bit), rank 2, with a symbolic batch dimension `batch`
//! (one row per robot / env stream).
//!
//! | name          | shape                  | meaning |
//! |---------------|------------------------|---------|
//! | `obs`         | `(batch, D)`           | raw actor observations (`D` = the env's `actor_obs`) |
//! | `history`     | `(batch, H·D)`         | ROA only: the history state *before* this step (below) |
//! | `actions`     | `(batch, A)`           | the action means (`A` = the env's `actions`), unclipped |
//! | `history_out` | `(batch, H·D)`         | ROA only: the history state *after* this step |
//!
//! # What the graph computes
//!
//! 0. Bad rows replaced as in training and in [`DeployedPolicy::act`](crate::rl::DeployedPolicy::act):
//!    a row with a NaN, an infinity or an entry beyond `ppo.observation_limit` in magnitude
//!    becomes `μ` (the normaliser's mean, as float), the rest pass unchanged
//!    (`IsInf`, `Abs`, `LessOrEqual`, `ReduceSum` over the row, `Where`).
//! 1. `x̂ = clip((obs - μ) · 1/√(σ² + ε), -c, c)` with the saved actor normaliser's mean `μ`,
//!    population variance `σ²`, `ε` and clip `c` ([`RunningNormalizer::normalize`]); by default
//!    ([`NormalizerPrecision::F64`]) in double precision, cast back to float, which reproduces the
//!    normaliser's f64 arithmetic bit for bit. Skipped when the run trained with
//!    `normalize_observations = false`.
//! 2. ROA only: `history_out = [history[:, D..], x̂]`, the last `H` normalised observations, oldest
//!    first: the [`HistoryBuffer`](crate::rl::HistoryBuffer) after its push. Feed `history_out` back
//!    as the next step's `history`; start from zeros and zero an env's row when its episode ends
//!    (as [`DeployedPolicy::reset_envs`](crate::rl::DeployedPolicy::reset_envs)). The latent is
//!    `ẑ = φ(history_out)` and the actor input `[x̂, ẑ]` (concatenated on axis 1).
//! 3. The actor MLP: `Gemm` (`transB = 1`, the candle `(out, in)` weights) per layer, `Elu`
//!    (`alpha = 1`) between hidden layers, a linear output: `actions`.
//!
//! The action noise (`log_std`), the critic and the privileged encoder are not exported. The model's
//! `metadata_props` repeat the sizes (`pfg.actor_dim`, `pfg.actions`, `pfg.history_len`); `pfg
//! export` adds a loco-manipulation run's action map (`pfg.action_mode`, `pfg.action_map`, see
//! [`crate::task::ActionMapSpec`]), and [`onnx_metadata`] reads them back.

use crate::error::{Error, Result};
use crate::rl::normalizer::RunningNormalizer;
use crate::rl::ppo::Ppo;
use candle_core::{DType, Device};
use std::io::Write;
use std::path::Path;

/// The ONNX operator set the export uses (default domain).
pub const OPSET: i64 = 13;
/// The ONNX IR version written (the one of opset 13).
pub const IR_VERSION: i64 = 7;

/// The arithmetic of the folded observation normaliser.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NormalizerPrecision {
    /// Cast to double, normalise and clip in f64, cast back: exactly the crate's arithmetic.
    #[default]
    F64,
    /// Float throughout (mean and `1/√(σ² + ε)` rounded to f32), for runtimes without double
    /// support; may differ from the deployed policy by float rounding.
    F32,
}

/// Export settings.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OnnxOptions {
    /// How the normaliser is computed in the graph. Default [`NormalizerPrecision::F64`].
    pub normalizer: NormalizerPrecision,
}

/// What an export wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct OnnxSummary {
    /// The graph inputs `(name, features)`, each of shape `(batch, features)`.
    pub inputs: Vec<(String, usize)>,
    /// The graph outputs `(name, features)`, each of shape `(batch, features)`.
    pub outputs: Vec<(String, usize)>,
    /// Actor observation size `D`.
    pub actor_dim: usize,
    /// Action count `A`.
    pub actions: usize,
    /// ROA history length `H` (`None` without ROA).
    pub history_len: Option<usize>,
    /// Whether the observation normaliser is folded in (false when the run trained without one).
    pub normalized: bool,
    /// The opset.
    pub opset: i64,
    /// Exported network parameters (weights and biases).
    pub parameters: usize,
    /// Size of the file in bytes.
    pub bytes: usize,
}

impl std::fmt::Display for OnnxSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let list = |v: &[(String, usize)]| {
            v.iter()
                .map(|(n, d)| format!("{n} (batch, {d})"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        write!(
            f,
            "{} -> {}; opset {}; {} parameters; normaliser {}; {} bytes",
            list(&self.inputs),
            list(&self.outputs),
            self.opset,
            self.parameters,
            if self.normalized { "folded" } else { "none" },
            self.bytes
        )
    }
}

/// The ONNX model of `ppo`'s deployed policy for `actor_dim` observations (default options).
pub fn onnx_bytes(ppo: &Ppo, actor_dim: usize) -> Result<Vec<u8>> {
    Ok(onnx_model(ppo, actor_dim, &OnnxOptions::default())?.0)
}

/// Writes the ONNX model of `ppo`'s deployed policy to `path` (atomically, through
/// `<path>.tmp`), default options.
pub fn export_onnx(ppo: &Ppo, actor_dim: usize, path: &Path) -> Result<OnnxSummary> {
    export_onnx_with(ppo, actor_dim, path, &OnnxOptions::default())
}

/// As [`export_onnx`], with options.
pub fn export_onnx_with(
    ppo: &Ppo,
    actor_dim: usize,
    path: &Path,
    options: &OnnxOptions,
) -> Result<OnnxSummary> {
    export_onnx_with_metadata(ppo, actor_dim, path, options, &[])
}

/// As [`export_onnx_with`], with `extra` metadata entries after pfg's own (`pfg export` adds
/// the action map of a loco-manipulation run: `pfg.action_mode`, `pfg.action_map`).
pub fn export_onnx_with_metadata(
    ppo: &Ppo,
    actor_dim: usize,
    path: &Path,
    options: &OnnxOptions,
    extra: &[(String, String)],
) -> Result<OnnxSummary> {
    let (bytes, summary) = onnx_model_with_metadata(ppo, actor_dim, options, extra)?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| Error::Io { path: p, source }
    };
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| {
            f.write_all(&bytes)?;
            f.sync_all()
        })
        .map_err(io(&tmp));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(path)(e)
    })?;
    Ok(summary)
}

/// The ONNX model bytes and their summary. Errors (never panics) when `actor_dim` is not the
/// policy's, when the parameters are missing, inconsistent or not finite, or when the normaliser
/// cannot be applied (a negative or NaN clip).
pub fn onnx_model(
    ppo: &Ppo,
    actor_dim: usize,
    options: &OnnxOptions,
) -> Result<(Vec<u8>, OnnxSummary)> {
    onnx_model_with_metadata(ppo, actor_dim, options, &[])
}

/// As [`onnx_model`], with `extra` metadata entries after pfg's own.
pub fn onnx_model_with_metadata(
    ppo: &Ppo,
    actor_dim: usize,
    options: &OnnxOptions,
    extra: &[(String, String)],
) -> Result<(Vec<u8>, OnnxSummary)> {
    let norm = ppo.normalizers().0;
    if actor_dim == 0 || actor_dim != norm.dim() {
        return Err(Error::Shape {
            what: "ONNX export actor observations".into(),
            expected: format!("the policy's {} features", norm.dim()),
            got: format!("{actor_dim}"),
        });
    }
    let roa = ppo.config().roa.as_ref();
    let latent = roa.map(|r| r.latent_dim).unwrap_or(0);
    let actor = dense_layers(ppo, "actor", actor_dim + latent)?;
    let actions = actor.last().map(|l| l.out).unwrap_or(0);
    let history = match roa {
        Some(r) => {
            let h = dense_layers(ppo, "roa.history", r.history_len * actor_dim)?;
            let out = h.last().map(|l| l.out).unwrap_or(0);
            if out != latent {
                return Err(Error::Shape {
                    what: "ONNX export history encoder output".into(),
                    expected: format!("the latent size {latent}"),
                    got: format!("{out}"),
                });
            }
            Some((r.history_len, h))
        }
        None => None,
    };

    let mut g = Graph::default();
    let normalized = ppo.config().normalize_observations;
    let sane = g.replace_bad_rows(norm, ppo.config().observation_limit, "obs");
    let x = if normalized {
        g.normalizer(norm, &sane, options.normalizer)?
    } else {
        sane
    };
    let mut inputs = vec![("obs".to_string(), actor_dim)];
    let mut outputs = vec![("actions".to_string(), actions)];
    let actor_in = match &history {
        Some((len, layers)) => {
            let w = len * actor_dim;
            if *len > 1 {
                g.init_i64("history.keep_starts", &[actor_dim as i64]);
                g.init_i64("history.keep_ends", &[w as i64]);
                g.init_i64("history.keep_axes", &[1]);
                g.node(
                    "Slice",
                    &[
                        "history",
                        "history.keep_starts",
                        "history.keep_ends",
                        "history.keep_axes",
                    ],
                    "history.kept",
                    &[],
                );
                g.node(
                    "Concat",
                    &["history.kept", &x],
                    "history_out",
                    &[Attr::Int("axis", 1)],
                );
            } else {
                g.node("Identity", &[&x], "history_out", &[]);
            }
            let z = g.mlp("roa.history", layers, "history_out", "history.latent");
            g.node("Concat", &[&x, &z], "actor.input", &[Attr::Int("axis", 1)]);
            inputs.push(("history".into(), w));
            outputs.push(("history_out".into(), w));
            "actor.input".to_string()
        }
        None => x,
    };
    g.mlp("actor", &actor, &actor_in, "actions");

    let docs = |name: &str| match name {
        "obs" => "raw actor observations",
        "history" => {
            "ROA history before this step: the last H normalised observations, oldest first (zeros at an episode start)"
        }
        "actions" => "deterministic actions (the Gaussian means)",
        _ => "ROA history after this step: feed back as the next step's history",
    };
    let mut graph = Pb::default();
    for n in &g.nodes {
        graph.bytes(1, n);
    }
    graph.str(2, "pfg_policy");
    for t in &g.inits {
        graph.bytes(5, t);
    }
    graph.str(
        10,
        "pfg deterministic actor with the observation normaliser (and ROA history encoder) folded in",
    );
    for (name, d) in &inputs {
        graph.msg(11, value_info(name, *d, docs(name)));
    }
    for (name, d) in &outputs {
        graph.msg(12, value_info(name, *d, docs(name)));
    }

    let mut model = Pb::default();
    model.int(1, IR_VERSION);
    model.str(2, "pfg");
    model.str(3, env!("CARGO_PKG_VERSION"));
    model.str(
        6,
        "Deployed pfg policy. Inputs: obs (batch, actor_dim) raw observations [, history (batch, H*actor_dim)]. \
         Outputs: actions (batch, actions) [, history_out (batch, H*actor_dim), the next history].",
    );
    model.msg(7, graph);
    let mut opset = Pb::default();
    opset.str(1, "");
    opset.int(2, OPSET);
    model.msg(8, opset);
    let mut meta = vec![
        ("pfg.actor_dim", actor_dim.to_string()),
        ("pfg.actions", actions.to_string()),
        (
            "pfg.normalizer",
            if normalized { "folded" } else { "none" }.into(),
        ),
    ];
    if let Some((len, _)) = &history {
        meta.push(("pfg.history_len", len.to_string()));
    }
    let meta = meta
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .chain(extra.iter().cloned());
    for (k, v) in meta {
        let mut e = Pb::default();
        e.str(1, &k);
        e.str(2, &v);
        model.msg(14, e);
    }
    let bytes = model.0;
    let summary = OnnxSummary {
        inputs,
        outputs,
        actor_dim,
        actions,
        history_len: history.as_ref().map(|h| h.0),
        normalized,
        opset: OPSET,
        parameters: g.parameters,
        bytes: bytes.len(),
    };
    Ok((bytes, summary))
}

mod graph;
mod protobuf;

use graph::{Attr, Graph, dense_layers, value_info};
use protobuf::Pb;
pub use protobuf::onnx_metadata;
