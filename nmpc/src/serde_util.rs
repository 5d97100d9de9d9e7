//! Serde helpers (feature `serde`): unbounded sides written as `null`, so the formats without
//! infinities (JSON) round-trip them; formats with them (TOML's `inf`) may write them as well.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

fn write_vec<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
    let o: Vec<Option<f64>> = v
        .iter()
        .map(|x| if x.is_infinite() { None } else { Some(*x) })
        .collect();
    o.serialize(s)
}

/// `Vec<f64>` of lower bounds: `null` = −∞.
pub(crate) mod lower {
    use super::*;
    pub(crate) fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        write_vec(v, s)
    }
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        let o = Vec::<Option<f64>>::deserialize(d)?;
        Ok(o.into_iter()
            .map(|x| x.unwrap_or(f64::NEG_INFINITY))
            .collect())
    }
}

/// `Vec<f64>` of upper bounds: `null` = +∞.
pub(crate) mod upper {
    use super::*;
    pub(crate) fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        write_vec(v, s)
    }
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        let o = Vec::<Option<f64>>::deserialize(d)?;
        Ok(o.into_iter().map(|x| x.unwrap_or(f64::INFINITY)).collect())
    }
}

/// One `f64` limit: `null` = +∞ (no limit).
pub(crate) mod limit {
    use super::*;
    pub(crate) fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        let o = if *v == f64::INFINITY { None } else { Some(*v) };
        o.serialize(s)
    }
    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
    }
}
