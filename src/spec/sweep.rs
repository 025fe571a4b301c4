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

/// Upper bound on the points of one spec's `[sweep]` (the product of its axes' lengths,
/// computed with checked arithmetic so that a product that wraps around cannot pass). The
/// ablations sweep a few to a few dozen points; 10,000 is generous, and a sweep past it would
/// plan more units than anyone runs, so it fails at load time.
pub const MAX_SWEEP_POINTS: usize = 10_000;

/// Upper bound on the axes (swept keys) of one `[sweep]`: every point sets every axis, so the
/// work of expanding is points × axes. The point bound already leaves at most 13 axes of two or
/// more values; 256 leaves room for single-valued axes.
pub const MAX_SWEEP_AXES: usize = 256;

/// How many points the axes make: the product of their lengths (1 without a sweep), checked
/// against [`MAX_SWEEP_POINTS`] and [`MAX_SWEEP_AXES`].
pub(super) fn point_count(
    axes: &[Axis],
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<usize, SpecError> {
    let product = axes
        .iter()
        .try_fold(1usize, |n, a| n.checked_mul(a.1.len()));
    match product {
        Some(n) if n <= MAX_SWEEP_POINTS => {}
        _ => {
            let shown = match product {
                Some(n) => n.to_string(),
                None => format!("{} or more", usize::MAX as u128 + 1),
            };
            return Err(SpecError::key(
                &file_of("sweep"),
                "sweep",
                format!(
                    "{} axes make {shown} points (the product of their lengths), more than \
                     allowed (at most {MAX_SWEEP_POINTS}, `MAX_SWEEP_POINTS`)",
                    axes.len()
                ),
            ));
        }
    }
    if axes.len() > MAX_SWEEP_AXES {
        return Err(SpecError::key(
            &file_of("sweep"),
            "sweep",
            format!(
                "{} swept keys is more than allowed (at most {MAX_SWEEP_AXES}, `MAX_SWEEP_AXES`)",
                axes.len()
            ),
        ));
    }
    Ok(product.unwrap_or(0))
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

/// Two points that resolve to the same experiment, or that share a label, are a mistake in the
/// sweep. Both checks hash (linear in the points): a point's experiment by a hash of its
/// serialised resolved spec (equal specs serialise alike; equal hashes are confirmed by
/// comparing the specs), its label as is.
pub(super) fn check_distinct(
    points: &[SpecPoint],
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<(), SpecError> {
    use std::collections::HashMap;
    use std::hash::{Hash, Hasher};
    let mut specs: HashMap<u64, Vec<usize>> = HashMap::with_capacity(points.len());
    let mut labels: HashMap<&str, usize> = HashMap::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        let mut h = std::collections::hash_map::DefaultHasher::new();
        serde_json::to_string(&p.spec)
            .unwrap_or_default()
            .hash(&mut h);
        let same = specs.entry(h.finish()).or_default();
        if let Some(&j) = same.iter().find(|&&j| points[j].spec == p.spec) {
            return Err(SpecError::key(
                &file_of("sweep"),
                "sweep",
                format!(
                    "points `{}` and `{}` resolve to the same experiment",
                    points[j].label, p.label
                ),
            ));
        }
        same.push(i);
        if let Some(&j) = labels.get(p.label.as_str()) {
            return Err(SpecError::key(
                &file_of("sweep"),
                "sweep",
                format!(
                    "points {} and {} have the same label `{}` (give distinct [sweep.labels])",
                    j + 1,
                    i + 1,
                    p.label
                ),
            ));
        }
        labels.insert(&p.label, i);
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

    /// A `[sweep]` of one axis per entry of `lens`, with values 1..=len, over keys that any
    /// positive integer makes valid, so that every point is a distinct, valid experiment.
    fn axes(lens: &[usize]) -> String {
        let keys = [
            "train.epochs",
            "train.batch",
            "seed",
            "train.checkpoint_every",
            "data.train_stride",
        ];
        let mut s = String::from("[sweep]\n");
        for (a, &n) in lens.iter().enumerate() {
            let vals: Vec<String> = (1..=n).map(|v| v.to_string()).collect();
            s.push_str(&format!("\"{}\" = [{}]\n", keys[a], vals.join(", ")));
        }
        s
    }

    #[test]
    fn sweep_point_count_is_checked_and_capped() {
        use super::MAX_SWEEP_POINTS;
        let d = tempfile::tempdir().unwrap();
        // 64 two-valued axes: 2⁶⁴ points, which wraps to 0 without checked arithmetic.
        let mut text = format!("{BASE}[sweep]\n");
        for a in 0..64 {
            text.push_str(&format!("\"description{a}\" = [\"x\", \"y\"]\n"));
        }
        let p = write(d.path(), "wrap.toml", &text);
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `sweep`")
                && e.contains("18446744073709551616 or more")
                && e.contains(&MAX_SWEEP_POINTS.to_string())
                && e.contains("MAX_SWEEP_POINTS"),
            "{e}"
        );
        // 10⁵ points: refused by the cap before any point is resolved.
        let p = write(
            d.path(),
            "big.toml",
            &format!("{BASE}{}", axes(&[10, 10, 10, 10, 10])),
        );
        let t0 = std::time::Instant::now();
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `sweep`") && e.contains("100000 points"),
            "{e}"
        );
        assert!(t0.elapsed().as_secs_f64() < 1.0, "{:?}", t0.elapsed());
    }

    #[test]
    fn a_sweep_at_the_cap_loads_in_linear_time() {
        let d = tempfile::tempdir().unwrap();
        // 10⁴ points, all distinct.
        let p = write(
            d.path(),
            "cap.toml",
            &format!("{BASE}{}", axes(&[10, 10, 10, 10])),
        );
        let t0 = std::time::Instant::now();
        let s = load(&p).unwrap();
        let took = t0.elapsed();
        assert_eq!(s.points.len(), super::MAX_SWEEP_POINTS);
        // Generous for a debug build on a loaded machine; the quadratic check took minutes.
        assert!(took.as_secs_f64() < 10.0, "{took:?}");
        // The duplicate checks alone, on the loaded points: linear (hashed).
        let t0 = std::time::Instant::now();
        super::check_distinct(&s.points, &|_| p.clone()).unwrap();
        assert!(t0.elapsed().as_secs_f64() < 2.0, "{:?}", t0.elapsed());
        // A duplicate far apart is found, and so is a repeated label.
        let mut pts = s.points.clone();
        pts[9_999].spec = pts[0].spec.clone();
        let e = super::check_distinct(&pts, &|_| p.clone())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("same experiment") && e.contains(&pts[9_999].label),
            "{e}"
        );
        let mut pts = s.points.clone();
        pts[9_999].label = pts[3].label.clone();
        let e = super::check_distinct(&pts, &|_| p.clone())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("same label") && e.contains("points 4 and 10000"),
            "{e}"
        );
    }

    #[test]
    fn repeated_sweep_labels_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let text = format!("{BASE}[sweep]\n\"train.epochs\" = [1, 2]\n[sweep.labels]\n\"train.epochs\" = [\"a\", \"a\"]\n");
        let p = write(d.path(), "l.toml", &text);
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `sweep`") && e.contains("same label `train.epochs=a`"),
            "{e}"
        );
    }
}
