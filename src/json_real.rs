//! JSON for reals that may be infinite or NaN: an evaluation's error is infinite where the
//! robot fell, which plain JSON numbers cannot hold (serde_json would write `null` and refuse
//! to read it back as a number).
//!
//! Use on a field with `#[serde(with = "crate::json_real")]`: finite values are JSON numbers,
//! `+∞`, `−∞` and NaN the strings `"inf"`, `"-inf"` and `"nan"`. Reading also takes `null`,
//! which files written before this format hold for a non-finite value; it reads as `+∞`, the
//! only non-finite value those files could mean for an error (a NaN came only from an empty
//! set, e.g. every command ending in a fall).

use crate::math::Real;
use serde::{Deserialize, Deserializer, Serializer};

/// Writes `v` as a number, or as `"inf"`, `"-inf"`, `"nan"`.
pub fn serialize<S: Serializer>(v: &Real, s: S) -> Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_f64(*v)
    } else if v.is_nan() {
        s.serialize_str("nan")
    } else if *v > 0.0 {
        s.serialize_str("inf")
    } else {
        s.serialize_str("-inf")
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Repr {
    Number(Real),
    Text(String),
    Null(()),
}

/// Reads a number, `"inf"`, `"-inf"`, `"nan"` or `null` (as `+∞`).
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Real, D::Error> {
    match Repr::deserialize(d)? {
        Repr::Number(v) => Ok(v),
        Repr::Null(()) => Ok(Real::INFINITY),
        Repr::Text(t) => match t.as_str() {
            "inf" | "+inf" | "infinity" => Ok(Real::INFINITY),
            "-inf" | "-infinity" => Ok(Real::NEG_INFINITY),
            "nan" => Ok(Real::NAN),
            other => Err(serde::de::Error::custom(format!(
                "expected a number, \"inf\", \"-inf\" or \"nan\", found \"{other}\""
            ))),
        },
    }
}
