//! The stream's ids: a tracker's id as it wrote it ([`TrackId`]: an integer, or any text such
//! as a UUID or a name), and the map between those and the predictor's int64 ids, which never
//! merges two of them and forgets the ones the predictor has dropped.
//!
//! ```text
//! "ped_7", 42, "3f2a…"  ──intern──►  −2^63, 42, −2^63 + 1   (an integer keeps its value where free)
//!                        ◄─external─ (echoed back as written)
//! ```

use std::collections::HashMap;

/// A tracker's id as the stream wrote it.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum TrackId {
    /// An integer.
    Int(i64),
    /// Any other text (CSV) or a JSON string: a UUID, a name.
    Text(String),
}

impl TrackId {
    /// The id of a CSV field: an integer where the text is one (`42`, `-3`, or `42.0` below
    /// 2^53, as trackers that write floats do), else the text itself.
    ///
    /// # Errors
    /// An empty field, or an integer that does not fit in 64 bits.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let text = text.trim();
        if text.is_empty() {
            return Err("expected an id, found an empty field".into());
        }
        let digits = text.strip_prefix(['-', '+']).unwrap_or(text);
        if !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
            return text.parse::<i64>().map(TrackId::Int).map_err(|_| {
                format!("the integer id {text} does not fit in 64 bits (−2^63 … 2^63 − 1)")
            });
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() && v.fract() == 0.0 && v.abs() < 2f64.powi(53) => {
                Ok(TrackId::Int(v as i64))
            }
            Ok(v) if v.is_finite() && v.fract() == 0.0 => Err(format!(
                "the id {text} is a float beyond 2^53, where it no longer names one integer"
            )),
            _ => Ok(TrackId::Text(text.to_string())),
        }
    }

    /// The id of a JSON value: an integer number, or a string (kept as text).
    ///
    /// # Errors
    /// A number that is not an integer in 64 bits, or any other JSON type.
    pub fn from_json(v: &serde_json::Value) -> std::result::Result<Self, String> {
        match v {
            serde_json::Value::String(s) if s.is_empty() => {
                Err("expected an id, found an empty string".into())
            }
            serde_json::Value::String(s) => Ok(TrackId::Text(s.clone())),
            serde_json::Value::Number(n) => match (n.as_i64(), n.as_f64()) {
                (Some(i), _) => Ok(TrackId::Int(i)),
                (None, Some(f)) if f.fract() == 0.0 && f.abs() < 2f64.powi(53) => {
                    Ok(TrackId::Int(f as i64))
                }
                _ => Err(format!("the id {n} is not an integer that fits in 64 bits")),
            },
            other => Err(format!("expected a number or a string, found {other}")),
        }
    }

    /// As the output writes it.
    pub(crate) fn json(&self) -> serde_json::Value {
        match self {
            TrackId::Int(i) => serde_json::Value::from(*i),
            TrackId::Text(s) => serde_json::Value::from(s.as_str()),
        }
    }
}

impl std::fmt::Display for TrackId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TrackId::Int(i) => write!(f, "{i}"),
            TrackId::Text(s) => f.write_str(s),
        }
    }
}

/// The predictor's int64 id of each stream id: an integer id keeps its value where no other id
/// holds it, and any other id takes the lowest free value from −2^63 up, so two ids never
/// share one. Ids the predictor has dropped are forgotten.
#[derive(Debug, Default)]
pub(crate) struct IdMap {
    internal: HashMap<TrackId, i64>,
    external: HashMap<i64, TrackId>,
    next: i64,
    /// The robot's id, kept while the stream lasts.
    pub(crate) pinned: Option<i64>,
}

impl IdMap {
    pub(crate) fn new() -> Self {
        Self {
            next: i64::MIN,
            ..Self::default()
        }
    }

    /// The internal id of `id`, given one on first sight.
    pub(crate) fn intern(&mut self, id: &TrackId) -> i64 {
        if let Some(&v) = self.internal.get(id) {
            return v;
        }
        let own = match id {
            TrackId::Int(v) if !self.external.contains_key(v) => Some(*v),
            _ => None,
        };
        let v = own.unwrap_or_else(|| {
            while self.external.contains_key(&self.next) {
                self.next += 1;
            }
            self.next
        });
        self.internal.insert(id.clone(), v);
        self.external.insert(v, id.clone());
        v
    }

    /// The stream id of an internal one.
    pub(crate) fn external(&self, v: i64) -> TrackId {
        self.external.get(&v).cloned().unwrap_or(TrackId::Int(v))
    }

    /// `message` (a predictor error, which names its id first: `id 7 at ...`) with the
    /// stream's id in place of the internal one.
    pub(crate) fn rename(&self, message: &str) -> String {
        let Some(rest) = message.strip_prefix("id ") else {
            return message.to_string();
        };
        let end = rest.find(' ').unwrap_or(rest.len());
        match rest[..end].parse::<i64>() {
            Ok(v) => format!("id {}{}", self.external(v), &rest[end..]),
            Err(_) => message.to_string(),
        }
    }

    /// Forgets the ids the predictor no longer tracks, once they outnumber the tracked ones.
    pub(crate) fn prune(&mut self, tracked: &[i64]) {
        if self.internal.len() <= 2 * tracked.len() + 1024 {
            return;
        }
        let keep: std::collections::HashSet<i64> =
            tracked.iter().copied().chain(self.pinned).collect();
        self.external.retain(|v, _| keep.contains(v));
        self.internal.retain(|_, v| keep.contains(v));
        self.next = i64::MIN;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_id_map_never_merges_two_ids() {
        let mut m = IdMap::new();
        let text = m.intern(&TrackId::Text("a".into()));
        assert_eq!(text, i64::MIN);
        let int = m.intern(&TrackId::Int(i64::MIN));
        assert_ne!(int, text, "the integer −2^63 after a text id that took it");
        assert_eq!(m.intern(&TrackId::Int(7)), 7);
        assert_eq!(m.external(int), TrackId::Int(i64::MIN));
        assert_eq!(m.external(text), TrackId::Text("a".into()));
        assert_eq!(m.rename("id 7 at time 1 s: x"), "id 7 at time 1 s: x");
        assert_eq!(
            m.rename(&format!("id {text} appears more than once")),
            "id a appears more than once"
        );
        for (text, want) in [
            ("12", Ok(TrackId::Int(12))),
            ("-3", Ok(TrackId::Int(-3))),
            ("12.0", Ok(TrackId::Int(12))),
            ("1e3", Ok(TrackId::Int(1000))),
            ("ped_7", Ok(TrackId::Text("ped_7".into()))),
            ("nan", Ok(TrackId::Text("nan".into()))),
        ] {
            assert_eq!(TrackId::parse(text), want, "{text}");
        }
        assert!(TrackId::parse("").is_err());
        assert!(TrackId::parse("9223372036854775808").is_err());
        assert!(TrackId::parse("1e300").is_err());
        assert_eq!(
            TrackId::parse("9223372036854775807"),
            Ok(TrackId::Int(i64::MAX))
        );
    }
}
