//! `[sweep]`: axes of dotted keys, each with a list of values, whose Cartesian product expands a
//! spec into one experiment point per combination (last axis fastest), with a label per point
//! (`model.k=5,augment.flip=false`; `[sweep.labels]` gives short labels for table values).

use super::diagnostics::join_key;
use super::{SpecError, SpecPoint};
use std::path::PathBuf;

/// One `[sweep]` axis: the dotted key, its values and, from `[sweep.labels]`, optional short
/// labels for the values (used in point labels instead of the rendered value).
pub(super) type Axis = (String, Vec<toml::Value>, Option<Vec<String>>);

/// Flatten `[sweep]` into axes sorted by key. `[sweep.labels]` maps an axis key to one short
/// label per value (e.g. `"data.simulate" = ["64x27", "128x54"]` for a table-valued axis).
pub(super) fn sweep_axes(
    sweep: &toml::Value,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<Vec<Axis>, SpecError> {
    let mut sweep = sweep.clone();
    let labels = match sweep.as_table_mut().and_then(|t| t.remove("labels")) {
        None => toml::Table::new(),
        Some(toml::Value::Table(t)) => t,
        Some(other) => {
            return Err(SpecError::key(
                &file_of("sweep"),
                "sweep.labels",
                format!(
                    "expected a table of `\"dotted.key\" = [\"label\", …]`, got {}",
                    other.type_str()
                ),
            ))
        }
    };
    let axes = sweep_values(&sweep, file_of)?;
    for k in labels.keys() {
        if !axes.iter().any(|a| &a.0 == k) {
            return Err(SpecError::key(
                &file_of("sweep"),
                format!("sweep.labels.\"{k}\""),
                "labels a key that is not swept",
            ));
        }
    }
    axes.into_iter()
        .map(|(k, values)| {
            let lab = match labels.get(&k) {
                None => None,
                Some(toml::Value::Array(a))
                    if a.len() == values.len() && a.iter().all(|x| x.is_str()) =>
                {
                    Some(
                        a.iter()
                            .filter_map(|x| x.as_str().map(str::to_string))
                            .collect(),
                    )
                }
                Some(_) => {
                    return Err(SpecError::key(
                        &file_of("sweep"),
                        format!("sweep.labels.\"{k}\""),
                        format!("expected a list of {} strings, one per value", values.len()),
                    ))
                }
            };
            Ok((k, values, lab))
        })
        .collect()
}

/// The `[sweep]` table (without `labels`) flattened to `(dotted key, values)`, checked, sorted by key.
fn sweep_values(
    sweep: &toml::Value,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<Vec<(String, Vec<toml::Value>)>, SpecError> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut Vec<(String, toml::Value)>) {
        match v {
            toml::Value::Table(t) => {
                for (k, x) in t {
                    walk(&join_key(prefix, k), x, out);
                }
            }
            other => out.push((prefix.to_string(), other.clone())),
        }
    }
    if !sweep.is_table() {
        return Err(SpecError::key(
            &file_of("sweep"),
            "sweep",
            "expected a table of `\"dotted.key\" = [values…]`",
        ));
    }
    let mut flat = Vec::new();
    walk("", sweep, &mut flat);
    let mut axes = Vec::new();
    for (k, v) in flat {
        let key = format!("sweep.\"{k}\"");
        let toml::Value::Array(values) = v else {
            return Err(SpecError::key(
                &file_of("sweep"),
                key,
                format!("expected a list of values, got {}", v.type_str()),
            ));
        };
        if values.is_empty() {
            return Err(SpecError::key(
                &file_of("sweep"),
                key,
                "needs at least one value",
            ));
        }
        let top = k.split('.').next().unwrap_or("");
        if k == "sweep" || k.starts_with("sweep.") || top == "include" || top == "name" {
            return Err(SpecError::key(
                &file_of("sweep"),
                key,
                "this key cannot be swept",
            ));
        }
        axes.push((k, values));
    }
    axes.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(axes)
}

/// A compact rendering of a swept value for point labels.
fn render(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => serde_json::to_string(other).unwrap_or_else(|_| other.to_string()),
    }
}

/// How many points the axes make: the product of their lengths (1 without a sweep).
pub(super) fn point_count(axes: &[Axis]) -> usize {
    axes.iter().map(|a| a.1.len()).product()
}

/// Point `i` (of [`point_count`]): its label and `table` with every swept key set to its value.
pub(super) fn point(
    table: &toml::Table,
    axes: &[Axis],
    mut i: usize,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<(String, toml::Table), SpecError> {
    // Mixed radix, last axis fastest.
    let mut choice = vec![0usize; axes.len()];
    for (a, axis) in axes.iter().enumerate().rev() {
        choice[a] = i % axis.1.len();
        i /= axis.1.len();
    }
    let mut t = table.clone();
    let mut label = Vec::new();
    for (a, (key, values, labels)) in axes.iter().enumerate() {
        let v = values[choice[a]].clone();
        let shown = labels
            .as_ref()
            .map(|l| l[choice[a]].clone())
            .unwrap_or_else(|| render(&v));
        label.push(format!("{key}={shown}"));
        crate::core::toml_ext::set_dotted(&mut t, key, v)
            .map_err(|r| SpecError::key(&file_of("sweep"), format!("sweep.\"{key}\""), r.reason))?;
    }
    Ok((label.join(","), t))
}

/// Two points that resolve to the same experiment are a mistake in the sweep.
pub(super) fn check_distinct(
    points: &[SpecPoint],
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<(), SpecError> {
    for i in 0..points.len() {
        for j in 0..i {
            if points[i].spec == points[j].spec {
                return Err(SpecError::key(
                    &file_of("sweep"),
                    "sweep",
                    format!(
                        "points `{}` and `{}` resolve to the same experiment",
                        points[j].label, points[i].label
                    ),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::spec::test_util::{write, BASE};
    use crate::spec::{canonical_json, load};

    #[test]
    fn sweeps_expand_and_hash_inputs_differ() {
        let d = tempfile::tempdir().unwrap();
        let p = write(
            d.path(),
            "s.toml",
            &format!(
                "{BASE}[sweep]\n\"train.epochs\" = [1, 2, 3]\n\"augment.flip\" = [true, false]\n"
            ),
        );
        let s = load(&p).unwrap();
        assert_eq!(s.points.len(), 6);
        let ids: std::collections::BTreeSet<String> = s
            .points
            .iter()
            .map(|p| canonical_json(&p.spec.identity_json()))
            .collect();
        assert_eq!(ids.len(), 6);
        assert_eq!(s.points[0].label, "augment.flip=true,train.epochs=1");
        let p = write(
            d.path(),
            "t.toml",
            &format!("{BASE}[sweep]\n\"train.epochs\" = [1, 0]\n"),
        );
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("train.epochs") && e.contains("sweep point train.epochs=0"),
            "{e}"
        );
        let p = write(
            d.path(),
            "u.toml",
            &format!("{BASE}[sweep]\n\"train.epochs\" = [1, 1]\n"),
        );
        assert!(load(&p)
            .unwrap_err()
            .to_string()
            .contains("same experiment"));
    }

    #[test]
    fn sweep_labels_name_table_valued_points() {
        let d = tempfile::tempdir().unwrap();
        let text = format!("{BASE}[sweep]\n\"train.epochs\" = [1, 2]\n\"data.simulate\" = [{{ preset = \"tiny\" }}, {{ preset = \"tiny\", seed = 5 }}]\n[sweep.labels]\n\"data.simulate\" = [\"a\", \"b\"]\n");
        let p = write(d.path(), "l.toml", &text);
        let s = load(&p).unwrap();
        assert_eq!(
            s.points
                .iter()
                .map(|p| p.label.as_str())
                .collect::<Vec<_>>(),
            [
                "data.simulate=a,train.epochs=1",
                "data.simulate=a,train.epochs=2",
                "data.simulate=b,train.epochs=1",
                "data.simulate=b,train.epochs=2"
            ]
        );
        let p = write(
            d.path(),
            "m.toml",
            &text.replace("[\"a\", \"b\"]", "[\"a\"]"),
        );
        assert!(load(&p).unwrap_err().to_string().contains("sweep.labels"));
        let p = write(
            d.path(),
            "n.toml",
            &format!("{text}\"model.k\" = [\"x\"]\n"),
        );
        assert!(load(&p).unwrap_err().to_string().contains("not swept"));
    }
}
