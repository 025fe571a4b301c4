//! TOML tables as layered configuration: merge an override into a base (specs' `include`, the
//! simulator's `--config` and `--set`) and set a value by dotted key (`model.hog.cell`).

use crate::core::names::suggestion;

/// Why a merge or a dotted key failed; `key` is the full dotted key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct TomlKeyError {
    pub key: String,
    pub reason: String,
}

/// Merge `over` into `base`: tables recursively, every other value replaced, new keys added.
pub fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Merge `over` into `base` where `base` is a complete schema: a key that `base` lacks or a value
/// of another type is an error naming the key (with a did-you-mean). An integer may replace a
/// float (`pitch_m = 1`).
pub fn merge_known(
    base: &mut toml::Table,
    over: &toml::Table,
    prefix: &str,
) -> Result<(), TomlKeyError> {
    for (k, v) in over {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        let known: Vec<&str> = base.keys().map(|s| s.as_str()).collect();
        let reason_unknown = format!("unknown key{}", suggestion(k, &known));
        match base.get_mut(k) {
            None => {
                return Err(TomlKeyError {
                    key,
                    reason: reason_unknown,
                })
            }
            Some(toml::Value::Table(bt)) => match v {
                toml::Value::Table(ot) => merge_known(bt, ot, &key)?,
                other => {
                    return Err(TomlKeyError {
                        key,
                        reason: format!("must be a table, got {other}"),
                    })
                }
            },
            Some(slot) => {
                let v2 = match (&*slot, v) {
                    (toml::Value::Float(_), toml::Value::Integer(i)) => {
                        toml::Value::Float(*i as f64)
                    }
                    (a, b) if std::mem::discriminant(a) != std::mem::discriminant(b) => {
                        return Err(TomlKeyError {
                            key,
                            reason: format!("expected {}, got {}", a.type_str(), b.type_str()),
                        })
                    }
                    _ => v.clone(),
                };
                *slot = v2;
            }
        }
    }
    Ok(())
}

/// Set `key` (dotted, e.g. `model.hog.cell`) in `t`, creating the tables on the way.
pub fn set_dotted(t: &mut toml::Table, key: &str, v: toml::Value) -> Result<(), TomlKeyError> {
    let mut parts = key.split('.').peekable();
    let mut cur = t;
    while let Some(p) = parts.next() {
        if parts.peek().is_none() {
            cur.insert(p.to_string(), v);
            return Ok(());
        }
        let entry = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = entry.as_table_mut().ok_or_else(|| TomlKeyError {
            key: key.to_string(),
            reason: format!("`{p}` is not a table"),
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(s: &str) -> toml::Table {
        toml::from_str(s).unwrap()
    }

    #[test]
    fn merge_recurses_into_tables_and_replaces_values() {
        let mut base = t("a = 1\n[m]\nk = 10\nw = \"d\"\n");
        merge(&mut base, t("b = 2\n[m]\nk = 5\n"));
        assert_eq!(base, t("a = 1\nb = 2\n[m]\nk = 5\nw = \"d\"\n"));
    }

    #[test]
    fn merge_known_names_unknown_keys_and_wrong_types() {
        let mut base = t("[sensor]\nnoise_sd = 0.5\nbits = 8\n");
        merge_known(&mut base, &t("[sensor]\nnoise_sd = 1\n"), "").unwrap();
        assert_eq!(base["sensor"]["noise_sd"].as_float(), Some(1.0));
        let e = merge_known(&mut base, &t("[sensor]\nnoize_sd = 1.0\n"), "").unwrap_err();
        assert_eq!(e.key, "sensor.noize_sd");
        assert!(e.reason.contains("did you mean `noise_sd`"), "{e}");
        let e = merge_known(&mut base, &t("[sensor]\nbits = \"x\"\n"), "").unwrap_err();
        assert!(e.reason.contains("expected integer, got string"), "{e}");
    }

    #[test]
    fn dotted_keys_create_tables_and_refuse_to_descend_into_values() {
        let mut base = t("a = 1\n");
        set_dotted(&mut base, "m.hog.cell", toml::Value::Integer(8)).unwrap();
        assert_eq!(base["m"]["hog"]["cell"].as_integer(), Some(8));
        let e = set_dotted(&mut base, "a.b", toml::Value::Integer(1)).unwrap_err();
        assert!(e.reason.contains("`a` is not a table"), "{e}");
    }
}
