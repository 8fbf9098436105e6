//! Left–right mirror symmetry for PPO (Mittal et al., *Symmetry Considerations for Learning
//! Task Symmetric Robot Policies*, ICRA 2024): the data augmentation that doubles every
//! minibatch with its mirrored observations and actions, and the mirror loss
//! `c · mean‖μ(mirror o) − sg(mirror μ(o))‖²` that asks the actor to commute with the mirror.
//!
//! A mirror acts on a vector as a [`SignedPermutation`]: `y_i = s_i x_{π(i)}`. The
//! environment supplies the three maps ([`MirrorMaps`]: actor observation, critic observation,
//! action; [`crate::rl::VecEnv::mirror_maps`]); [`SymmetryConfig`] turns the two parts on.

use crate::error::{Error, Result};
use crate::math::NnReal;
use crate::rl::normalizer::RunningNormalizer;
use candle_core::Tensor;
use serde::{Deserialize, Serialize};

/// How PPO uses the env's mirror (`[ppo.symmetry]`; off when the section is absent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SymmetryConfig {
    /// Double every minibatch with its mirror: observations and actions mirrored; the acting
    /// policy's log-probabilities, values, advantages and returns repeated (rsl_rl's
    /// `use_data_augmentation`). The KL of the adaptive learning rate is measured on the
    /// original half. Default true.
    pub augmentation: bool,
    /// Weight `c ≥ 0` of the mirror loss `c · mean_{rows, actions} (μ(mirror o) − sg(mirror
    /// μ(o)))²` added to the actor's loss (rsl_rl's `mirror_loss_coeff`); 0 leaves it out of
    /// the gradient (`log.csv`'s `mirror_loss` still reports it). Default 0.
    pub mirror_loss_coef: f64,
}

impl Default for SymmetryConfig {
    fn default() -> Self {
        SymmetryConfig {
            augmentation: true,
            mirror_loss_coef: 0.0,
        }
    }
}

/// A signed permutation `y_i = sign_i · x_{src_i}`: the action of a reflection on a vector
/// whose entries map one to one (joint angles, vector components, per-foot values).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SignedPermutation {
    src: Vec<usize>,
    sign: Vec<NnReal>,
}

impl SignedPermutation {
    /// The identity on `n` entries.
    pub fn identity(n: usize) -> Self {
        SignedPermutation {
            src: (0..n).collect(),
            sign: vec![1.0; n],
        }
    }

    /// From the source index and sign (±1) of every output entry; errors where the lengths
    /// differ, an index is out of range or used twice, or a sign is not ±1.
    pub fn new(src: Vec<usize>, sign: Vec<NnReal>) -> Result<Self> {
        let n = src.len();
        if sign.len() != n {
            return Err(Error::Shape {
                what: "signed permutation signs".into(),
                expected: format!("{n} (one per entry)"),
                got: sign.len().to_string(),
            });
        }
        let mut seen = vec![false; n];
        for (i, &s) in src.iter().enumerate() {
            if s >= n || std::mem::replace(&mut seen[s], true) {
                return Err(Error::InvalidArgument {
                    what: "signed permutation".into(),
                    message: format!("entry {i} reads {s}: out of range or read twice (n = {n})"),
                });
            }
        }
        if let Some(i) = sign.iter().position(|s| (s.abs() - 1.0).abs() > 0.0) {
            return Err(Error::InvalidArgument {
                what: "signed permutation".into(),
                message: format!("sign of entry {i} is {}, not ±1", sign[i]),
            });
        }
        Ok(SignedPermutation { src, sign })
    }

    /// The block-diagonal map of `parts` in order (`y = [P_1 x_1, P_2 x_2, …]`).
    pub fn concat(parts: &[SignedPermutation]) -> Self {
        let mut out = SignedPermutation {
            src: Vec::new(),
            sign: Vec::new(),
        };
        for p in parts {
            let base = out.src.len();
            out.src.extend(p.src.iter().map(|s| s + base));
            out.sign.extend(&p.sign);
        }
        out
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.src.len()
    }

    /// Whether it acts on no entries.
    pub fn is_empty(&self) -> bool {
        self.src.is_empty()
    }

    /// Source index of every output entry.
    pub fn sources(&self) -> &[usize] {
        &self.src
    }

    /// Sign of every output entry.
    pub fn signs(&self) -> &[NnReal] {
        &self.sign
    }

    /// `next ∘ self`: this map first, then `next` (a mirror is an involution: `P.then(&P)` is
    /// the identity).
    pub fn then(&self, next: &SignedPermutation) -> SignedPermutation {
        // (next ∘ self)(x)_i = next.sign_i · self(x)_{next.src_i}.
        SignedPermutation {
            src: next.src.iter().map(|&j| self.src[j]).collect(),
            sign: next
                .src
                .iter()
                .zip(&next.sign)
                .map(|(&j, s)| s * self.sign[j])
                .collect(),
        }
    }

    /// Whether applying it twice gives every entry back.
    pub fn is_involution(&self) -> bool {
        self.then(self) == SignedPermutation::identity(self.len())
    }

    /// Mirrors every row of `rows` (row-major, `len()` wide) into `out`.
    pub fn apply_rows(&self, rows: &[NnReal], out: &mut Vec<NnReal>) {
        let n = self.len().max(1);
        for row in rows.chunks_exact(n) {
            out.extend(self.src.iter().zip(&self.sign).map(|(&j, s)| s * row[j]));
        }
    }

    /// One vector mirrored.
    pub fn apply(&self, x: &[NnReal]) -> Vec<NnReal> {
        let mut out = Vec::with_capacity(x.len());
        self.apply_rows(x, &mut out);
        out
    }

    /// The map on a `(B, len)` tensor: `index_select` of the sources, times the signs.
    pub fn apply_tensor(&self, x: &Tensor) -> Result<Tensor> {
        let dev = x.device();
        let idx: Vec<u32> = self.src.iter().map(|&s| s as u32).collect();
        let idx = Tensor::new(idx.as_slice(), dev)?;
        let sign = Tensor::new(self.sign.as_slice(), dev)?.to_dtype(x.dtype())?;
        Ok(x.index_select(&idx, 1)?.broadcast_mul(&sign)?)
    }
}

/// The mirror of an environment's three vectors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MirrorMaps {
    /// On the actor's observation.
    pub actor: SignedPermutation,
    /// On the critic's observation.
    pub critic: SignedPermutation,
    /// On the action.
    pub actions: SignedPermutation,
}

impl MirrorMaps {
    /// Checks the sizes against an env's and that each map is an involution.
    pub fn validate(&self, actor_obs: usize, critic_obs: usize, actions: usize) -> Result<()> {
        for (name, map, n) in [
            ("actor observation", &self.actor, actor_obs),
            ("critic observation", &self.critic, critic_obs),
            ("action", &self.actions, actions),
        ] {
            if map.len() != n {
                return Err(Error::Shape {
                    what: format!("mirror map of the {name}"),
                    expected: n.to_string(),
                    got: map.len().to_string(),
                });
            }
            if !map.is_involution() {
                return Err(Error::InvalidArgument {
                    what: format!("mirror map of the {name}"),
                    message: "mirroring twice does not give the vector back".into(),
                });
            }
        }
        Ok(())
    }
}

/// A mirror acting on *normalised* observations: with `z = (x − μ)/σ` and the mirror
/// `x'_i = s_i x_{π(i)}`, `z'_i = clamp((s_i (σ_π(i) z_π(i) + μ_π(i)) − μ_i)/σ_i, ±clip)`, an
/// affine map per entry from the normaliser's statistics (the identity statistics when
/// observations are not normalised). Two approximations against mirroring the raw observation
/// (rsl_rl's way, whose rollout keeps raw rows): a stored row was normalised with the statistics
/// of its step and is mirrored with those of the update's start (they differ by one rollout's
/// samples, most in the first iterations), and an entry clipped at `±clip` mirrors from the
/// clip, not from its value.
#[derive(Clone, Debug)]
pub struct NormalizedMirror {
    src: Vec<usize>,
    scale: Vec<NnReal>,
    offset: Vec<NnReal>,
    clip: NnReal,
}

impl NormalizedMirror {
    /// `map` seen through `norm`'s current statistics (`None`: raw observations).
    pub fn new(map: &SignedPermutation, norm: Option<&RunningNormalizer>) -> Self {
        let n = map.len();
        let (mean, std, clip) = match norm {
            Some(nm) => (
                nm.mean().to_vec(),
                nm.variance()
                    .iter()
                    .map(|v| (v + nm.epsilon).sqrt())
                    .collect::<Vec<_>>(),
                nm.clip as NnReal,
            ),
            None => (vec![0.0; n], vec![1.0; n], NnReal::INFINITY),
        };
        let mut scale = Vec::with_capacity(n);
        let mut offset = Vec::with_capacity(n);
        for i in 0..n {
            let (j, s) = (map.src[i], map.sign[i] as f64);
            scale.push((s * std[j] / std[i]) as NnReal);
            offset.push(((s * mean[j] - mean[i]) / std[i]) as NnReal);
        }
        NormalizedMirror {
            src: map.src.clone(),
            scale,
            offset,
            clip,
        }
    }

    /// Mirrors every row of `rows` into `out`.
    pub fn apply_rows(&self, rows: &[NnReal], out: &mut Vec<NnReal>) {
        let n = self.src.len().max(1);
        for row in rows.chunks_exact(n) {
            out.extend((0..self.src.len()).map(|i| {
                (self.scale[i] * row[self.src[i]] + self.offset[i]).clamp(-self.clip, self.clip)
            }));
        }
    }

    /// [`NormalizedMirror::apply_rows`], but a row of zeros stays zeros: the padding of a ROA
    /// history that is not yet full is no observation, and its mirror is padding too.
    pub fn apply_rows_keeping_padding(&self, rows: &[NnReal], out: &mut Vec<NnReal>) {
        let n = self.src.len().max(1);
        for row in rows.chunks_exact(n) {
            if row.iter().all(|x| *x == 0.0) {
                out.extend_from_slice(row);
            } else {
                self.apply_rows(row, out);
            }
        }
    }
}

/// `rows` (row-major, `width` wide) followed by their mirror: the augmented block of `2B` rows.
pub fn with_mirrored_rows(
    rows: Vec<NnReal>,
    mirror: impl Fn(&[NnReal], &mut Vec<NnReal>),
) -> Vec<NnReal> {
    let mut out = Vec::with_capacity(2 * rows.len());
    out.extend_from_slice(&rows);
    mirror(&rows, &mut out);
    out
}

/// `rows` twice: the acting policy's quantities that a mirrored sample shares with its original
/// (log-probabilities, values, advantages, returns).
pub fn repeated_rows(rows: Vec<NnReal>) -> Vec<NnReal> {
    let mut out = Vec::with_capacity(2 * rows.len());
    out.extend_from_slice(&rows);
    out.extend_from_slice(&rows);
    out
}

/// The mirror loss `mean_{b, j} (μ_m[b, j] − sg(P μ)[b, j])²` between the action means of the
/// mirrored observations `mean_of_mirrored (B, A)` and the mirrored means of the originals
/// `mean (B, A)` (the target is detached).
pub fn mirror_loss(
    mean: &Tensor,
    mean_of_mirrored: &Tensor,
    actions: &SignedPermutation,
) -> Result<Tensor> {
    let target = actions.apply_tensor(mean)?.detach();
    Ok((mean_of_mirrored - target)?.sqr()?.mean_all()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn swap_negate() -> SignedPermutation {
        // (a, b, c) -> (b, a, -c)
        SignedPermutation::new(vec![1, 0, 2], vec![1.0, 1.0, -1.0]).unwrap()
    }

    #[test]
    fn signed_permutations_compose_and_refuse_bad_input() {
        let p = swap_negate();
        assert_eq!(p.apply(&[1.0, 2.0, 3.0]), vec![2.0, 1.0, -3.0]);
        assert!(p.is_involution());
        let cycle = SignedPermutation::new(vec![1, 2, 0], vec![1.0; 3]).unwrap();
        assert!(!cycle.is_involution());
        assert_eq!(
            cycle.then(&cycle).apply(&[1.0, 2.0, 3.0]),
            cycle.apply(&cycle.apply(&[1.0, 2.0, 3.0]))
        );
        let both = SignedPermutation::concat(&[p.clone(), SignedPermutation::identity(1)]);
        assert_eq!(both.apply(&[1.0, 2.0, 3.0, 4.0]), vec![2.0, 1.0, -3.0, 4.0]);
        assert!(SignedPermutation::new(vec![0, 0], vec![1.0, 1.0]).is_err());
        assert!(SignedPermutation::new(vec![0, 2], vec![1.0, 1.0]).is_err());
        assert!(SignedPermutation::new(vec![0, 1], vec![1.0, 0.5]).is_err());
        assert!(SignedPermutation::new(vec![0, 1], vec![1.0]).is_err());
    }

    #[test]
    fn tensor_mirror_matches_the_row_mirror() {
        let p = swap_negate();
        let rows = [1.0, 2.0, 3.0, -4.0, 5.0, 6.0];
        let t = Tensor::from_slice(&rows, (2, 3), &Device::Cpu).unwrap();
        let got: Vec<NnReal> = p
            .apply_tensor(&t)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(got, p.apply(&rows));
    }

    #[test]
    fn normalized_mirror_commutes_with_the_normaliser() {
        let p = swap_negate();
        let mut norm = RunningNormalizer::new(3);
        norm.update(&[0.0, 1.0, 2.0, 2.0, 5.0, -1.0, 4.0, 3.0, 0.5])
            .unwrap();
        let x = [0.7, -0.3, 1.1];
        // normalise(mirror(x)) against mirror-in-normalised-space(normalise(x)).
        let mut want = p.apply(&x);
        norm.normalize(&mut want).unwrap();
        let mut z = x.to_vec();
        norm.normalize(&mut z).unwrap();
        let mut got = Vec::new();
        NormalizedMirror::new(&p, Some(&norm)).apply_rows(&z, &mut got);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn padding_rows_mirror_to_padding() {
        let p = swap_negate();
        let mut norm = RunningNormalizer::new(3);
        norm.update(&[1.0, 2.0, 3.0, 2.0, 5.0, -1.0]).unwrap();
        let m = NormalizedMirror::new(&p, Some(&norm));
        let rows = [0.0, 0.0, 0.0, 0.5, -0.2, 0.3];
        let (mut kept, mut plain) = (Vec::new(), Vec::new());
        m.apply_rows_keeping_padding(&rows, &mut kept);
        m.apply_rows(&rows, &mut plain);
        assert_eq!(&kept[..3], &[0.0, 0.0, 0.0]);
        assert_eq!(&kept[3..], &plain[3..]);
        assert_ne!(
            &plain[..3],
            &[0.0, 0.0, 0.0],
            "the affine mirror moves a zero row"
        );
    }

    #[test]
    fn mirror_loss_is_zero_for_an_equivariant_mean_and_the_mse_otherwise() {
        let p = swap_negate();
        let dev = Device::Cpu;
        let mean = Tensor::from_slice(&[1.0f32, 2.0, 3.0], (1, 3), &dev).unwrap();
        let mirrored = Tensor::from_slice(&[2.0f32, 1.0, -3.0], (1, 3), &dev).unwrap();
        let zero: f32 = mirror_loss(&mean, &mirrored, &p)
            .unwrap()
            .to_scalar()
            .unwrap();
        assert_eq!(zero, 0.0);
        let off = Tensor::from_slice(&[2.0f32, 1.0, 0.0], (1, 3), &dev).unwrap();
        let mse: f32 = mirror_loss(&mean, &off, &p).unwrap().to_scalar().unwrap();
        assert!((mse - 3.0).abs() < 1e-6, "(0 + 0 + 9) / 3 = 3, got {mse}");
    }
}
