//! One error type for the whole core, mapped once to Python exceptions in the
//! binding layer.

use thiserror::Error;

/// Everything that can go wrong when building or running a simulation.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CdprError {
    /// A known parameter got a value outside its admissible range (or NaN/inf).
    #[error("invalid value for parameter '{name}': {reason}")]
    InvalidParameter { name: String, reason: String },
    /// A name passed to `set` that no parameter has. `known` is the list of
    /// names (comma-separated); the message names the closest of them.
    #[error("unknown parameter '{name}'{}", suggestion(name, known))]
    UnknownParameter { name: String, known: String },
    /// A vector parameter got the wrong number of entries.
    #[error("parameter '{name}' takes {expected} value(s), got {got}")]
    WrongLength {
        name: String,
        expected: String,
        got: usize,
    },
    /// The cable geometry cannot hold the platform (rank-deficient Jacobian or
    /// no strictly positive internal force), so the robot is not fully constrained.
    #[error("singular geometry in '{name}': {detail}")]
    SingularGeometry { name: String, detail: String },
    /// A name of a controller, trajectory or option that does not exist.
    #[error("unknown {what} '{name}' (expected one of: {expected})")]
    UnknownChoice {
        what: String,
        name: String,
        expected: String,
    },
}

impl CdprError {
    pub(crate) fn invalid(name: &str, reason: impl Into<String>) -> Self {
        CdprError::InvalidParameter {
            name: name.to_string(),
            reason: reason.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, CdprError>;

/// `" (did you mean 'X'?)"` for the known name closest to `name` (the same
/// ignoring case, or within two edits), or the whole list when none is close.
pub(crate) fn suggestion(name: &str, known: &str) -> String {
    let names: Vec<&str> = known.split(", ").filter(|n| !n.is_empty()).collect();
    let lower = name.to_lowercase();
    let best = names
        .iter()
        .map(|n| {
            let d = if n.to_lowercase() == lower {
                0
            } else {
                edit_distance(&lower, &n.to_lowercase())
            };
            (d, *n)
        })
        .min();
    if let Some((_, n)) = best.filter(|(d, _)| *d <= 2) {
        return format!(" (did you mean '{n}'?)");
    }
    // A known name that the given one extends (`plant.mass` for `plant.m`).
    let prefix = names
        .iter()
        .filter(|n| n.contains('.') && lower.starts_with(&n.to_lowercase()))
        .max_by_key(|n| n.len());
    match prefix {
        Some(n) => format!(" (did you mean '{n}'?)"),
        None => format!(" (known: {known})"),
    }
}

/// Levenshtein distance.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, &cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != cb))
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_names_suggest_the_closest_known_one() {
        let e = CdprError::UnknownParameter {
            name: "ctrl.kv".into(),
            known: "ctrl.Kv, ctrl.Lambda, plant.m".into(),
        };
        assert_eq!(
            e.to_string(),
            "unknown parameter 'ctrl.kv' (did you mean 'ctrl.Kv'?)"
        );
        let e = CdprError::UnknownParameter {
            name: "plant.mass".into(),
            known: "ctrl.Kv, plant.m".into(),
        };
        assert!(e.to_string().contains("did you mean 'plant.m'"), "{e}");
        let e = CdprError::UnknownParameter {
            name: "geometry.xA".into(),
            known: "ctrl.Kv, plant.m".into(),
        };
        assert!(e.to_string().contains("known: ctrl.Kv, plant.m"), "{e}");
        let e = CdprError::UnknownParameter {
            name: "plant.Iy".into(),
            known: "plant.Iz, plant.m".into(),
        };
        assert!(e.to_string().contains("did you mean 'plant.Iz'"), "{e}");
    }
}
