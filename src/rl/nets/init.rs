//! Reproducible initial weights of candle-nn layers.

use crate::error::{Error, Result};
use crate::math::NnReal;
use candle_core::Tensor;
use candle_nn::VarMap;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Re-draws every linear layer's weight and bias from `U(-1/√fan_in, 1/√fan_in)` (candle's
/// default distribution) with a ChaCha generator seeded by `seed`, visiting parameters in name
/// order: candle's CPU generator cannot be seeded, and this makes initial weights reproducible.
/// Returns the variables in that order.
pub fn deterministic_init(varmap: &VarMap, seed: u64) -> Result<Vec<(String, candle_core::Var)>> {
    let data = varmap.data().lock().map_err(|_| Error::InvalidArgument {
        what: "policy parameters".into(),
        message: "parameter store is poisoned".into(),
    })?;
    let mut named: Vec<(String, candle_core::Var)> =
        data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let fan_in_of = |name: &str| -> Option<usize> {
        let w = format!("{}.weight", name.rsplit_once('.')?.0);
        named
            .iter()
            .find(|(k, _)| *k == w)
            .map(|(_, v)| v.as_tensor().dims()[1])
    };
    for (name, var) in &named {
        if !(name.ends_with(".weight") || name.ends_with(".bias")) {
            continue;
        }
        let Some(fan_in) = fan_in_of(name) else {
            continue;
        };
        let bound = 1.0 / (fan_in as f64).sqrt();
        let n = var.as_tensor().elem_count();
        let values: Vec<NnReal> = (0..n)
            .map(|_| rng.random_range(-bound..bound) as NnReal)
            .collect();
        var.set(
            &Tensor::from_vec(values, var.as_tensor().shape(), var.as_tensor().device())?
                .to_dtype(var.as_tensor().dtype())?,
        )?;
    }
    Ok(named)
}
