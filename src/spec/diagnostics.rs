//! The spec's error wording: [`SpecError`] (file, dotted key, reason, in one line), serde's
//! messages reworded into the spec's terms, and the search that finds the dotted key at fault
//! inside a section that fails to deserialise.
//!
//! Every error names the file that set the key (an included base spec, when the key came from
//! there), the dotted key and the reason:
//! `experiments/x.toml: key `model.kk`: unknown key (did you mean `k`?)`.

use crate::core::{did_you_mean, ParamError};
use std::path::{Path, PathBuf};

/// A bad spec: the file, the dotted key (empty for file-level problems) and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    #[error("{}: key `{key}`: {reason}", file.display())]
    Key {
        file: PathBuf,
        key: String,
        reason: String,
    },
    #[error("{}: {reason}", file.display())]
    File { file: PathBuf, reason: String },
}

impl SpecError {
    /// A spec is always input.
    pub fn is_input(&self) -> bool {
        true
    }
    pub fn key(file: &Path, key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Key {
            file: file.to_path_buf(),
            key: key.into(),
            reason: reason.into(),
        }
    }
    pub fn file(file: &Path, reason: impl Into<String>) -> Self {
        Self::File {
            file: file.to_path_buf(),
            reason: reason.into(),
        }
    }
}

/// `prefix.rest`, or `prefix[i]…` when `rest` is an index; either part may be empty.
pub(super) fn join_key(prefix: &str, rest: &str) -> String {
    match (prefix.is_empty(), rest.is_empty()) {
        (true, _) => rest.to_string(),
        (_, true) => prefix.to_string(),
        _ if rest.starts_with('[') => format!("{prefix}{rest}"),
        _ => format!("{prefix}.{rest}"),
    }
}

/// Find the dotted path, inside `v`, of the value that makes `check` fail with `msg`: a key
/// whose removal changes the error is the culprit; descend into it. Empty when the table itself
/// is at fault (e.g. a missing field).
pub(super) fn locate(
    v: &toml::Value,
    check: &dyn Fn(&toml::Value) -> Option<String>,
    msg: &str,
) -> String {
    match v {
        toml::Value::Table(t) => {
            for (k, sub) in t {
                let mut without = t.clone();
                without.remove(k);
                if check(&toml::Value::Table(without)).as_deref() != Some(msg) {
                    let sub_check = |cand: &toml::Value| {
                        let mut t2 = t.clone();
                        t2.insert(k.clone(), cand.clone());
                        check(&toml::Value::Table(t2))
                    };
                    let rest = locate(sub, &sub_check, msg);
                    return join_key(k, &rest);
                }
            }
            String::new()
        }
        toml::Value::Array(a) => {
            for (i, sub) in a.iter().enumerate() {
                let mut without = a.clone();
                without.remove(i);
                if check(&toml::Value::Array(without)).as_deref() != Some(msg) {
                    let sub_check = |cand: &toml::Value| {
                        let mut a2 = a.clone();
                        a2[i] = cand.clone();
                        check(&toml::Value::Array(a2))
                    };
                    let rest = locate(sub, &sub_check, msg);
                    return join_key(&format!("[{i}]"), &rest);
                }
            }
            String::new()
        }
        _ => String::new(),
    }
}

/// Turn serde's messages into the spec's wording: "unknown field `kk`, expected one of `k`, …"
/// → "unknown key (did you mean `k`?)".
pub(super) fn reword(msg: &str) -> String {
    let msg = msg.trim().replace('\n', " ");
    if let Some(rest) = msg.strip_prefix("unknown field ") {
        let names: Vec<&str> = rest.split('`').skip(1).step_by(2).collect();
        if let Some((unknown, expected)) = names.split_first() {
            let expected: Vec<&str> = expected.to_vec();
            return match did_you_mean(unknown, &expected) {
                Some(s) => format!("unknown key (did you mean `{s}`?)"),
                None if expected.is_empty() => "unknown key (this table takes no keys)".to_string(),
                None => format!(
                    "unknown key (expected one of {})",
                    expected
                        .iter()
                        .map(|e| format!("`{e}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            };
        }
    }
    if let Some(rest) = msg.strip_prefix("unknown variant ") {
        let names: Vec<&str> = rest.split('`').skip(1).step_by(2).collect();
        if let Some((unknown, expected)) = names.split_first() {
            let list = expected
                .iter()
                .map(|e| format!("`{e}`"))
                .collect::<Vec<_>>()
                .join(", ");
            return match did_you_mean(unknown, expected) {
                Some(s) => format!(
                    "unknown value `{unknown}` (did you mean `{s}`? expected one of {list})"
                ),
                None => format!("unknown value `{unknown}` (expected one of {list})"),
            };
        }
    }
    // "invalid type: string \"2\", expected usize" → "expected a non-negative integer, got string \"2\"".
    for prefix in ["invalid type: ", "invalid value: "] {
        if let Some((got, expected)) = msg
            .strip_prefix(prefix)
            .and_then(|rest| rest.rsplit_once(", expected "))
        {
            let expected = match expected {
                "usize" | "u8" | "u16" | "u32" | "u64" | "u128" => "a non-negative integer",
                "isize" | "i8" | "i16" | "i32" | "i64" | "i128" => "an integer",
                "f32" | "f64" => "a number",
                "a boolean" | "bool" => "a boolean (true or false)",
                "string only" | "a string" => "a string",
                "a sequence" => "a list",
                other => other,
            };
            let got = match got {
                "sequence" => "a list".to_string(),
                "map" => "a table".to_string(),
                "unit variant" => return format!("expected {expected}"),
                g => match g.strip_prefix("floating point ") {
                    Some(f) => format!("the number {f}"),
                    None => g.to_string(),
                },
            };
            return format!("expected {expected}, got {got}");
        }
    }
    msg
}

/// Deserialise one section, naming the key at fault.
pub(super) fn section<T: serde::de::DeserializeOwned + Default>(
    table: &toml::Table,
    name: &str,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<T, SpecError> {
    let Some(v) = table.get(name) else {
        return Ok(T::default());
    };
    if !v.is_table() {
        return Err(SpecError::key(
            &file_of(name),
            name,
            format!("expected a table, got {}", v.type_str()),
        ));
    }
    from_value::<T>(v, name, file_of)
}

/// Deserialise `v`, the value at dotted key `name`, naming the key at fault in the reworded error.
fn from_value<T: serde::de::DeserializeOwned>(
    v: &toml::Value,
    name: &str,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<T, SpecError> {
    let check = |v: &toml::Value| {
        T::deserialize(v.clone())
            .err()
            .map(|e| e.message().to_string())
    };
    match T::deserialize(v.clone()) {
        Ok(t) => Ok(t),
        Err(e) => {
            let msg = e.message().to_string();
            let key = join_key(name, &locate(v, &check, &msg));
            Err(SpecError::key(&file_of(&key), key, reword(&msg)))
        }
    }
}

/// A section's `validate()` error as a spec error, its key made dotted under `section`.
pub(super) fn param_err(
    e: ParamError,
    section: &str,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> SpecError {
    let key = join_key(section, &e.key);
    SpecError::key(&file_of(&key), key, e.reason)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::load;
    use crate::spec::test_util::{write, BASE};

    #[test]
    fn unknown_keys_are_named_with_a_suggestion() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), "x.toml", &format!("{BASE}[train]\nepochz = 3\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `train.epochz`") && e.contains("did you mean `epochs`"),
            "{e}"
        );
        let p = write(d.path(), "y.toml", &format!("sed = 1\n{BASE}"));
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `sed`") && e.contains("did you mean `seed`"),
            "{e}"
        );
        let p = write(
            d.path(),
            "z.toml",
            &format!("{BASE}[folds]\nscheme = \"lsoo\"\n"),
        );
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `folds.scheme`") && e.contains("did you mean `loso`"),
            "{e}"
        );
    }

    #[test]
    fn serde_type_messages_are_reworded() {
        assert_eq!(
            reword("invalid type: string \"2\", expected usize"),
            "expected a non-negative integer, got string \"2\""
        );
        assert_eq!(
            reword("invalid value: integer `-1`, expected usize"),
            "expected a non-negative integer, got integer `-1`"
        );
        assert_eq!(
            reword("invalid type: floating point `1.5`, expected u32"),
            "expected a non-negative integer, got the number `1.5`"
        );
        assert_eq!(
            reword("invalid type: string \"x\", expected f64"),
            "expected a number, got string \"x\""
        );
        assert_eq!(
            reword("invalid type: sequence, expected a boolean"),
            "expected a boolean (true or false), got a list"
        );
        assert_eq!(
            reword("invalid type: map, expected i64"),
            "expected an integer, got a table"
        );
        assert_eq!(
            reword("invalid type: unit variant, expected string only"),
            "expected a string"
        );
        assert_eq!(reword("missing field `kind`"), "missing field `kind`");
    }

    #[test]
    fn wrong_types_and_ranges_name_the_key() {
        let d = tempfile::tempdir().unwrap();
        let p = write(
            d.path(),
            "x.toml",
            &format!("{BASE}[train]\nepochs = \"ten\"\n"),
        );
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `train.epochs`: expected a non-negative integer, got string \"ten\""),
            "{e}"
        );
        let p = write(d.path(), "y.toml", &format!("{BASE}[train]\nepochs = 0\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `train.epochs`") && e.contains("≥ 1"), "{e}");
        let p = write(
            d.path(),
            "w.toml",
            "[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"knnn\"\n",
        );
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `model.kind`")
                && e.contains("did you mean `knn`")
                && e.contains("kernel_ridge"),
            "{e}"
        );
        let p = write(d.path(), "v.toml", &format!("{BASE}[folds]\nscheme = \"list\"\nfolds = [{{ id = \"a\", train = [1], tset = [2] }}]\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `folds.folds[0].tset`") && e.contains("did you mean `test`"),
            "{e}"
        );
    }
}
