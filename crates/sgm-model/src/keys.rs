//! The keys a config file lays over an [`SgmConfig`]: [`SgmConfig::with_keys`], the old flat
//! keys and where each now lives, and errors that name a key as it was written.
//!
//! [`SgmConfig::with_keys`] lays a table of keys over a config, nested where the config nests
//! (`community = { kmeans = { radius = 2.0 } }`): a training config's `[model]` table and a
//! checkpoint's `model_config.json` are both read through it. Every `model_config.json` and
//! training config written before the nesting spelt the keys flat (`community_loss`,
//! `triplet_layers`, `d_state`, `triplet = false`); [`LEGACY_KEYS`] maps each to its place, so
//! they load unchanged.

use crate::config::SgmConfig;

/// Every key of the config from before it was nested by module, and the path it has now.
/// Configs and checkpoints written then spell them so ([`SgmConfig::with_keys`] reads both).
pub const LEGACY_KEYS: &[(&str, &str)] = &[
    ("d_model", "mamba.d_model"),
    ("d_state", "mamba.d_state"),
    ("d_conv", "mamba.d_conv"),
    ("expand", "mamba.expand"),
    ("scan", "mamba.scan"),
    ("fused_mixer", "mamba.fused_mixer"),
    ("perm_noise", "prioritizer.perm_noise"),
    ("eval_orderings", "prioritizer.eval_orderings"),
    ("max_communities", "community.max_communities"),
    ("community_orthogonality", "community.orthogonality"),
    ("community_loss", "community.loss"),
    ("community_collapse", "community.collapse"),
    ("community_graph", "community.graph"),
    ("community_affinity", "community.affinity"),
    ("community_log_degree", "community.log_degree"),
    ("community_message_passing", "community.message_passing"),
    ("community_init_scale", "community.init_scale"),
    ("community_temperature", "community.temperature"),
    ("community_assignment", "community.assignment"),
    ("community_kmeans", "community.kmeans"),
    ("triplet_layers", "triplet.layers"),
    ("goal_steps", "triplet.goal_steps"),
    ("edge_token", "triplet.edge_token"),
    ("neighbourhood_k", "neighbourhood.neighbours"),
    ("neighbourhood_mixer", "neighbourhood.mixer"),
    ("global_interaction", "global_scan.interaction"),
    ("attention_heads", "global_scan.attention_heads"),
    ("modes", "decoder.modes"),
    ("decoder_hidden", "decoder.d_hidden"),
    ("motion_prior", "decoder.motion_prior"),
    ("decoder_heading", "decoder.heading"),
    ("anchor_max_speed", "decoder.anchor_max_speed"),
];

/// The module switches, once booleans at the top of the config: `triplet = false` (a boolean
/// where the table is) is `triplet.enabled = false`, then and now.
pub const SWITCHES: [&str; 4] = ["global_scan", "community", "triplet", "neighbourhood"];

/// Where a key written at the top of a config, with `value`, now lives: its path if it is a
/// [`LEGACY_KEYS`] key or a [`SWITCHES`] boolean, else the key itself.
pub fn current_path(key: &str, value: &serde_json::Value) -> String {
    if SWITCHES.contains(&key) && value.is_boolean() {
        return format!("{key}.enabled");
    }
    LEGACY_KEYS
        .iter()
        .find(|(old, _)| *old == key)
        .map_or_else(|| key.to_string(), |(_, new)| new.to_string())
}

/// The path a config written before the nesting gives the key now at `path`
/// (`community.kmeans.radius` → `community_kmeans.radius`, `triplet.enabled` → `triplet`),
/// where it had one.
pub fn legacy_path(path: &str) -> Option<String> {
    if let Some(switch) = path.strip_suffix(".enabled")
        && SWITCHES.contains(&switch)
    {
        return Some(switch.to_string());
    }
    LEGACY_KEYS
        .iter()
        .find_map(|(old, new)| Some(format!("{old}{}", below(path, new)?)))
}

/// The rest of `path` after the table or key `prefix` (`".radius"`, or `""` for the key
/// itself), if `path` is `prefix` or lies under it.
fn below<'a>(path: &'a str, prefix: &str) -> Option<&'a str> {
    let rest = path.strip_prefix(prefix)?;
    (rest.is_empty() || rest.starts_with('.')).then_some(rest)
}

/// A key laid over an [`SgmConfig`] that it does not have, or a value the key cannot take.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyError {
    /// The key's path as written, dotted where the config nests (`community.kmeans.radius`).
    pub path: String,
    /// What is wrong with it.
    pub message: String,
}

impl std::fmt::Display for KeyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "model.{}: {}", self.path, self.message)
    }
}

impl std::error::Error for KeyError {}

/// Key tables: a TOML or JSON object of field names to values.
pub type Keys = serde_json::Map<String, serde_json::Value>;

impl SgmConfig {
    /// This config with `keys` laid over it, one field per key and a nested table for a nested
    /// config (`community = { kmeans = { radius = 2.0 } }` sets one field of it and keeps the
    /// rest). The flat keys of configs written before the nesting ([`LEGACY_KEYS`],
    /// [`SWITCHES`]) are laid where they now live; errors name a key as it was written.
    /// A key the config does not have is an error naming it and the nearest key it has; a
    /// value of the wrong type is an error naming its path, and so is a field set twice (once
    /// flat, once nested). The result is not validated ([`validate`](Self::validate) is).
    pub fn with_keys(&self, keys: &Keys) -> Result<Self, KeyError> {
        let mut base = self.to_keys();
        // (the path now, the path as written) of every key laid elsewhere than written.
        let mut renamed: Vec<(String, String)> = Vec::new();
        let mut leaves: Vec<(String, String)> = Vec::new();
        for (key, value) in keys {
            let target = current_path(key, value);
            leaf_paths(&target, key, value, &mut leaves);
            // Only a renamed key is laid at a dotted path; a key as written (even one with a
            // dot in it) is laid at the top, where an unknown one is an error.
            let (parents, last) = match target.rsplit_once('.') {
                Some((parents, last)) if target != *key => (Some(parents), last),
                _ => (None, target.as_str()),
            };
            let mut table = &mut base;
            for part in parents.into_iter().flat_map(|p| p.split('.')) {
                table = match table.get_mut(part) {
                    Some(serde_json::Value::Object(inner)) => inner,
                    _ => unreachable!("every legacy key's parent is a table of the config"),
                };
            }
            lay(table, last, value, key)?;
            if target != *key {
                renamed.push((target, key.clone()));
            }
        }
        leaves.sort();
        if let Some(pair) = leaves.windows(2).find(|w| w[0].0 == w[1].0) {
            return Err(KeyError {
                path: pair[1].1.clone(),
                message: format!("set twice (also as `{}`)", pair[0].1),
            });
        }
        serde_path_to_error::deserialize(serde_json::Value::Object(base)).map_err(|e| {
            let path = e.path().to_string();
            let written = renamed
                .iter()
                .find_map(|(now, was)| Some(format!("{was}{}", below(&path, now)?)));
            KeyError {
                path: written.unwrap_or(path),
                message: e.inner().to_string(),
            }
        })
    }

    /// The config as a key table (what [`with_keys`](Self::with_keys) reads).
    pub fn to_keys(&self) -> Keys {
        match serde_json::to_value(self).expect("an SgmConfig serialises to JSON") {
            serde_json::Value::Object(map) => map,
            _ => unreachable!("an SgmConfig serialises to a JSON object"),
        }
    }
}

/// Collects `(path now, path as written)` of every leaf `value` sets, laid at `target`.
fn leaf_paths(
    target: &str,
    written: &str,
    value: &serde_json::Value,
    out: &mut Vec<(String, String)>,
) {
    match value {
        serde_json::Value::Object(inner) => {
            for (k, v) in inner {
                leaf_paths(&format!("{target}.{k}"), &format!("{written}.{k}"), v, out);
            }
        }
        _ => out.push((target.to_string(), written.to_string())),
    }
}

/// Lays `value` at `key` of `base`, recursing into nested tables; `path` is the key as written
/// (for errors).
fn lay(base: &mut Keys, key: &str, value: &serde_json::Value, path: &str) -> Result<(), KeyError> {
    let Some(slot) = base.get_mut(key) else {
        // A misspelt key: the nearest of the table's keys, or of the flat keys, by where it
        // now lives.
        let top = !path.contains('.');
        let legacy = LEGACY_KEYS
            .iter()
            .filter(|_| top)
            .map(|(old, new)| (*old, *new));
        let nearest = base
            .keys()
            .map(|k| (k.as_str(), k.as_str()))
            .chain(legacy)
            .map(|(name, place)| (strsim::jaro_winkler(name, key), place))
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .filter(|(score, _)| *score > 0.8);
        let message = match nearest {
            Some((_, k)) => format!("unknown key (did you mean `{k}`?)"),
            None => "unknown key".to_string(),
        };
        return Err(KeyError {
            path: path.to_string(),
            message,
        });
    };
    match (slot, value) {
        (serde_json::Value::Object(inner), serde_json::Value::Object(value)) => {
            for (k, v) in value {
                lay(inner, k, v, &format!("{path}.{k}"))?;
            }
        }
        (serde_json::Value::Object(_), _) => {
            return Err(KeyError {
                path: path.to_string(),
                message: "expected a table of its keys".into(),
            });
        }
        (slot, value) => *slot = value.clone(),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::community::CommunityLoss;

    fn keys(json: &str) -> Keys {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn flat_keys_of_old_configs_land_where_they_now_live() {
        let flat = keys(
            r#"{"d_model": 32, "d_state": 8, "triplet": false, "triplet_layers": 3,
                "community_loss": "paper", "community_kmeans": {"radius": 2.5},
                "neighbourhood_k": 4, "global_scan": false, "modes": 6,
                "decoder_heading": false, "perm_noise": 0.0}"#,
        );
        let nested = keys(
            r#"{"mamba": {"d_model": 32, "d_state": 8},
                "triplet": {"enabled": false, "layers": 3},
                "community": {"loss": "paper", "kmeans": {"radius": 2.5}},
                "neighbourhood": {"neighbours": 4}, "global_scan": {"enabled": false},
                "decoder": {"modes": 6, "heading": false}, "prioritizer": {"perm_noise": 0.0}}"#,
        );
        let base = SgmConfig::new();
        let (a, b) = (
            base.with_keys(&flat).unwrap(),
            base.with_keys(&nested).unwrap(),
        );
        assert_eq!(a.to_keys(), b.to_keys());
        assert_eq!((a.d_model(), a.triplet.layers, a.modes()), (32, 3, 6));
        assert!(!a.triplet.enabled && !a.global_scan.enabled && a.community.enabled);
        assert_eq!(a.community.loss, CommunityLoss::Paper);
        assert_eq!(a.community.kmeans.radius, 2.5);
        assert_eq!(
            a.community.kmeans.bandwidth, base.community.kmeans.bandwidth,
            "siblings kept"
        );
    }

    #[test]
    fn every_legacy_key_has_a_place_and_maps_back() {
        let all = SgmConfig::new().to_keys();
        for (old, new) in LEGACY_KEYS {
            let mut table = &all;
            let mut parts = new.split('.').peekable();
            while let Some(part) = parts.next() {
                let v = table
                    .get(part)
                    .unwrap_or_else(|| panic!("{new} is not a key"));
                if parts.peek().is_some() {
                    table = v.as_object().unwrap();
                }
            }
            assert_eq!(legacy_path(new).as_deref(), Some(*old));
        }
        assert_eq!(legacy_path("triplet.enabled").as_deref(), Some("triplet"));
        assert_eq!(
            legacy_path("community.kmeans.radius").as_deref(),
            Some("community_kmeans.radius")
        );
        assert_eq!(legacy_path("graph.top_k"), None);
        assert_eq!(legacy_path("mamba.dt_min"), None);
    }

    #[test]
    fn errors_name_the_key_as_written() {
        let e = |json: &str| {
            SgmConfig::new()
                .with_keys(&keys(json))
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            e(r#"{"community_kmeans": {"radius": "far"}}"#),
            "model.community_kmeans.radius: invalid type: string \"far\", expected f64"
        );
        assert_eq!(
            e(r#"{"community": {"kmeans": {"radius": "far"}}}"#),
            "model.community.kmeans.radius: invalid type: string \"far\", expected f64"
        );
        assert_eq!(
            e(r#"{"triplet": {"layerz": 2}}"#),
            "model.triplet.layerz: unknown key (did you mean `layers`?)"
        );
        assert_eq!(
            e(r#"{"comunity_loss": "paper"}"#),
            "model.comunity_loss: unknown key (did you mean `community.loss`?)"
        );
        assert_eq!(
            e(r#"{"modes": 4, "decoder": {"modes": 5}}"#),
            "model.modes: set twice (also as `decoder.modes`)"
        );
        assert_eq!(
            e(r#"{"triplet": 1}"#),
            "model.triplet: expected a table of its keys"
        );
        assert_eq!(
            e(r#"{"triplet.layers": 3}"#),
            "model.triplet.layers: unknown key (did you mean `triplet`?)"
        );
    }
}
