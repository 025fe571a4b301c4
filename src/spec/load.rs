//! Reading a spec file: the raw TOML, its `include`s merged under it (this file's keys win,
//! tables merge recursively, a base's `name` is never inherited) with a record of which file set
//! each key, the `[sweep]` expanded, and every point resolved into the typed
//! [`ExperimentSpec`] and checked before any work starts.

use super::diagnostics::{join_key, locate, param_err, reword, section};
use super::schema::{
    valid_name, DataSpec, ExperimentSpec, FoldsSpec, SpecFile, SpecPoint, TOP_KEYS,
};
use super::sweep::{check_distinct, point, point_count, sweep_axes};
use super::SpecError;
use crate::core::did_you_mean;
use crate::features::augment::AugmentSpec;
use crate::models::train_spec::TrainSpec;
use crate::models::ModelSpec;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

/// Load, merge, expand and check a spec file: every point resolved, every value validated.
pub fn load(path: &Path) -> Result<SpecFile, SpecError> {
    let mut origins = Origins::default();
    let mut table = load_raw(path, &mut Vec::new(), &mut origins)?;
    let file_of = |key: &str| origins.file_of(key, path);
    let default_name = default_name(path);
    let axes = match table.remove("sweep") {
        Some(s) => sweep_axes(&s, &file_of)?,
        None => Vec::new(),
    };
    let mut points = Vec::new();
    for i in 0..point_count(&axes) {
        let (label, t) = point(&table, &axes, i, &file_of)?;
        let spec = resolve_point(&t, path, &default_name, &file_of).map_err(|e| match e {
            SpecError::Key { file, key, reason } if !label.is_empty() => SpecError::Key {
                file,
                key,
                reason: format!("{reason} (sweep point {label})"),
            },
            other => other,
        })?;
        points.push(SpecPoint { label, spec });
    }
    check_distinct(&points, &file_of)?;
    let name = points
        .first()
        .map(|p| p.spec.name.clone())
        .unwrap_or(default_name);
    Ok(SpecFile {
        path: path.to_path_buf(),
        name,
        points,
    })
}

/// The default experiment name of a spec file: its path under `experiments/` without `.toml`,
/// or its file stem when it does not lie under an `experiments` folder.
pub fn default_name(path: &Path) -> String {
    let comps: Vec<String> = path
        .components()
        .filter_map(|c| match c {
            Component::Normal(s) => Some(s.to_string_lossy().into_owned()),
            _ => None,
        })
        .collect();
    let stem = |s: &str| s.strip_suffix(".toml").unwrap_or(s).to_string();
    if let Some(pos) = comps.iter().rposition(|c| c == "experiments") {
        if pos + 1 < comps.len() {
            let mut rest: Vec<String> = comps[pos + 1..].to_vec();
            if let Some(last) = rest.last_mut() {
                *last = stem(last);
            }
            return rest.join("/");
        }
    }
    comps
        .last()
        .map(|s| stem(s))
        .unwrap_or_else(|| "spec".into())
}

/// Where each dotted key of the merged table came from (for error messages).
#[derive(Default, Debug)]
struct Origins(BTreeMap<String, PathBuf>);

impl Origins {
    fn record(&mut self, prefix: &str, t: &toml::Table, file: &Path) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            self.0.insert(key.clone(), file.to_path_buf());
            if let toml::Value::Table(sub) = v {
                self.record(&key, sub, file);
            }
        }
    }
    /// The file that set `key` (or its nearest enclosing table), else `default`.
    fn file_of(&self, key: &str, default: &Path) -> PathBuf {
        let mut k = key.split('[').next().unwrap_or(key).to_string();
        loop {
            if let Some(f) = self.0.get(&k) {
                return f.clone();
            }
            match k.rfind('.') {
                Some(i) => k.truncate(i),
                None => return default.to_path_buf(),
            }
        }
    }
}

/// Line and column (1-based) of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rsplit('\n')
        .next()
        .map(|s| s.chars().count())
        .unwrap_or(0)
        + 1;
    (line, col)
}

/// Read `path` and its includes into one raw table.
fn load_raw(
    path: &Path,
    stack: &mut Vec<PathBuf>,
    origins: &mut Origins,
) -> Result<toml::Table, SpecError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| SpecError::file(path, format!("cannot read the spec: {e}")))?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| {
        let at = e.span().map(|s| {
            let (l, c) = line_col(&text, s.start);
            format!("line {l}, column {c}: ")
        });
        SpecError::file(
            path,
            format!(
                "{}invalid TOML: {}",
                at.unwrap_or_default(),
                e.message().trim().replace('\n', " ")
            ),
        )
    })?;
    let includes: Vec<String> = match table.remove("include") {
        None => Vec::new(),
        Some(toml::Value::String(s)) => vec![s],
        Some(toml::Value::Array(a)) => a
            .into_iter()
            .map(|v| match v {
                toml::Value::String(s) => Ok(s),
                other => Err(SpecError::key(
                    path,
                    "include",
                    format!("expected a file name, got {}", other.type_str()),
                )),
            })
            .collect::<Result<_, _>>()?,
        Some(other) => {
            return Err(SpecError::key(
                path,
                "include",
                format!(
                    "expected a file name (string) or a list of them, got {}",
                    other.type_str()
                ),
            ))
        }
    };
    let canon = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    if stack.contains(&canon) {
        return Err(SpecError::key(
            path,
            "include",
            "includes itself (an include cycle)",
        ));
    }
    stack.push(canon);
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut merged = toml::Table::new();
    for inc in includes {
        let inc_path = dir.join(&inc);
        if !inc_path.is_file() {
            stack.pop();
            return Err(SpecError::key(
                path,
                "include",
                format!("no such file `{}`", inc_path.display()),
            ));
        }
        let mut base = load_raw(&inc_path, stack, origins)?;
        base.remove("name");
        crate::core::toml_ext::merge(&mut merged, base);
    }
    stack.pop();
    origins.record("", &table, path);
    crate::core::toml_ext::merge(&mut merged, table);
    Ok(merged)
}

/// Deserialise and check one experiment point from its merged raw table.
fn resolve_point(
    table: &toml::Table,
    file: &Path,
    default_name: &str,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<ExperimentSpec, SpecError> {
    for k in table.keys() {
        if !TOP_KEYS.contains(&k.as_str()) {
            let reason = match did_you_mean(k, &TOP_KEYS) {
                Some(s) => format!("unknown key (did you mean `{s}`?)"),
                None => format!(
                    "unknown key (expected one of {})",
                    TOP_KEYS.map(|k| format!("`{k}`")).join(", ")
                ),
            };
            return Err(SpecError::key(&file_of(k), k.clone(), reason));
        }
    }
    let string = |key: &str, default: &str| -> Result<String, SpecError> {
        match table.get(key) {
            None => Ok(default.to_string()),
            Some(toml::Value::String(s)) => Ok(s.clone()),
            Some(other) => Err(SpecError::key(
                &file_of(key),
                key,
                format!("expected a string, got {}", other.type_str()),
            )),
        }
    };
    let name = string("name", default_name)?;
    if !valid_name(&name) {
        return Err(SpecError::key(
            &file_of("name"),
            "name",
            "must be a relative path of `/`-separated A–Z a–z 0–9 `-` `_` `.` segments (no `..`)",
        ));
    }
    let description = string("description", "")?;
    let profile = string("profile", "")?;
    let seed = match table.get("seed") {
        None => 1,
        Some(toml::Value::Integer(i)) if *i >= 0 => *i as u64,
        Some(toml::Value::Integer(_)) => {
            return Err(SpecError::key(&file_of("seed"), "seed", "must be ≥ 0"))
        }
        Some(other) => {
            return Err(SpecError::key(
                &file_of("seed"),
                "seed",
                format!("expected an integer, got {}", other.type_str()),
            ))
        }
    };
    let data: DataSpec = section(table, "data", file_of)?;
    if !table.contains_key("data") {
        return Err(SpecError::key(
            file,
            "data",
            "missing: give `[data] simulate = { preset = \"…\" }` or `[data] dataset = \"folder\"`",
        ));
    }
    data.validate().map_err(|e| param_err(e, "data", file_of))?;
    let kinds = ModelSpec::KINDS.map(|k| format!("`{k}`")).join(", ");
    let model_v = table.get("model").ok_or_else(|| {
        SpecError::key(
            file,
            "model",
            format!("missing: give `[model] kind = …` (one of {kinds})"),
        )
    })?;
    let model_t = model_v.as_table().ok_or_else(|| {
        SpecError::key(
            &file_of("model"),
            "model",
            format!("expected a table, got {}", model_v.type_str()),
        )
    })?;
    match model_t.get("kind") {
        None => {
            return Err(SpecError::key(
                &file_of("model"),
                "model.kind",
                format!("missing (one of {kinds})"),
            ))
        }
        Some(toml::Value::String(k)) if ModelSpec::KINDS.contains(&k.as_str()) => {}
        Some(toml::Value::String(k)) => {
            let reason = match did_you_mean(k, &ModelSpec::KINDS) {
                Some(s) => format!("unknown model kind `{k}` (did you mean `{s}`? kinds: {kinds})"),
                None => format!("unknown model kind `{k}` (kinds: {kinds})"),
            };
            return Err(SpecError::key(&file_of("model.kind"), "model.kind", reason));
        }
        Some(other) => {
            return Err(SpecError::key(
                &file_of("model.kind"),
                "model.kind",
                format!("expected a string, got {}", other.type_str()),
            ))
        }
    }
    let model: ModelSpec = {
        // Deserialise with the tag fixed, so that locating a bad key never blames `kind`.
        let kind = model_t
            .get("kind")
            .cloned()
            .unwrap_or(toml::Value::String(String::new()));
        let mut params = model_t.clone();
        params.remove("kind");
        let with_kind = |v: &toml::Value| -> toml::Value {
            let mut t = toml::Table::new();
            t.insert("kind".into(), kind.clone());
            if let toml::Value::Table(p) = v {
                for (k, x) in p {
                    t.insert(k.clone(), x.clone());
                }
            }
            toml::Value::Table(t)
        };
        let params_v = toml::Value::Table(params);
        match ModelSpec::deserialize(with_kind(&params_v)) {
            Ok(m) => m,
            Err(e) => {
                let msg = e.message().to_string();
                let check = |v: &toml::Value| {
                    ModelSpec::deserialize(with_kind(v))
                        .err()
                        .map(|e| e.message().to_string())
                };
                let key = join_key("model", &locate(&params_v, &check, &msg));
                return Err(SpecError::key(&file_of(&key), key, reword(&msg)));
            }
        }
    };
    model
        .validate()
        .map_err(|e| param_err(e, "model", file_of))?;
    let augment: AugmentSpec = section(table, "augment", file_of)?;
    augment
        .validate()
        .map_err(|e| param_err(e, "augment", file_of))?;
    let folds: FoldsSpec = section(table, "folds", file_of)?;
    folds
        .validate()
        .map_err(|e| param_err(e, "folds", file_of))?;
    let train: TrainSpec = section(table, "train", file_of)?;
    train
        .validate()
        .map_err(|e| param_err(e, "train", file_of))?;
    Ok(ExperimentSpec {
        name,
        description,
        profile,
        seed,
        data,
        model,
        augment,
        folds,
        train,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::test_util::{write, BASE};

    #[test]
    fn defaults_fill_in_and_name_comes_from_the_path() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), "experiments/quick/a.toml", BASE);
        let s = load(&p).unwrap();
        assert_eq!(s.name, "quick/a");
        assert_eq!(s.points.len(), 1);
        let e = &s.points[0].spec;
        assert_eq!(e.seed, 3);
        assert_eq!(e.train, TrainSpec::default());
        assert_eq!(e.folds.design_test, 4);
        assert_eq!(e.model.kind(), "mean_pose");
    }

    #[test]
    fn includes_merge_and_errors_name_the_file_that_set_the_key() {
        let d = tempfile::tempdir().unwrap();
        write(
            d.path(),
            "base.toml",
            &format!("name = \"base\"\n{BASE}[train]\nepochs = 5\nbatch = 7\n"),
        );
        let p = write(
            d.path(),
            "child.toml",
            "include = \"base.toml\"\n[train]\nepochs = 9\n",
        );
        let s = load(&p).unwrap();
        assert_eq!(s.name, "child", "a base's name is not inherited");
        assert_eq!(s.points[0].spec.train.epochs, 9);
        assert_eq!(s.points[0].spec.train.batch, 7);
        write(
            d.path(),
            "bad_base.toml",
            &format!("{BASE}[train]\nbatch = 0\n"),
        );
        let p = write(d.path(), "child2.toml", "include = \"bad_base.toml\"\n");
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("bad_base.toml") && e.contains("train.batch"),
            "{e}"
        );
        let p = write(d.path(), "cyc.toml", "include = \"cyc.toml\"\n");
        assert!(load(&p).unwrap_err().to_string().contains("cycle"));
    }

    #[test]
    fn includes_stack_in_order_and_sweeps_apply_to_the_merged_spec() {
        let d = tempfile::tempdir().unwrap();
        write(
            d.path(),
            "a.toml",
            &format!("{BASE}[train]\nepochs = 5\nbatch = 7\n"),
        );
        write(d.path(), "b.toml", "[train]\nbatch = 9\nlr = 0.5\n");
        let p = write(d.path(), "sub/c.toml", "include = [\"../a.toml\", \"../b.toml\"]\ndescription = \"ablation\"\n[sweep]\n\"train.epochs\" = [1, 2]\n");
        let s = load(&p).unwrap();
        assert_eq!(s.name, "c");
        assert_eq!(s.points.len(), 2);
        let t = &s.points[1].spec.train;
        assert_eq!((t.epochs, t.batch, t.lr), (2, 9, 0.5));
        assert_eq!(s.points[0].spec.seed, 3);
        assert_eq!(s.points[0].spec.description, "ablation");
        // The identity drops the cosmetic keys and the data location only.
        let id = s.points[0].spec.identity_json();
        assert!(
            id.get("description").is_none() && id.get("name").is_none() && id.get("seed").is_some()
        );
        assert!(id["data"].get("simulate").is_none() && id["data"].get("train_stride").is_some());
    }

    #[test]
    fn bad_toml_is_one_line_with_a_position() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), "x.toml", "seed = \n");
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("line 1") && !e.contains('\n'), "{e}");
    }

    #[test]
    fn model_parameters_sweep_and_are_checked() {
        let d = tempfile::tempdir().unwrap();
        let knn = "[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"knn\"\n";
        let p = write(
            d.path(),
            "k.toml",
            &format!("{knn}[sweep]\n\"model.k\" = [1, 5, 10]\n"),
        );
        let s = load(&p).unwrap();
        assert_eq!(s.points.len(), 3);
        assert_eq!(
            s.points
                .iter()
                .map(|p| p.label.as_str())
                .collect::<Vec<_>>(),
            ["model.k=1", "model.k=5", "model.k=10"]
        );
        let p = write(d.path(), "k2.toml", &format!("{knn}k = 0\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("k2.toml") && e.contains("key `model.k`"), "{e}");
        let p = write(d.path(), "k3.toml", &format!("{knn}kk = 3\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `model.kk`") && e.contains("did you mean `k`"),
            "{e}"
        );
        let p = write(d.path(), "k4.toml", &format!("{knn}k = \"five\"\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `model.k`: expected a non-negative integer, got string \"five\""),
            "{e}"
        );
    }
}
