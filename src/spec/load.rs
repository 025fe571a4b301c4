//! Reading a spec file: the raw TOML, its `include`s merged under it (this file's keys win,
//! tables merge recursively, a base's `name` is never inherited) with a record of which file set
//! each key, the `[sweep]` expanded, and every point resolved into the typed
//! [`ExperimentSpec`] and checked before any work starts.

use super::diagnostics::{join_key, locate, param_err, reword, section};
use super::protocol::Protocol;
use super::schema::{
    check_train_bounds, valid_name, DataSpec, ExperimentSpec, FoldsSpec, SpecFile, SpecPoint,
    MAX_HOG_FEATURES, TOP_KEYS,
};
use super::sweep::{check_distinct, point, point_count, sweep_axes};
use super::SpecError;
use crate::core::{did_you_mean, ParamError};
use crate::features::augment::AugmentSpec;
use crate::models::train_spec::TrainSpec;
use crate::models::ModelSpec;
use crate::sim::SimParams;
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Component, Path, PathBuf};

/// Load, merge, expand and check a spec file: every point resolved, every value validated.
pub fn load(path: &Path) -> Result<SpecFile, SpecError> {
    let (mut table, origins) = load_raw(path, &mut Reader::default())?;
    let file_of = |key: &str| origins.file_of(key, path);
    let default_name = default_name(path);
    let axes = match table.remove("sweep") {
        Some(s) => sweep_axes(&s, &file_of)?,
        None => Vec::new(),
    };
    let n_points = point_count(&axes, &file_of)?;
    let mut points = Vec::with_capacity(n_points);
    let mut sims = SimCache::new();
    for i in 0..n_points {
        let (label, t) = point(&table, &axes, i, &file_of)?;
        let spec =
            resolve_point(&t, path, &default_name, &file_of, &mut sims).map_err(|e| match e {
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

/// The spec file at `path` with its includes merged and nothing resolved: the raw table that
/// [`load`] expands (for writing a spec derived from it, e.g. `bedpose evaluate`'s).
pub fn merged_table(path: &Path) -> Result<toml::Table, SpecError> {
    load_raw(path, &mut Reader::default()).map(|(t, _)| t)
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

/// Upper bound on how deep includes nest below the spec given to [`load()`] (a base that
/// includes a base …). Real specs use one to three levels; 16 is generous, and with it a
/// malicious chain fails fast at the level it passes the bound.
pub const MAX_INCLUDE_DEPTH: usize = 16;

/// Upper bound on the distinct files one [`load()`] reads (the spec and every file it includes,
/// directly or not; each is read once however often it is included).
pub const MAX_INCLUDED_FILES: usize = 256;

/// Upper bound on the size of one spec file in bytes. Specs are a few hundred bytes and a
/// 10,000-point sweep is under 100 kB; 4 MiB leaves room for generated specs while a spec
/// pointed at a huge (or endless) file fails instead of being read into memory.
pub const MAX_SPEC_BYTES: u64 = 4 << 20;

/// Where each dotted key of the merged table came from (for error messages).
#[derive(Default, Debug, Clone)]
struct Origins(BTreeMap<String, PathBuf>);

impl Origins {
    /// Lay `later` over these origins: its keys were set after ours.
    fn overlay(&mut self, later: &Origins) {
        for (k, f) in &later.0 {
            self.0.insert(k.clone(), f.clone());
        }
    }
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

/// The state of one [`load()`]'s reading: the include stack (for cycles and depth) and every
/// file read so far, by canonical path, with its merged table and the origins of its keys, so
/// that a file included many times (a diamond, or a chain that includes each level twice) is
/// read and merged once.
#[derive(Default)]
struct Reader {
    stack: Vec<PathBuf>,
    memo: HashMap<PathBuf, (toml::Table, Origins)>,
    /// How many files were read from disk (for the tests).
    #[cfg(test)]
    reads: usize,
}

/// Read a spec file's text, refusing files over [`MAX_SPEC_BYTES`] without reading them whole.
fn read_spec_text(path: &Path) -> Result<String, SpecError> {
    use std::io::Read;
    let cannot = |e: std::io::Error| SpecError::file(path, format!("cannot read the spec: {e}"));
    let f = crate::core::fs::open_regular(path).map_err(cannot)?;
    let mut bytes = Vec::new();
    f.take(MAX_SPEC_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(cannot)?;
    if bytes.len() as u64 > MAX_SPEC_BYTES {
        return Err(SpecError::file(
            path,
            format!(
                "the spec is larger than {MAX_SPEC_BYTES} bytes (`MAX_SPEC_BYTES`): not a spec"
            ),
        ));
    }
    String::from_utf8(bytes).map_err(|e| {
        SpecError::file(
            path,
            format!(
                "cannot read the spec: not UTF-8 (byte {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// Read `path` and its includes into one raw table, with the file that set each key.
fn load_raw(path: &Path, r: &mut Reader) -> Result<(toml::Table, Origins), SpecError> {
    let canon = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    if r.stack.contains(&canon) {
        return Err(SpecError::key(
            path,
            "include",
            "includes itself (an include cycle)",
        ));
    }
    if let Some(done) = r.memo.get(&canon) {
        return Ok(done.clone());
    }
    if r.memo.len() >= MAX_INCLUDED_FILES {
        return Err(SpecError::file(
            path,
            format!(
                "the spec and its includes are more than {MAX_INCLUDED_FILES} files \
                 (`MAX_INCLUDED_FILES`)"
            ),
        ));
    }
    let text = read_spec_text(path)?;
    #[cfg(test)]
    {
        r.reads += 1;
    }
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
    if !includes.is_empty() && r.stack.len() >= MAX_INCLUDE_DEPTH {
        return Err(SpecError::key(
            path,
            "include",
            format!(
                "includes nest more than {MAX_INCLUDE_DEPTH} levels deep \
                 (`MAX_INCLUDE_DEPTH`; this file is at level {})",
                r.stack.len()
            ),
        ));
    }
    r.stack.push(canon.clone());
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut merged = toml::Table::new();
    let mut origins = Origins::default();
    for inc in includes {
        let inc_path = dir.join(&inc);
        if !inc_path.is_file() {
            r.stack.pop();
            return Err(SpecError::key(
                path,
                "include",
                if inc_path.exists() {
                    format!(
                        "`{}` is not a regular file (a folder, FIFO or device)",
                        inc_path.display()
                    )
                } else {
                    format!("no such file `{}`", inc_path.display())
                },
            ));
        }
        let (mut base, base_origins) = match load_raw(&inc_path, r) {
            Ok(x) => x,
            Err(e) => {
                r.stack.pop();
                return Err(e);
            }
        };
        base.remove("name");
        crate::core::toml_ext::merge(&mut merged, base);
        origins.overlay(&base_origins);
    }
    r.stack.pop();
    origins.record("", &table, path);
    crate::core::toml_ext::merge(&mut merged, table);
    r.memo.insert(canon, (merged.clone(), origins.clone()));
    Ok((merged, origins))
}

/// The simulated studies already resolved by one [`load()`], by their `simulate` table (as
/// JSON): the points of a sweep mostly share one, and resolving it is most of a point's cost.
type SimCache = HashMap<String, Result<Option<SimParams>, ParamError>>;

/// `data.simulate_params()`, once per distinct table.
fn simulate_params(data: &DataSpec, sims: &mut SimCache) -> Result<Option<SimParams>, ParamError> {
    let Some(t) = &data.simulate else {
        return Ok(None);
    };
    let key = serde_json::to_string(t).unwrap_or_default();
    sims.entry(key)
        .or_insert_with(|| data.simulate_params())
        .clone()
}

/// Deserialise and check one experiment point from its merged raw table.
fn resolve_point(
    table: &toml::Table,
    file: &Path,
    default_name: &str,
    file_of: &dyn Fn(&str) -> PathBuf,
    sims: &mut SimCache,
) -> Result<ExperimentSpec, SpecError> {
    check_top_keys(table, file_of)?;
    let (name, description, profile, seed) = resolve_header(table, default_name, file_of)?;
    let data: DataSpec = section(table, "data", file_of)?;
    if !table.contains_key("data") {
        return Err(SpecError::key(
            file,
            "data",
            "missing: give `[data] simulate = { preset = \"…\" }` or `[data] dataset = \"folder\"`",
        ));
    }
    let sim = data
        .validate_fields()
        .and_then(|()| simulate_params(&data, sims))
        .map_err(|e| param_err(e, "data", file_of))?;
    let mut model = resolve_model(table, file, file_of)?;
    model
        .validate()
        .and_then(|()| model.resolve_files())
        .map_err(|e| param_err(e, "model", file_of))?;
    let augment: AugmentSpec = section(table, "augment", file_of)?;
    augment
        .validate()
        .map_err(|e| param_err(e, "augment", file_of))?;
    let protocol = resolve_protocol(table, file_of)?;
    let folds = resolve_folds(table, protocol.as_ref(), file_of)?;
    let train: TrainSpec = section(table, "train", file_of)?;
    train
        .validate()
        .and_then(|()| check_train_bounds(&train))
        .map_err(|e| param_err(e, "train", file_of))?;
    if let Some(sim) = &sim {
        check_hog_size(sim, &model).map_err(|e| param_err(e, "", file_of))?;
    }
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
        protocol,
    })
}

/// Every top-level key must be one the spec knows.
fn check_top_keys(table: &toml::Table, file_of: &dyn Fn(&str) -> PathBuf) -> Result<(), SpecError> {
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
    Ok(())
}

/// The point's `name` (checked), `description`, `profile` and `seed`.
fn resolve_header(
    table: &toml::Table,
    default_name: &str,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<(String, String, String, u64), SpecError> {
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
    Ok((name, description, profile, seed))
}

/// The `[model]` table: its `kind` checked first, then its parameters deserialised with the
/// key of a bad one located.
fn resolve_model(
    table: &toml::Table,
    file: &Path,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<ModelSpec, SpecError> {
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
    Ok(model)
}

/// The named `protocol` preset, if any.
fn resolve_protocol(
    table: &toml::Table,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<Option<Protocol>, SpecError> {
    let protocol = match table.get("protocol") {
        None => None,
        Some(toml::Value::String(n)) => match super::protocol::preset(n) {
            Some(p) => Some(p),
            None => {
                let names = super::protocol::names();
                let refs: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
                let list = refs
                    .iter()
                    .map(|k| format!("`{k}`"))
                    .collect::<Vec<_>>()
                    .join(", ");
                let reason = match did_you_mean(n, &refs) {
                    Some(s) => {
                        format!("unknown protocol `{n}` (did you mean `{s}`? protocols: {list})")
                    }
                    None => format!("unknown protocol `{n}` (protocols: {list})"),
                };
                return Err(SpecError::key(&file_of("protocol"), "protocol", reason));
            }
        },
        Some(other) => {
            return Err(SpecError::key(
                &file_of("protocol"),
                "protocol",
                format!("expected a string, got {}", other.type_str()),
            ))
        }
    };
    Ok(protocol)
}

/// The `[folds]`: fixed by the protocol if one is named (then `[folds]` may not be set).
fn resolve_folds(
    table: &toml::Table,
    protocol: Option<&Protocol>,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<FoldsSpec, SpecError> {
    if let (Some(p), true) = (protocol, table.contains_key("folds")) {
        return Err(SpecError::key(
            &file_of("folds"),
            "folds",
            format!(
                "set by protocol `{}`: remove `[folds]` (a protocol fixes its split)",
                p.name
            ),
        ));
    }
    let folds: FoldsSpec = match protocol {
        Some(p) => p.folds(),
        None => section(table, "folds", file_of)?,
    };
    folds
        .validate()
        .map_err(|e| param_err(e, "folds", file_of))?;
    Ok(folds)
}

/// The HOG baselines' feature vector on a simulated study's mat (known at load time): at most
/// [`MAX_HOG_FEATURES`] features and at least one whole block. The key is relative to the
/// spec's top level.
fn check_hog_size(sim: &SimParams, model: &ModelSpec) -> Result<(), ParamError> {
    let hog = match model {
        ModelSpec::Knn(p) => &p.hog,
        ModelSpec::Ridge(p) => &p.hog,
        ModelSpec::KernelRidge(p) => &p.hog,
        _ => return Ok(()),
    };
    // The baselines' HOG sees the pressure upsampled 2× (128×54 on the paper's mat).
    let (h, w) = (2 * sim.mat.rows, 2 * sim.mat.cols);
    let n = hog.n_features(h, w);
    if n == 0 {
        return Err(ParamError::new(
            "model.hog.cell",
            format!(
                "the {h}×{w} HOG image holds no whole block of {}×{} cells of {}×{} pixels",
                hog.block, hog.block, hog.cell, hog.cell
            ),
        ));
    }
    if n > MAX_HOG_FEATURES {
        return Err(ParamError::new(
            "model.hog",
            format!(
                "{n} HOG features per {h}×{w} image is more than allowed (at most \
                 {MAX_HOG_FEATURES}, `MAX_HOG_FEATURES`): a larger cell, fewer orientations or \
                 a smaller block"
            ),
        ));
    }
    Ok(())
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

    /// `dir/l0.toml` … `dir/l{levels}.toml`, each including the level below it twice (level 0
    /// is a valid spec); returns the top file.
    fn double_chain(dir: &Path, levels: usize) -> PathBuf {
        write(dir, "l0.toml", BASE);
        for l in 1..=levels {
            write(
                dir,
                &format!("l{l}.toml"),
                &format!("include = [\"l{0}.toml\", \"l{0}.toml\"]\n", l - 1),
            );
        }
        dir.join(format!("l{levels}.toml"))
    }

    #[test]
    fn each_file_is_read_once_per_load_and_depth_is_capped() {
        let d = tempfile::tempdir().unwrap();
        // At the depth bound: 2¹⁶ includes without memoisation, 17 reads with it.
        let top = double_chain(d.path(), MAX_INCLUDE_DEPTH);
        let mut r = Reader::default();
        let t0 = std::time::Instant::now();
        let (table, origins) = load_raw(&top, &mut r).unwrap();
        assert_eq!(r.reads, MAX_INCLUDE_DEPTH + 1);
        assert!(t0.elapsed().as_secs_f64() < 1.0, "{:?}", t0.elapsed());
        assert_eq!(table["seed"].as_integer(), Some(3));
        assert!(origins.file_of("seed", &top).ends_with("l0.toml"));
        let s = load(&top).unwrap();
        assert_eq!(s.points.len(), 1);
        // One level deeper (and 28 levels): refused at the level that passes the bound, fast.
        for levels in [MAX_INCLUDE_DEPTH + 1, 28] {
            let sub = d.path().join(format!("deep{levels}"));
            let top = double_chain(&sub, levels);
            let t0 = std::time::Instant::now();
            let e = load(&top).unwrap_err().to_string();
            assert!(t0.elapsed().as_secs_f64() < 1.0, "{:?}", t0.elapsed());
            assert!(
                e.contains("key `include`")
                    && e.contains(&format!("more than {MAX_INCLUDE_DEPTH} levels"))
                    && e.contains("MAX_INCLUDE_DEPTH"),
                "{e}"
            );
        }
        // A cycle through a memoised diamond is still a cycle.
        write(
            d.path(),
            "c1.toml",
            "include = [\"c2.toml\", \"c2.toml\"]\n",
        );
        write(d.path(), "c2.toml", "include = \"c1.toml\"\n");
        let e = load(&d.path().join("c1.toml")).unwrap_err().to_string();
        assert!(e.contains("key `include`") && e.contains("cycle"), "{e}");
    }

    #[test]
    fn a_diamond_keeps_the_merge_order_and_the_origins() {
        let d = tempfile::tempdir().unwrap();
        write(
            d.path(),
            "b.toml",
            &format!("{BASE}[train]\nepochs = 5\nbatch = 0\n"),
        );
        write(
            d.path(),
            "x.toml",
            "include = \"b.toml\"\n[train]\nepochs = 6\n",
        );
        write(d.path(), "y.toml", "include = \"b.toml\"\n");
        // y (and through it b again) is merged after x: b's epochs wins, as without the memo.
        let p = write(
            d.path(),
            "top.toml",
            "include = [\"x.toml\", \"y.toml\"]\n[train]\nbatch = 3\n",
        );
        let s = load(&p).unwrap();
        assert_eq!(
            (s.points[0].spec.train.epochs, s.points[0].spec.train.batch),
            (5, 3)
        );
        let p = write(
            d.path(),
            "top2.toml",
            "include = [\"x.toml\", \"y.toml\"]\n",
        );
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("b.toml") && e.contains("key `train.batch`"),
            "{e}"
        );
    }

    #[test]
    fn huge_files_are_refused_unread() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("huge.toml");
        let f = std::fs::File::create(&p).unwrap();
        f.set_len(MAX_SPEC_BYTES + 1).unwrap();
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("huge.toml") && e.contains("MAX_SPEC_BYTES"),
            "{e}"
        );
    }

    #[test]
    fn size_bounds_are_checked_at_load_time() {
        let d = tempfile::tempdir().unwrap();
        let sim = |extra: &str| {
            format!("[data]\nsimulate = {{ preset = \"tiny\", {extra} }}\n[model]\nkind = \"mean_pose\"\n")
        };
        let knn = |extra: &str| {
            format!(
                "[data]\nsimulate = {{ preset = \"tiny\" }}\n[model]\nkind = \"knn\"\n{extra}\n"
            )
        };
        let cases: Vec<(String, &str, &str)> = vec![
            (sim("mat = { rows = 100000000000 }"), "key `data.simulate.mat.rows`", "MAX_MAT_SIDE"),
            (
                sim("mat = { rows = 4294967296, cols = 4294967296 }"),
                "key `data.simulate.mat.rows`",
                "MAX_MAT_SIDE",
            ),
            (sim("mat = { rows = 4096, cols = 4096 }"), "key `data.simulate.mat.rows`", "MAX_MAT_TAXELS"),
            (sim("mat = { pad = 1000000000000 }"), "key `data.simulate.mat.pad`", "MAX_MAT_PAD"),
            (sim("mat = { rows = 1.5 }"), "key `data.simulate.mat.rows`", "got float"),
            (sim("participants = { n_cv = 1000000 }"), "key `data.simulate.participants.n_cv`", "MAX_PARTICIPANTS"),
            (sim("motion = { arm_sweep_frames = 1000000000 }"), "key `data.simulate.motion.arm_sweep_frames`", "MAX_FRAMES_PER_MOTION"),
            (sim("sensor = { subsamples = 100000 }"), "key `data.simulate.sensor.subsamples`", "MAX_SENSOR_SUBSAMPLES"),
            (knn("hog = { orientations = 100000000000 }"), "key `model.hog.orientations`", "MAX_HOG_ORIENTATIONS"),
            (knn("hog = { orientations = 180, block = 4, cell = 1 }"), "key `model.hog`", "MAX_HOG_FEATURES"),
            (knn("hog = { cell = 200 }"), "key `model.hog.cell`", "no whole block"),
            (knn("k = 1000000000000000000"), "key `model.k`", "MAX_KNN_K"),
            (format!("{BASE}[train]\nepochs = 1000000000000\n"), "key `train.epochs`", "MAX_TRAIN_EPOCHS"),
            (format!("{BASE}[train]\nbatch = 1000000000\n"), "key `train.batch`", "MAX_TRAIN_BATCH"),
            (format!("{BASE}[augment]\nshift_max_taxels = 2000000000\n"), "key `augment.shift_max_taxels`", "MAX_SHIFT_TAXELS"),
            (
                "[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"direct\"\nmc_passes = 1000000\n".into(),
                "key `model.mc_passes`",
                "MAX_MC_PASSES",
            ),
            (
                "[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"kinematic\"\npretrain = { epochs = 1000000000 }\n".into(),
                "key `model.pretrain.epochs`",
                "MAX_PRETRAIN_EPOCHS",
            ),
            (
                "[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"kinematic\"\npretrain = { stride = 1000000000000 }\n".into(),
                "key `model.pretrain.stride`",
                "MAX_PRETRAIN_STRIDE",
            ),
        ];
        for (i, (text, key, reason)) in cases.into_iter().enumerate() {
            let p = write(d.path(), &format!("c{i}.toml"), &text);
            let e = load(&p).unwrap_err().to_string();
            assert!(
                e.contains(&format!("c{i}.toml")) && e.contains(key) && e.contains(reason),
                "case {i}: {e}"
            );
        }
        let p = write(
            d.path(),
            "stride.toml",
            "[data]\nsimulate = { preset = \"tiny\" }\ntest_stride = 1000000000000\n[model]\nkind = \"mean_pose\"\n",
        );
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `data.test_stride`") && e.contains("MAX_FRAME_STRIDE"),
            "{e}"
        );
    }
}
