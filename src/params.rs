//! Parameter validation shared by every module.
//!
//! Parameters are plain serde structs (what a TOML file or `--set` holds); each
//! is validated once into a checked value, so an invalid configuration cannot
//! start running (the linfa pattern). A failure is a [`ParamError`] that names
//! the field, what was found and what is allowed.

use std::fmt;

/// A parameter value that is not allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: found {found}, allowed {allowed}")]
pub struct ParamError {
    /// Dotted path of the field, e.g. `puddle_world.noise`.
    pub field: String,
    /// The value found, as the user wrote it (or a description of it).
    pub found: String,
    /// What is allowed, in words: `a number in [0, 1]`, `one of 13, 98`.
    pub allowed: String,
}

impl ParamError {
    pub fn new(
        field: impl Into<String>,
        found: impl fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        ParamError {
            field: field.into(),
            found: found.to_string(),
            allowed: allowed.into(),
        }
    }

    /// Prefix the field path with a section name (`section.field`).
    pub fn within(mut self, section: &str) -> Self {
        self.field = format!("{section}.{}", self.field);
        self
    }
}

/// Checks that `value` is finite and inside `[lo, hi]`.
pub fn check_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(ParamError::new(
            field,
            value,
            format!("a finite number in [{lo}, {hi}]"),
        ))
    }
}

/// Checks that `value` is finite and strictly positive.
pub fn check_positive(field: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ParamError::new(field, value, "a finite number > 0"))
    }
}

/// Checks that `value` is finite and not negative.
pub fn check_non_negative(field: &str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(ParamError::new(field, value, "a finite number >= 0"))
    }
}

/// Checks that an integer is at least `min`.
pub fn check_at_least(field: &str, value: usize, min: usize) -> Result<usize, ParamError> {
    if value >= min {
        Ok(value)
    } else {
        Err(ParamError::new(
            field,
            value,
            format!("an integer >= {min}"),
        ))
    }
}

/// The closest of `candidates` to `word` by edit distance, if it is close enough
/// to be a plausible typo ("did you mean …"; Levenshtein distance, from `strsim`).
pub fn did_you_mean<'a>(word: &str, candidates: &[&'a str]) -> Option<&'a str> {
    candidates
        .iter()
        .map(|c| (strsim::levenshtein(word, c), *c))
        .filter(|(d, c)| *d <= (c.len().max(word.len()) / 3).max(2))
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// A parameter table that does not deserialise into its struct: where
/// (`serde_path_to_error`'s path of the value at fault, e.g. `rbf.counts[1]`; `.` for
/// the table itself) and serde's message (`invalid type: …, expected …`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}{}", if path == "." || message.contains(&format!("`{path}`")) { String::new() } else { format!(" in `{path}`") })]
pub struct TableError {
    pub path: String,
    pub message: String,
}

impl TableError {
    /// The top-level key at fault, if the fault is inside one.
    pub fn key(&self) -> Option<&str> {
        (self.path != ".").then(|| {
            let end = self.path.find(['.', '[']).unwrap_or(self.path.len());
            &self.path[..end]
        })
    }
}

/// Deserialises `table` into `T`; the error names the path of the value at fault.
pub fn from_table<T: serde::de::DeserializeOwned>(table: &toml::Table) -> Result<T, TableError> {
    serde_path_to_error::deserialize(toml::Value::Table(table.clone())).map_err(
        |e: serde_path_to_error::Error<toml::de::Error>| TableError {
            path: e.path().to_string(),
            message: one_line(&e.inner().message()),
        },
    )
}

/// A deserialisation error as one line: toml puts the path of the offending key
/// ("in `tiles.tiles`") on a line of its own; messages here are one line each. An
/// unknown key or variant gets a "did you mean" when one of those allowed is close
/// ([`with_suggestion`]).
pub fn one_line(e: &impl std::fmt::Display) -> String {
    let line = e
        .to_string()
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ");
    with_suggestion(&line)
}

/// serde's `unknown field `trails`, expected one of `id`, …, `trials`, …` with
/// ` (did you mean `trials`?)` after the name when an allowed one is close
/// ([`did_you_mean`]), and its `there are no fields` (a table that takes no keys)
/// said plainly.
pub fn with_suggestion(message: &str) -> String {
    let message = message.replace(
        ", there are no fields",
        "; this table takes no keys: leave it out",
    );
    for lead in ["unknown field `", "unknown variant `"] {
        let Some(start) = message.find(lead) else {
            continue;
        };
        let name_start = start + lead.len();
        let Some(len) = message[name_start..].find('`') else {
            continue;
        };
        let name = &message[name_start..name_start + len];
        let after = name_start + len + 1;
        let allowed: Vec<&str> = message[after..].split('`').skip(1).step_by(2).collect();
        if let Some(best) = did_you_mean(name, &allowed) {
            return format!(
                "{} (did you mean `{best}`?){}",
                &message[..after],
                &message[after..]
            );
        }
    }
    message
}

/// Deserializes a fixed-size array (`#[serde(deserialize_with = "exact_array")]`),
/// refusing a list of any other length: read from a file's text (`toml::from_str`),
/// serde's arrays drop the items after the N-th silently (`grid = [5, 5, 999999]` was
/// read as `[5, 5]`, #26); tables read as `toml::Value`s already refuse them.
pub fn exact_array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    let v = <Vec<T> as serde::Deserialize>::deserialize(d)?;
    let n = v.len();
    v.try_into().map_err(|_| {
        serde::de::Error::invalid_length(n, &format!("a list of exactly {N} values").as_str())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_checks_name_the_field() {
        let e = check_range("noise", -1.0, 0.0, 1.0).unwrap_err();
        assert_eq!(e.field, "noise");
        assert!(e.to_string().contains("[0, 1]"));
        assert!(check_range("noise", f64::NAN, 0.0, 1.0).is_err());
        assert_eq!(check_range("noise", 0.5, 0.0, 1.0), Ok(0.5));
        assert!(check_positive("x", 0.0).is_err());
        assert!(check_at_least("n", 2, 3).is_err());
    }

    #[test]
    fn suggestions_for_typos() {
        assert_eq!(
            did_you_mean("nosie", &["noise", "time_limit"]),
            Some("noise")
        );
        assert_eq!(did_you_mean("zzzzzzzz", &["noise", "n"]), None);
    }

    #[test]
    fn serde_messages_get_a_suggestion_and_no_fields_said_plainly() {
        assert_eq!(
            with_suggestion("unknown field `trails`, expected one of `id`, `trials`, `seed`"),
            "unknown field `trails` (did you mean `trials`?), expected one of `id`, `trials`, `seed`"
        );
        assert_eq!(
            with_suggestion("unknown variant `valeus`, expected `values` or `lstd`"),
            "unknown variant `valeus` (did you mean `values`?), expected `values` or `lstd`"
        );
        let far = "unknown field `zzzzzz`, expected `a` or `b`";
        assert_eq!(with_suggestion(far), far);
        assert_eq!(
            with_suggestion("unknown field `x`, there are no fields"),
            "unknown field `x`; this table takes no keys: leave it out"
        );
    }
}
