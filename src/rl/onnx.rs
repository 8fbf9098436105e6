//! ONNX export of a trained policy as deployed: the deterministic actor (the Gaussian means) with
//! the observation normaliser folded in and, for ROA policies, the history encoder `φ` and the
//! history update, so the file computes what [`DeployedPolicy::act`](super::DeployedPolicy::act)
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
//! 0. Bad rows replaced as in training and in [`DeployedPolicy::act`](super::DeployedPolicy::act):
//!    a row with a NaN, an infinity or an entry beyond `ppo.observation_limit` in magnitude
//!    becomes `μ` (the normaliser's mean, as float), the rest pass unchanged
//!    (`IsInf`, `Abs`, `LessOrEqual`, `ReduceSum` over the row, `Where`).
//! 1. `x̂ = clip((obs - μ) · 1/√(σ² + ε), -c, c)` with the saved actor normaliser's mean `μ`,
//!    population variance `σ²`, `ε` and clip `c` ([`RunningNormalizer::normalize`]); by default
//!    ([`NormalizerPrecision::F64`]) in double precision, cast back to float, which reproduces the
//!    normaliser's f64 arithmetic bit for bit. Skipped when the run trained with
//!    `normalize_observations = false`.
//! 2. ROA only: `history_out = [history[:, D..], x̂]`, the last `H` normalised observations, oldest
//!    first: the [`HistoryBuffer`](super::HistoryBuffer) after its push. Feed `history_out` back
//!    as the next step's `history`; start from zeros and zero an env's row when its episode ends
//!    (as [`DeployedPolicy::reset_envs`](super::DeployedPolicy::reset_envs)). The latent is
//!    `ẑ = φ(history_out)` and the actor input `[x̂, ẑ]` (concatenated on axis 1).
//! 3. The actor MLP: `Gemm` (`transB = 1`, the candle `(out, in)` weights) per layer, `Elu`
//!    (`alpha = 1`) between hidden layers, a linear output: `actions`.
//!
//! The action noise (`log_std`), the critic and the privileged encoder are not exported. The model's
//! `metadata_props` repeat the sizes (`pfg.actor_dim`, `pfg.actions`, `pfg.history_len`); `pfg
//! export` adds a loco-manipulation run's action map (`pfg.action_mode`, `pfg.action_map`, see
//! [`crate::task::ActionMapSpec`]), and [`onnx_metadata`] reads them back.

use super::normalizer::RunningNormalizer;
use super::ppo::Ppo;
use crate::error::{Error, Result};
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

/// The `metadata_props` of an ONNX model (`ModelProto` field 14, each a `StringStringEntryProto`
/// of key (1) and value (2)), in file order. A malformed protobuf is an error saying what is
/// wrong (a truncated field or varint, an unknown wire type, a string that is not UTF-8).
pub fn onnx_metadata(bytes: &[u8]) -> std::result::Result<Vec<(String, String)>, String> {
    let mut out = Vec::new();
    for (field, value) in pb_fields(bytes)? {
        if let (14, PbValue::Bytes(entry)) = (field, value) {
            let (mut key, mut val) = (String::new(), String::new());
            for (f, v) in pb_fields(entry)? {
                let text = |v: PbValue| match v {
                    PbValue::Bytes(b) => String::from_utf8(b.to_vec())
                        .map_err(|_| "a metadata string is not UTF-8".to_string()),
                    PbValue::Other => Err("a metadata entry field is not a string".to_string()),
                };
                match f {
                    1 => key = text(v)?,
                    2 => val = text(v)?,
                    _ => {}
                }
            }
            out.push((key, val));
        }
    }
    Ok(out)
}

/// A protobuf field's value: length-delimited bytes, or another wire type (skipped).
enum PbValue<'a> {
    Bytes(&'a [u8]),
    Other,
}

/// The top-level fields of a protobuf message.
fn pb_fields(mut b: &[u8]) -> std::result::Result<Vec<(u64, PbValue<'_>)>, String> {
    fn varint(b: &mut &[u8], total: usize) -> std::result::Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&byte, rest) = b.split_first().ok_or_else(|| {
                format!("protobuf ends inside a varint at byte {}", total - b.len())
            })?;
            *b = rest;
            v |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err("protobuf varint longer than 10 bytes".into())
    }
    let total = b.len();
    let mut out = Vec::new();
    while !b.is_empty() {
        let key = varint(&mut b, total)?;
        let (field, wire) = (key >> 3, key & 7);
        let skip = |b: &mut &[u8], n: usize| -> std::result::Result<(), String> {
            if b.len() < n {
                return Err(format!("protobuf field {field} runs past the end"));
            }
            *b = &b[n..];
            Ok(())
        };
        match wire {
            0 => {
                varint(&mut b, total)?;
                out.push((field, PbValue::Other));
            }
            1 => {
                skip(&mut b, 8)?;
                out.push((field, PbValue::Other));
            }
            2 => {
                let n = varint(&mut b, total)? as usize;
                if b.len() < n {
                    return Err(format!("protobuf field {field} runs past the end"));
                }
                let (v, rest) = b.split_at(n);
                b = rest;
                out.push((field, PbValue::Bytes(v)));
            }
            5 => {
                skip(&mut b, 4)?;
                out.push((field, PbValue::Other));
            }
            w => {
                return Err(format!(
                    "protobuf wire type {w} at byte {}",
                    total - b.len()
                ));
            }
        }
    }
    Ok(out)
}

/// One dense layer `y = x Wᵀ + b`, `W` `(out, in)` row-major.
struct Dense {
    name: String,
    w: Vec<f32>,
    b: Vec<f32>,
    inp: usize,
    out: usize,
}

/// The layers `prefix.l0`, `prefix.l1`, … of the learner, checked to chain from `input` features.
fn dense_layers(ppo: &Ppo, prefix: &str, input: usize) -> Result<Vec<Dense>> {
    let data = ppo
        .varmap()
        .data()
        .lock()
        .map_err(|_| Error::InvalidArgument {
            what: "policy parameters".into(),
            message: "parameter store is poisoned".into(),
        })?;
    let read = |name: &str| -> Result<Option<(Vec<usize>, Vec<f32>)>> {
        let Some(var) = data.get(name) else {
            return Ok(None);
        };
        let t = var
            .as_tensor()
            .to_device(&Device::Cpu)?
            .to_dtype(DType::F32)?;
        let dims = t.dims().to_vec();
        let values = t.flatten_all()?.to_vec1::<f32>()?;
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: format!("policy parameter {name}"),
                value: v.to_string(),
            });
        }
        Ok(Some((dims, values)))
    };
    let mut layers: Vec<Dense> = Vec::new();
    let mut width = input;
    for i in 0.. {
        let name = format!("{prefix}.l{i}");
        let Some((wd, w)) = read(&format!("{name}.weight"))? else {
            break;
        };
        let bias = read(&format!("{name}.bias"))?;
        let out = wd.first().copied().unwrap_or(0);
        match (&wd[..], &bias) {
            ([o, inp], Some((bd, _))) if *inp == width && bd[..] == [*o] && *o > 0 => {}
            _ => {
                return Err(Error::Shape {
                    what: format!("policy layer {name}"),
                    expected: format!("weight (out, {width}) and bias (out)"),
                    got: format!(
                        "weight {wd:?}, bias {:?}",
                        bias.as_ref().map(|b| b.0.clone())
                    ),
                });
            }
        }
        let b = bias.map(|b| b.1).unwrap_or_default();
        layers.push(Dense {
            name,
            w,
            b,
            inp: width,
            out,
        });
        width = out;
    }
    if layers.is_empty() {
        return Err(Error::InvalidArgument {
            what: "policy parameters".into(),
            message: format!("the learner has no layers named {prefix}.l0, {prefix}.l1, ..."),
        });
    }
    Ok(layers)
}

/// An ONNX attribute.
enum Attr<'a> {
    Int(&'a str, i64),
    Float(&'a str, f32),
}

/// Nodes and initializers, encoded.
#[derive(Default)]
struct Graph {
    nodes: Vec<Vec<u8>>,
    inits: Vec<Vec<u8>>,
    parameters: usize,
}

/// ONNX `TensorProto.DataType` codes.
const FLOAT: i64 = 1;
const INT64: i64 = 7;
const DOUBLE: i64 = 11;

impl Graph {
    fn node(&mut self, op: &str, inputs: &[&str], output: &str, attrs: &[Attr]) {
        let mut n = Pb::default();
        for i in inputs {
            n.str(1, i);
        }
        n.str(2, output);
        n.str(3, &format!("{output}.{op}"));
        n.str(4, op);
        for a in attrs {
            let mut p = Pb::default();
            match a {
                Attr::Int(name, v) => {
                    p.str(1, name);
                    p.int(3, *v);
                    p.int(20, 2);
                }
                Attr::Float(name, v) => {
                    p.str(1, name);
                    p.float(2, *v);
                    p.int(20, 1);
                }
            }
            n.msg(5, p);
        }
        self.nodes.push(n.0);
    }

    fn init(&mut self, name: &str, dims: &[usize], data_type: i64, raw: Vec<u8>) {
        let mut t = Pb::default();
        for d in dims {
            t.int(1, *d as i64);
        }
        t.int(2, data_type);
        t.str(8, name);
        t.bytes(9, &raw);
        self.inits.push(t.0);
    }

    fn init_f32(&mut self, name: &str, dims: &[usize], v: &[f32]) {
        self.init(
            name,
            dims,
            FLOAT,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        );
    }

    fn init_f64(&mut self, name: &str, dims: &[usize], v: &[f64]) {
        self.init(
            name,
            dims,
            DOUBLE,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        );
    }

    fn init_i64(&mut self, name: &str, v: &[i64]) {
        let raw = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.init(name, &[v.len()], INT64, raw);
    }

    /// `input` with every row holding a NaN, an infinity or an entry beyond `limit` in
    /// magnitude replaced by the normaliser's mean (float), as
    /// [`replace_bad_rows`](super::normalizer::replace_bad_rows); returns the output's name.
    fn replace_bad_rows(&mut self, norm: &RunningNormalizer, limit: f64, input: &str) -> String {
        let mean: Vec<f32> = norm.mean().iter().map(|m| *m as f32).collect();
        self.init_f32("sanitize.mean", &[norm.dim()], &mean);
        // An f32 limit at or above the f64 one accepts what training accepts (|v| as f64 ≤
        // limit), up to the f32 rounding of the limit itself.
        self.init_f32("sanitize.limit", &[], &[limit as f32]);
        self.init_f32("sanitize.zero", &[], &[0.0]);
        self.init_i64("sanitize.axes", &[1]);
        self.node("Abs", &[input], "sanitize.abs", &[]);
        // NaN compares false, so a NaN entry is not "within".
        self.node(
            "LessOrEqual",
            &["sanitize.abs", "sanitize.limit"],
            "sanitize.within",
            &[],
        );
        self.node("IsInf", &[input], "sanitize.inf", &[]);
        self.node("Not", &["sanitize.inf"], "sanitize.not_inf", &[]);
        self.node(
            "And",
            &["sanitize.within", "sanitize.not_inf"],
            "sanitize.good",
            &[],
        );
        self.node("Not", &["sanitize.good"], "sanitize.bad", &[]);
        self.node(
            "Cast",
            &["sanitize.bad"],
            "sanitize.bad_f",
            &[Attr::Int("to", FLOAT)],
        );
        self.node(
            "ReduceSum",
            &["sanitize.bad_f", "sanitize.axes"],
            "sanitize.bad_count",
            &[Attr::Int("keepdims", 1)],
        );
        self.node(
            "Greater",
            &["sanitize.bad_count", "sanitize.zero"],
            "sanitize.bad_row",
            &[],
        );
        let out = "obs_sanitized".to_string();
        self.node(
            "Where",
            &["sanitize.bad_row", "sanitize.mean", input],
            &out,
            &[],
        );
        out
    }

    /// The normaliser on `input`; returns the name of the normalised float tensor.
    fn normalizer(
        &mut self,
        norm: &RunningNormalizer,
        input: &str,
        precision: NormalizerPrecision,
    ) -> Result<String> {
        let d = norm.dim();
        let clip = norm.clip;
        if clip.is_nan() || clip < 0.0 {
            return Err(Error::InvalidArgument {
                what: "actor normaliser clip".into(),
                message: format!("must be >= 0 (or infinite), got {clip}"),
            });
        }
        let inv: Vec<f64> = norm
            .variance()
            .iter()
            .map(|v| 1.0 / (v + norm.epsilon).sqrt())
            .collect();
        if let Some(j) = inv.iter().position(|v| v.is_nan()) {
            return Err(Error::NonFinite {
                what: format!("actor normaliser 1/sqrt(var + eps) of feature {j}"),
                value: inv[j].to_string(),
            });
        }
        let out = "obs_normalized".to_string();
        match precision {
            NormalizerPrecision::F64 => {
                self.init_f64("normalizer.mean", &[d], norm.mean());
                self.init_f64("normalizer.inv_std", &[d], &inv);
                self.init_f64("normalizer.min", &[], &[-clip]);
                self.init_f64("normalizer.max", &[], &[clip]);
                self.node("Cast", &[input], "obs.f64", &[Attr::Int("to", DOUBLE)]);
                self.node("Sub", &["obs.f64", "normalizer.mean"], "obs.centred", &[]);
                let clip_in = ["obs.scaled", "normalizer.min", "normalizer.max"];
                self.node(
                    "Mul",
                    &["obs.centred", "normalizer.inv_std"],
                    clip_in[0],
                    &[],
                );
                self.node("Clip", &clip_in, "obs.clipped", &[]);
                self.node("Cast", &["obs.clipped"], &out, &[Attr::Int("to", FLOAT)]);
            }
            NormalizerPrecision::F32 => {
                let f = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<_>>();
                self.init_f32("normalizer.mean", &[d], &f(norm.mean()));
                self.init_f32("normalizer.inv_std", &[d], &f(&inv));
                self.init_f32("normalizer.min", &[], &[-clip as f32]);
                self.init_f32("normalizer.max", &[], &[clip as f32]);
                self.node("Sub", &[input, "normalizer.mean"], "obs.centred", &[]);
                let clip_in = ["obs.scaled", "normalizer.min", "normalizer.max"];
                self.node(
                    "Mul",
                    &["obs.centred", "normalizer.inv_std"],
                    clip_in[0],
                    &[],
                );
                self.node("Clip", &clip_in, &out, &[]);
            }
        }
        Ok(out)
    }

    /// The MLP `layers` from `input` to the tensor named `output`; returns `output`.
    fn mlp(&mut self, prefix: &str, layers: &[Dense], input: &str, output: &str) -> String {
        let mut h = input.to_string();
        for (i, l) in layers.iter().enumerate() {
            let (wn, bn) = (format!("{}.weight", l.name), format!("{}.bias", l.name));
            self.init_f32(&wn, &[l.out, l.inp], &l.w);
            self.init_f32(&bn, &[l.out], &l.b);
            self.parameters += l.w.len() + l.b.len();
            let last = i + 1 == layers.len();
            let z = if last {
                output.to_string()
            } else {
                format!("{prefix}.l{i}.linear")
            };
            self.node("Gemm", &[&h, &wn, &bn], &z, &[Attr::Int("transB", 1)]);
            h = if last {
                z
            } else {
                let a = format!("{prefix}.l{i}.elu");
                self.node("Elu", &[&z], &a, &[Attr::Float("alpha", 1.0)]);
                a
            };
        }
        h
    }
}

/// A `ValueInfoProto` for a float tensor `(batch, features)`.
fn value_info(name: &str, features: usize, doc: &str) -> Pb {
    let mut batch = Pb::default();
    batch.str(2, "batch");
    let mut feat = Pb::default();
    feat.int(1, features as i64);
    let mut shape = Pb::default();
    shape.msg(1, batch);
    shape.msg(1, feat);
    let mut tensor = Pb::default();
    tensor.int(1, FLOAT);
    tensor.msg(2, shape);
    let mut ty = Pb::default();
    ty.msg(1, tensor);
    let mut v = Pb::default();
    v.str(1, name);
    v.msg(2, ty);
    v.str(3, doc);
    v
}

/// A protobuf message being encoded.
#[derive(Default)]
struct Pb(Vec<u8>);

impl Pb {
    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }

    fn key(&mut self, field: u32, wire: u8) {
        self.varint(((field as u64) << 3) | wire as u64);
    }

    /// An `int64`/`int32`/enum field (wire type 0; negatives as ten-byte two's complement).
    fn int(&mut self, field: u32, v: i64) {
        self.key(field, 0);
        self.varint(v as u64);
    }

    /// A `float` field (wire type 5).
    fn float(&mut self, field: u32, v: f32) {
        self.key(field, 5);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    /// A length-delimited field (wire type 2): bytes, a string or an encoded message.
    fn bytes(&mut self, field: u32, b: &[u8]) {
        self.key(field, 2);
        self.varint(b.len() as u64);
        self.0.extend_from_slice(b);
    }

    fn str(&mut self, field: u32, s: &str) {
        self.bytes(field, s.as_bytes());
    }

    fn msg(&mut self, field: u32, m: Pb) {
        self.bytes(field, &m.0);
    }
}
