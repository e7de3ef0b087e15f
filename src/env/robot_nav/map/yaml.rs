//! Reading a map YAML: its keys checked by name, its values by type.
//!
//! The file may be any file (a `map=` parameter names a path), so nothing read from
//! it is quoted back: unknown or odd keys are named by line and length, values by
//! kind, and serde_yaml's messages lose the text they quote. Deeply nested brackets
//! are refused by a linear scan before the YAML parser sees them.

use super::{MapError, MAP_KEYS, MAX_YAML_NESTING};

/// The YAML file, its fields checked for type and presence.
#[derive(Debug)]
pub(super) struct MapYaml {
    pub(super) image: String,
    pub(super) resolution: f64,
    pub(super) origin: Vec<f64>,
    pub(super) occupied_thresh: f64,
    pub(super) free_thresh: f64,
    pub(super) negate: bool,
    pub(super) mode: Option<String>,
    pub(super) target: Option<Vec<f64>>,
    pub(super) width: Option<u64>,
    pub(super) height: Option<u64>,
}

/// The line (from 1) on which the key `key` is written, if one begins with it.
fn key_line(yaml: &str, key: &str) -> Option<usize> {
    yaml.lines()
        .position(|l| {
            let l = l.trim_start().trim_start_matches(['"', '\'']);
            l.starts_with(key)
        })
        .map(|i| i + 1)
}

/// serde_yaml's message without the text it quotes from the file (its duplicate-key
/// message quotes the key; the path may name any file): where, and what is wrong.
fn yaml_message(e: &serde_yaml_ng::Error, yaml: &str) -> String {
    let at = e
        .location()
        .map(|l| format!("line {}, column {}: ", l.line(), l.column()))
        .unwrap_or_default();
    let text = e.to_string();
    if text.contains("duplicate entry") {
        // serde_yaml places it at the mapping's start: the line of the second
        // top-level `key:` seen twice, when there is one.
        let mut seen = std::collections::HashSet::new();
        let line = yaml.lines().position(|l| {
            let top = !l.starts_with([' ', '\t', '#', '-']);
            let key = l
                .split(':')
                .next()
                .unwrap_or("")
                .trim()
                .trim_matches(['"', '\'']);
            top && l.contains(':') && !key.is_empty() && !seen.insert(key.to_string())
        });
        let at = line.map_or(at, |i| format!("line {}: ", i + 1));
        return format!("{at}a key is given twice (each key once)");
    }
    // Anything quoted is left out, then the location serde_yaml appends.
    let mut plain = String::new();
    let mut quoted = false;
    for c in text.chars() {
        match (c, quoted) {
            ('"', false) => {
                quoted = true;
                plain.push_str("(text not shown)");
            }
            ('"', true) => quoted = false,
            (c, false) => plain.push(c),
            _ => {}
        }
    }
    let plain = match plain.find(" at line ") {
        Some(i) => plain[..i].to_string(),
        None => plain,
    };
    format!("{at}{plain}")
}

/// A YAML value as it reads in a message (one line, at most about 60 characters).
fn describe(v: &serde_yaml_ng::Value) -> String {
    use serde_yaml_ng::Value;
    let kind = match v {
        Value::Null => return "null (no value)".into(),
        Value::Bool(_) => "the boolean",
        Value::Number(_) => "the number",
        Value::String(_) => "the string",
        Value::Sequence(_) => "the list",
        Value::Mapping(_) => "the mapping",
        Value::Tagged(_) => "the tagged value",
    };
    let text = match v {
        Value::String(s) => format!("{s:?}"),
        other => serde_yaml_ng::to_string(other).unwrap_or_default(),
    };
    let mut text = text.split_whitespace().collect::<Vec<_>>().join(" ");
    if text.chars().count() > 60 {
        text = text.chars().take(57).collect::<String>() + "...";
    }
    format!("{kind} {text}")
}

/// The line and column (1-based) of the first flow bracket nested deeper than
/// [`MAX_YAML_NESTING`], outside quotes and comments; `None` if there is none.
fn too_deep(yaml: &str) -> Option<(usize, usize)> {
    let (mut depth, mut line, mut col) = (0usize, 1usize, 0usize);
    let (mut single, mut double, mut comment, mut escaped) = (false, false, false, false);
    let mut prev = '\n';
    for c in yaml.chars() {
        col += 1;
        if c == '\n' {
            (line, col, comment) = (line + 1, 0, false);
            prev = c;
            continue;
        }
        if comment {
            continue;
        }
        if double {
            match (escaped, c) {
                (true, _) => escaped = false,
                (false, '\\') => escaped = true,
                (false, '"') => double = false,
                _ => {}
            }
        } else if single {
            single = c != '\'';
        } else {
            match c {
                '#' if prev.is_whitespace() => comment = true,
                '"' => double = true,
                '\'' => single = true,
                '[' | '{' => {
                    depth += 1;
                    if depth > MAX_YAML_NESTING {
                        return Some((line, col));
                    }
                }
                ']' | '}' => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
        prev = c;
    }
    None
}

impl MapYaml {
    /// Reads the fields from the YAML text, rejecting unknown keys, missing
    /// required keys and values of the wrong type by name.
    pub(super) fn parse(file: &str, yaml: &str) -> Result<MapYaml, MapError> {
        use serde_yaml_ng::Value;
        if let Some((line, column)) = too_deep(yaml) {
            return Err(MapError::Yaml {
                file: file.to_string(),
                message: format!(
                    "brackets nested deeper than {MAX_YAML_NESTING} at line {line}, \
                     column {column} (a map YAML needs 1)"
                ),
            });
        }
        let value: Value = serde_yaml_ng::from_str(yaml).map_err(|e| MapError::Yaml {
            file: file.to_string(),
            message: yaml_message(&e, yaml),
        })?;
        let Value::Mapping(map) = value else {
            // What the file holds is named by its kind, never quoted: the path may name
            // any file (`map=/etc/shadow` would otherwise show its first line, #26).
            let kind = match value {
                Value::Null => "empty (no YAML document)",
                Value::Bool(_) => "a boolean",
                Value::Number(_) => "a number",
                Value::String(_) => "a string (text that is not `key: value` lines)",
                Value::Sequence(_) => "a list",
                Value::Mapping(_) => "a mapping",
                Value::Tagged(_) => "a tagged value",
            };
            return Err(MapError::Yaml {
                file: file.to_string(),
                message: format!(
                    "the whole file is {kind}; a map YAML is a mapping of keys ({})",
                    MAP_KEYS.join(", ")
                ),
            });
        };
        for key in map.keys() {
            let name = match key {
                Value::String(s) => s.clone(),
                other => describe(other),
            };
            if let Value::String(k) = key {
                let plain = k.chars().count() <= 40
                    && k.chars()
                        .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
                if !plain {
                    // Quoting it could show a line of any file (/etc/shadow's first line
                    // reads as a key): its line and length only.
                    let line = key_line(yaml, k);
                    return Err(MapError::OddKey {
                        file: file.to_string(),
                        line,
                        chars: k.chars().count(),
                    });
                }
            }
            if !MAP_KEYS.contains(&name.as_str()) {
                let suggestion = crate::params::did_you_mean(&name, MAP_KEYS).map(str::to_owned);
                return Err(MapError::UnknownKey {
                    file: file.to_string(),
                    line: key_line(yaml, &name),
                    key: name,
                    suggestion,
                });
            }
        }
        let get = |key: &str| map.get(key).filter(|v| !v.is_null());
        let missing = |key: &str, allowed: &str| {
            MapError::field(file, key, "nothing (the key is missing)", allowed)
        };
        let wrong =
            |key: &str, v: &Value, allowed: &str| MapError::field(file, key, describe(v), allowed);
        let number = |key: &str, allowed: &str| -> Result<Option<f64>, MapError> {
            match get(key) {
                None => Ok(None),
                Some(Value::Number(n)) => Ok(n.as_f64()),
                Some(v) => Err(wrong(key, v, allowed)),
            }
        };
        let numbers =
            |key: &str, len: usize, allowed: &str| -> Result<Option<Vec<f64>>, MapError> {
                match get(key) {
                    None => Ok(None),
                    Some(Value::Sequence(items)) if items.len() == len => items
                        .iter()
                        .map(|item| match item {
                            Value::Number(n) => n.as_f64().ok_or_else(|| wrong(key, item, allowed)),
                            _ => Err(wrong(key, item, allowed)),
                        })
                        .collect::<Result<Vec<f64>, _>>()
                        .map(Some),
                    Some(v) => Err(wrong(key, v, allowed)),
                }
            };
        let cells = |key: &str| -> Result<Option<u64>, MapError> {
            const ALLOWED: &str = "an integer >= 1 (the image's size in cells)";
            match get(key) {
                None => Ok(None),
                Some(v @ Value::Number(n)) => match n.as_u64() {
                    Some(c) if c >= 1 => Ok(Some(c)),
                    _ => Err(wrong(key, v, ALLOWED)),
                },
                Some(v) => Err(wrong(key, v, ALLOWED)),
            }
        };
        const IMAGE: &str = "the path of a PGM or PNG image (relative to the YAML file)";
        let image = match get("image") {
            None => return Err(missing("image", IMAGE)),
            Some(Value::String(s)) => s.clone(),
            Some(v) => return Err(wrong("image", v, IMAGE)),
        };
        const RES: &str = "a finite number > 0 (metres per pixel)";
        let resolution = number("resolution", RES)?.ok_or_else(|| missing("resolution", RES))?;
        const ORIGIN: &str = "[x, y, yaw], three finite numbers";
        let origin = numbers("origin", 3, ORIGIN)?.ok_or_else(|| missing("origin", ORIGIN))?;
        const THRESH: &str = "a number in [0, 1]";
        let occupied_thresh =
            number("occupied_thresh", THRESH)?.ok_or_else(|| missing("occupied_thresh", THRESH))?;
        let free_thresh =
            number("free_thresh", THRESH)?.ok_or_else(|| missing("free_thresh", THRESH))?;
        // `negate` is an integer 0/1 in ROS files; `true`/`false` is accepted too.
        const NEGATE: &str = "0 or 1";
        let negate = match get("negate") {
            None => return Err(missing("negate", NEGATE)),
            Some(Value::Bool(b)) => *b,
            Some(Value::Number(n)) if n.as_f64() == Some(0.0) => false,
            Some(Value::Number(n)) if n.as_f64() == Some(1.0) => true,
            Some(v) => return Err(wrong("negate", v, NEGATE)),
        };
        const MODE: &str = "one of trinary, scale, raw";
        let mode = match get("mode") {
            None => None,
            Some(Value::String(s)) => Some(s.clone()),
            Some(v) => return Err(wrong("mode", v, MODE)),
        };
        let target = numbers(
            "target",
            4,
            "[xmin, ymin, xmax, ymax], four numbers in metres",
        )?;
        Ok(MapYaml {
            image,
            resolution,
            origin,
            occupied_thresh,
            free_thresh,
            negate,
            mode,
            target,
            width: cells("width")?,
            height: cells("height")?,
        })
    }
}
