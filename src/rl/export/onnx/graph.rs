//! The ONNX graph of the deployed actor: its dense layers read from the learner, the nodes and
//! initialisers (bad-row replacement, the normaliser, the MLP), the inputs' and outputs' types.

use super::*;

/// One dense layer `y = x Wᵀ + b`, `W` `(out, in)` row-major.
pub(super) struct Dense {
    pub(super) name: String,
    pub(super) w: Vec<f32>,
    pub(super) b: Vec<f32>,
    pub(super) inp: usize,
    pub(super) out: usize,
}

/// The layers `prefix.l0`, `prefix.l1`, … of the learner, checked to chain from `input` features.
pub(super) fn dense_layers(ppo: &Ppo, prefix: &str, input: usize) -> Result<Vec<Dense>> {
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
pub(super) enum Attr<'a> {
    Int(&'a str, i64),
    Float(&'a str, f32),
}

/// Nodes and initializers, encoded.
#[derive(Default)]
pub(super) struct Graph {
    pub(super) nodes: Vec<Vec<u8>>,
    pub(super) inits: Vec<Vec<u8>>,
    pub(super) parameters: usize,
}

/// ONNX `TensorProto.DataType` codes.
pub(super) const FLOAT: i64 = 1;
pub(super) const INT64: i64 = 7;
pub(super) const DOUBLE: i64 = 11;

impl Graph {
    pub(super) fn node(&mut self, op: &str, inputs: &[&str], output: &str, attrs: &[Attr]) {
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

    pub(super) fn init(&mut self, name: &str, dims: &[usize], data_type: i64, raw: Vec<u8>) {
        let mut t = Pb::default();
        for d in dims {
            t.int(1, *d as i64);
        }
        t.int(2, data_type);
        t.str(8, name);
        t.bytes(9, &raw);
        self.inits.push(t.0);
    }

    pub(super) fn init_f32(&mut self, name: &str, dims: &[usize], v: &[f32]) {
        self.init(
            name,
            dims,
            FLOAT,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        );
    }

    pub(super) fn init_f64(&mut self, name: &str, dims: &[usize], v: &[f64]) {
        self.init(
            name,
            dims,
            DOUBLE,
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        );
    }

    pub(super) fn init_i64(&mut self, name: &str, v: &[i64]) {
        let raw = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.init(name, &[v.len()], INT64, raw);
    }

    /// `input` with every row holding a NaN, an infinity or an entry beyond `limit` in
    /// magnitude replaced by the normaliser's mean (float), as
    /// [`replace_bad_rows`](crate::rl::normalizer::replace_bad_rows); returns the output's name.
    pub(super) fn replace_bad_rows(
        &mut self,
        norm: &RunningNormalizer,
        limit: f64,
        input: &str,
    ) -> String {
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
    pub(super) fn normalizer(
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
    pub(super) fn mlp(
        &mut self,
        prefix: &str,
        layers: &[Dense],
        input: &str,
        output: &str,
    ) -> String {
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
pub(super) fn value_info(name: &str, features: usize, doc: &str) -> Pb {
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
