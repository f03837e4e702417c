//! The names configs give the model's enum settings (`scan = "fused"`), in one macro that every
//! such enum uses.
//!
//! Burn's `Config` derive writes a variant as its Rust name (`"Fused"`, `"KMeans"`). The TOML
//! configs spell them in snake_case, so [`config_enum!`](crate::config_enum) writes that
//! spelling, reads it and the Rust name (every `model_config.json` written before these names
//! has the Rust names), and refuses anything else with the accepted names only:
//! ``unknown variant `fast`, expected one of `prefix`, `sequential`, `fused` ``.

/// Implements `name()`, `NAMES`, serde and Burn's `Config` for a field-less enum, from its
/// variants and their config names: `config_enum!(ScanKind { Prefix => "prefix", ... })`.
#[macro_export]
macro_rules! config_enum {
    ($ty:ident { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// The names a config gives the variants, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$($name),+];

            /// The name a config gives this variant.
            pub fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $name),+
                }
            }
        }

        impl ::serde::Serialize for $ty {
            fn serialize<S: ::serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> ::serde::Deserialize<'de> for $ty {
            fn deserialize<D: ::serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let name = <String as ::serde::Deserialize>::deserialize(d)?;
                $(
                    if name == $name || name == stringify!($variant) {
                        return Ok(Self::$variant);
                    }
                )+
                Err(::serde::de::Error::unknown_variant(&name, Self::NAMES))
            }
        }

        impl ::burn::config::Config for $ty {}
    };
}

#[cfg(test)]
mod tests {
    use crate::{CommunityAssignment, EgoMode, ScanKind};

    #[test]
    fn names_are_written_in_snake_case_and_read_in_either_spelling() {
        assert_eq!(
            serde_json::to_string(&CommunityAssignment::KMeans).unwrap(),
            "\"kmeans\""
        );
        assert_eq!(EgoMode::MostCentral.name(), "most_central");
        for text in ["\"most_central\"", "\"MostCentral\""] {
            let e: EgoMode = serde_json::from_str(text).unwrap();
            assert_eq!(e, EgoMode::MostCentral, "{text}");
        }
        let e = serde_json::from_str::<ScanKind>("\"fast\"").unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown variant `fast`, expected one of `prefix`, `sequential`, `fused`"
        );
        assert!(serde_json::from_str::<ScanKind>("3").is_err());
    }
}
