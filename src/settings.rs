//! `--set KEY=VALUE` settings: the parameter table a command line gives.
//!
//! Each item is `KEY=VALUE`; VALUE is read as one TOML value (number, bool,
//! array, quoted string, inline table) and, if it is not one, kept as the raw
//! text (a string), so `--set map=s2` needs no quotes. The table then goes
//! through the same checks as an experiment file's (e.g.
//! [`DomainSpec::from_table`](crate::env::DomainSpec::from_table)).

use thiserror::Error;

/// A `--set` item that is not `KEY=VALUE` (the message is one line: the item is
/// shown escaped).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum SettingError {
    #[error("--set {}: expected KEY=VALUE", item.escape_debug())]
    NoEquals { item: String },
    #[error("--set {}: the key is empty", item.escape_debug())]
    EmptyKey { item: String },
    #[error("--set {} is given twice", key.escape_debug())]
    Duplicate { key: String },
    /// A number TOML cannot hold (it would otherwise be read as a string, and the
    /// check then said "invalid type: string").
    #[error(
        "--set {}={}: the number is out of range; an integer is at most {} and a \
         number with a fraction or exponent at most about 1.8e308",
        key.escape_debug(), raw.escape_debug(), i64::MAX
    )]
    OutOfRange { key: String, raw: String },
}

/// Builds the parameter table from `KEY=VALUE` items.
pub fn settings_table(settings: &[String]) -> Result<toml::Table, SettingError> {
    let mut table = toml::Table::new();
    for item in settings {
        let Some((key, raw)) = item.split_once('=') else {
            return Err(SettingError::NoEquals { item: item.clone() });
        };
        let key = key.trim();
        if key.is_empty() {
            return Err(SettingError::EmptyKey { item: item.clone() });
        }
        let raw = raw.trim();
        let value = toml_value(raw);
        let numeric = raw
            .chars()
            .all(|c| c.is_ascii_digit() || "+-._eE".contains(c))
            && raw.chars().any(|c| c.is_ascii_digit());
        if matches!(&value, toml::Value::String(_)) && numeric && raw.parse::<f64>().is_ok() {
            return Err(SettingError::OutOfRange {
                key: key.to_owned(),
                raw: raw.to_owned(),
            });
        }
        if table.insert(key.to_owned(), value).is_some() {
            return Err(SettingError::Duplicate {
                key: key.to_owned(),
            });
        }
    }
    Ok(table)
}

/// One TOML value, or the raw text as a string. Text that parses as more than
/// the one value (`1\nn = 2`) is a string too: a setting sets one key.
pub fn toml_value(raw: &str) -> toml::Value {
    format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .filter(|t| t.len() == 1)
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn items(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn values_are_toml_or_strings() {
        let t = settings_table(&items(&[
            "n=98",
            "noise = 0.5",
            "start=[0.2,0.5]",
            "map=s2",
            "flag=true",
            "q=\"x y\"",
        ]))
        .unwrap();
        assert_eq!(t["n"], toml::Value::Integer(98));
        assert_eq!(t["noise"], toml::Value::Float(0.5));
        assert_eq!(t["start"], toml::Value::Array(vec![0.2.into(), 0.5.into()]));
        assert_eq!(t["map"], toml::Value::String("s2".into()));
        assert_eq!(t["flag"], toml::Value::Boolean(true));
        assert_eq!(t["q"], toml::Value::String("x y".into()));
        // A value smuggling a second key stays one string.
        assert_eq!(
            toml_value("1\nn = 2"),
            toml::Value::String("1\nn = 2".into())
        );
        assert!(matches!(toml_value("nan"), toml::Value::Float(f) if f.is_nan()));
    }

    #[test]
    fn malformed_items_are_named() {
        assert_eq!(
            settings_table(&items(&["n"])),
            Err(SettingError::NoEquals { item: "n".into() })
        );
        assert_eq!(
            settings_table(&items(&[" =3"])),
            Err(SettingError::EmptyKey { item: " =3".into() })
        );
        assert_eq!(
            settings_table(&items(&["n=1", "n =2"])),
            Err(SettingError::Duplicate { key: "n".into() })
        );
        assert!(settings_table(&items(&["n=1", "n =2"]))
            .unwrap_err()
            .to_string()
            .contains("given twice"));
        // A number TOML cannot hold is named as one, not passed on as a string.
        for raw in ["18446744073709551616", "1e400", "-9223372036854775809"] {
            let e = settings_table(&items(&[&format!("n={raw}")])).unwrap_err();
            assert_eq!(
                e,
                SettingError::OutOfRange {
                    key: "n".into(),
                    raw: raw.into()
                }
            );
            assert!(e.to_string().contains("out of range"), "{e}");
        }
        // Line breaks in an item stay escaped: the CLI prints errors on one line.
        assert_eq!(
            settings_table(&items(&["n\n2"])).unwrap_err().to_string(),
            "--set n\\n2: expected KEY=VALUE"
        );
    }
}
