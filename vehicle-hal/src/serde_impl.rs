//! `serde` helpers of the configuration types (feature `serde`): intervals are written as f64
//! seconds, CAN identifiers as `{ standard = 0x100 }` or `{ extended = 0x18FF_0001 }`.

/// A [`Duration`](std::time::Duration) as f64 seconds, refusing NaN, negative and overflowing
/// values by name.
pub(crate) mod seconds {
    use std::time::Duration;

    use serde::{Deserialize, Deserializer, Serializer};

    pub(crate) fn serialize<S: Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }

    pub(crate) fn from_secs<E: serde::de::Error>(v: f64) -> Result<Duration, E> {
        Duration::try_from_secs_f64(v).map_err(|_| {
            E::custom(format_args!(
                "{v} s is not a finite, non-negative number of seconds"
            ))
        })
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        from_secs::<D::Error>(f64::deserialize(d)?)
    }
}

/// An `Option<Duration>` as f64 seconds, `None` as an absent value (or TOML/JSON null).
pub(crate) mod optional_seconds {
    use std::time::Duration;

    use serde::{Deserialize, Deserializer, Serializer};

    pub(crate) fn serialize<S: Serializer>(d: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
        match d {
            Some(d) => s.serialize_some(&d.as_secs_f64()),
            None => s.serialize_none(),
        }
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Option<Duration>, D::Error> {
        Option::<f64>::deserialize(d)?
            .map(super::seconds::from_secs)
            .transpose()
    }
}

/// An [`embedded_can::Id`] as `{ standard = … }` or `{ extended = … }`, refusing identifiers out
/// of their 11- or 29-bit range.
pub(crate) mod can_id {
    use embedded_can::{ExtendedId, Id, StandardId};
    use serde::{Deserialize, Deserializer, Serialize, Serializer, de::Error as _};

    #[derive(Serialize, Deserialize)]
    #[serde(rename_all = "snake_case", deny_unknown_fields)]
    enum Repr {
        Standard(u16),
        Extended(u32),
    }

    pub(crate) fn serialize<S: Serializer>(id: &Id, s: S) -> Result<S::Ok, S::Error> {
        match id {
            Id::Standard(i) => Repr::Standard(i.as_raw()),
            Id::Extended(i) => Repr::Extended(i.as_raw()),
        }
        .serialize(s)
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Id, D::Error> {
        match Repr::deserialize(d)? {
            Repr::Standard(raw) => StandardId::new(raw).map(Id::Standard).ok_or_else(|| {
                D::Error::custom(format_args!(
                    "standard CAN id {raw:#x} exceeds 11 bits (0x7ff)"
                ))
            }),
            Repr::Extended(raw) => ExtendedId::new(raw).map(Id::Extended).ok_or_else(|| {
                D::Error::custom(format_args!(
                    "extended CAN id {raw:#x} exceeds 29 bits (0x1fffffff)"
                ))
            }),
        }
    }
}
