//! Experiment specs (design.md; issue 4): the TOML schema, defaults, validation, `include` of a
//! base spec and `[sweep]` expansion into one experiment point per combination.
//!
//! A spec file is read as raw TOML, its includes are merged under it (this file's keys win,
//! tables merge recursively, a base's `name` is never inherited), the `[sweep]` axes are expanded,
//! and every point is deserialised into the typed [`ExperimentSpec`] with all defaults filled in
//! and every value checked (each section's `validate()`), before any work starts. Every error
//! names the file, the dotted key and the reason, in one line:
//! `experiments/x.toml: key `model.kk`: unknown key (did you mean `k`?)`.
//!
//! Units: none of its own; the sections carry theirs in their key names.

use crate::features::augment::AugmentSpec;
use crate::models::{ModelSpec, ParamError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

/// burn backend for the ConvNets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// burn's pure-Rust CPU backend (default; no system library).
    #[default]
    Flex,
    /// NVIDIA GPUs (cargo feature `cuda`).
    Cuda,
    /// Vulkan/Metal/DX12 GPUs (cargo feature `wgpu`).
    Wgpu,
}

/// `[train]` of a spec (original-method.md §4.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSpec {
    pub epochs: usize,
    pub batch: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub backend: Backend,
    /// Reset Adam's moments before this epoch (the code's second Adam instance: 7); none by default.
    pub adam_reset_epoch: Option<usize>,
    /// Save a resumable checkpoint every this many epochs.
    pub checkpoint_every: usize,
}

impl Default for TrainSpec {
    fn default() -> Self {
        Self { epochs: 300, batch: 128, lr: 2e-5, weight_decay: 5e-4, backend: Backend::Flex, adam_reset_epoch: None, checkpoint_every: 1 }
    }
}

impl TrainSpec {
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.epochs == 0 {
            return Err(ParamError::new("epochs", "must be ≥ 1"));
        }
        if self.batch == 0 {
            return Err(ParamError::new("batch", "must be ≥ 1"));
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(ParamError::new("lr", "must be positive"));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(ParamError::new("weight_decay", "must be ≥ 0"));
        }
        if self.checkpoint_every == 0 {
            return Err(ParamError::new("checkpoint_every", "must be ≥ 1"));
        }
        Ok(())
    }
}

/// A bad spec: the file, the dotted key (empty for file-level problems) and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    #[error("{}: key `{key}`: {reason}", file.display())]
    Key { file: PathBuf, key: String, reason: String },
    #[error("{}: {reason}", file.display())]
    File { file: PathBuf, reason: String },
}

impl SpecError {
    pub fn key(file: &Path, key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Key { file: file.to_path_buf(), key: key.into(), reason: reason.into() }
    }
    pub fn file(file: &Path, reason: impl Into<String>) -> Self {
        Self::File { file: file.to_path_buf(), reason: reason.into() }
    }
}

/// `[data]`: a simulated study or a dataset folder (exactly one), and the frame strides.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataSpec {
    /// `sim::SimParams::from_table` input: `preset` plus overrides.
    pub simulate: Option<toml::Table>,
    /// A dataset folder, relative to the working directory.
    pub dataset: Option<PathBuf>,
    /// Keep every n-th main-set frame of each training participant.
    pub train_stride: usize,
    /// Keep every n-th main-set frame of the test participant (uncertainty subsets kept whole).
    pub test_stride: usize,
}

impl Default for DataSpec {
    fn default() -> Self {
        Self { simulate: None, dataset: None, train_stride: 1, test_stride: 1 }
    }
}

impl DataSpec {
    pub fn validate(&self) -> Result<(), ParamError> {
        match (&self.simulate, &self.dataset) {
            (Some(_), Some(_)) => return Err(ParamError::new("", "give exactly one of `simulate` and `dataset`, not both")),
            (None, None) => return Err(ParamError::new("", "give one of `simulate = { preset = \"…\" }` and `dataset = \"folder\"`")),
            _ => {}
        }
        if self.train_stride == 0 {
            return Err(ParamError::new("train_stride", "must be ≥ 1"));
        }
        if self.test_stride == 0 {
            return Err(ParamError::new("test_stride", "must be ≥ 1"));
        }
        Ok(())
    }
}

/// How the folds are formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FoldScheme {
    /// Leave one cross-validation participant out (original-method.md §7.1).
    #[default]
    Loso,
    /// An explicit list of folds.
    List,
    /// Train on the design participants except `design_test`, test on it.
    Design,
}

/// One explicit fold of `scheme = "list"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FoldDef {
    pub id: String,
    pub train: Vec<u32>,
    pub test: Vec<u32>,
}

/// `[folds]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FoldsSpec {
    pub scheme: FoldScheme,
    /// loso: the cv participants to hold out (None: every cv participant).
    pub holdout: Option<Vec<u32>>,
    /// list: the folds.
    pub folds: Vec<FoldDef>,
    /// design: the held-out design participant.
    pub design_test: u32,
}

impl Default for FoldsSpec {
    fn default() -> Self {
        Self { scheme: FoldScheme::Loso, holdout: None, folds: Vec::new(), design_test: 4 }
    }
}

/// A fold id must be usable in a file name.
pub fn valid_fold_id(id: &str) -> bool {
    !id.is_empty() && id.len() <= 64 && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.') && !id.starts_with('.')
}

impl FoldsSpec {
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.scheme != FoldScheme::Loso && self.holdout.is_some() {
            return Err(ParamError::new("holdout", "only applies to scheme = \"loso\""));
        }
        if self.scheme != FoldScheme::List && !self.folds.is_empty() {
            return Err(ParamError::new("folds", "only applies to scheme = \"list\""));
        }
        if let Some(h) = &self.holdout {
            if h.is_empty() {
                return Err(ParamError::new("holdout", "must name at least one participant (or be left out: every cv participant)"));
            }
            let mut seen = std::collections::BTreeSet::new();
            for id in h {
                if !seen.insert(id) {
                    return Err(ParamError::new("holdout", format!("participant {id} listed twice")));
                }
            }
        }
        if self.scheme == FoldScheme::List {
            if self.folds.is_empty() {
                return Err(ParamError::new("folds", "scheme = \"list\" needs at least one fold: folds = [{ id = \"a\", train = [9, 10], test = [11] }]"));
            }
            let mut ids = std::collections::BTreeSet::new();
            for (i, f) in self.folds.iter().enumerate() {
                if !valid_fold_id(&f.id) {
                    return Err(ParamError::new(format!("folds[{i}].id"), "must be 1–64 characters of A–Z, a–z, 0–9, `-`, `_`, `.`"));
                }
                if !ids.insert(f.id.clone()) {
                    return Err(ParamError::new(format!("folds[{i}].id"), format!("fold id `{}` used twice", f.id)));
                }
                if f.train.is_empty() {
                    return Err(ParamError::new(format!("folds[{i}].train"), "must name at least one participant"));
                }
                if f.test.is_empty() {
                    return Err(ParamError::new(format!("folds[{i}].test"), "must name at least one participant"));
                }
                if let Some(p) = f.test.iter().find(|p| f.train.contains(p)) {
                    return Err(ParamError::new(format!("folds[{i}].test"), format!("participant {p} is in both train and test")));
                }
            }
        }
        Ok(())
    }
}

/// One experiment point, resolved: every default filled in, every value checked.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExperimentSpec {
    /// Results go to `results/<name>/<unit-hash>/`.
    pub name: String,
    pub description: String,
    /// "paper" | "quick" | free text; shown on every table and figure made from it.
    pub profile: String,
    pub seed: u64,
    pub data: DataSpec,
    pub model: ModelSpec,
    pub augment: AugmentSpec,
    pub folds: FoldsSpec,
    pub train: TrainSpec,
}

impl ExperimentSpec {
    /// The resolved spec as JSON (what the unit record stores).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }
    /// What decides the result, for the unit hash: the resolved spec without the cosmetic keys
    /// (`name`, `description`, `profile`) and without the data's location (`data.simulate`,
    /// `data.dataset`), which enters the hash through the dataset's content hash instead.
    pub fn identity_json(&self) -> serde_json::Value {
        identity_of(self.to_json())
    }
}

/// [`ExperimentSpec::identity_json`] of a resolved spec already in JSON form (a unit record's).
pub fn identity_of(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("name");
        o.remove("description");
        o.remove("profile");
        if let Some(d) = o.get_mut("data").and_then(|d| d.as_object_mut()) {
            d.remove("simulate");
            d.remove("dataset");
        }
    }
    v
}

/// One point of a spec file's sweep (the only point, with an empty label, without a sweep).
#[derive(Clone, Debug, PartialEq)]
pub struct SpecPoint {
    /// e.g. "model.k=5,augment.noise=false"; "" without a sweep.
    pub label: String,
    pub spec: ExperimentSpec,
}

/// A loaded spec file.
#[derive(Clone, Debug, PartialEq)]
pub struct SpecFile {
    pub path: PathBuf,
    pub name: String,
    pub points: Vec<SpecPoint>,
}

/// Top-level keys of a spec.
pub const TOP_KEYS: [&str; 11] = ["name", "description", "profile", "seed", "include", "data", "model", "augment", "folds", "train", "sweep"];

/// Serialise a JSON value canonically: object keys sorted, no whitespace (independent of
/// serde_json's `preserve_order` feature), so equal values always give equal bytes.
pub fn canonical_json(v: &serde_json::Value) -> String {
    fn go(v: &serde_json::Value, out: &mut String) {
        match v {
            serde_json::Value::Object(m) => {
                let mut keys: Vec<&String> = m.keys().collect();
                keys.sort();
                out.push('{');
                for (i, k) in keys.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    out.push_str(&serde_json::Value::String((*k).clone()).to_string());
                    out.push(':');
                    go(&m[*k], out);
                }
                out.push('}');
            }
            serde_json::Value::Array(a) => {
                out.push('[');
                for (i, x) in a.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    go(x, out);
                }
                out.push(']');
            }
            other => out.push_str(&other.to_string()),
        }
    }
    let mut s = String::new();
    go(v, &mut s);
    s
}

/// The default experiment name of a spec file: its path under `experiments/` without `.toml`,
/// or its file stem when it does not lie under an `experiments` folder.
pub fn default_name(path: &Path) -> String {
    let comps: Vec<String> = path.components().filter_map(|c| match c {
        Component::Normal(s) => Some(s.to_string_lossy().into_owned()),
        _ => None,
    }).collect();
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
    comps.last().map(|s| stem(s)).unwrap_or_else(|| "spec".into())
}

/// Is `name` a safe relative results path (segments of A–Z a–z 0–9 `-` `_` `.`, no `..`)?
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.split('/').all(|seg| {
            !seg.is_empty() && !seg.starts_with('.') && seg.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
        })
}

/// Where each dotted key of the merged table came from (for error messages).
#[derive(Default, Debug)]
struct Origins(BTreeMap<String, PathBuf>);

impl Origins {
    fn record(&mut self, prefix: &str, t: &toml::Table, file: &Path) {
        for (k, v) in t {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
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
    let col = before.rsplit('\n').next().map(|s| s.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Read `path` and its includes into one raw table.
fn load_raw(path: &Path, stack: &mut Vec<PathBuf>, origins: &mut Origins) -> Result<toml::Table, SpecError> {
    let text = std::fs::read_to_string(path).map_err(|e| SpecError::file(path, format!("cannot read the spec: {e}")))?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| {
        let at = e.span().map(|s| {
            let (l, c) = line_col(&text, s.start);
            format!("line {l}, column {c}: ")
        });
        SpecError::file(path, format!("{}invalid TOML: {}", at.unwrap_or_default(), e.message().trim().replace('\n', " ")))
    })?;
    let includes: Vec<String> = match table.remove("include") {
        None => Vec::new(),
        Some(toml::Value::String(s)) => vec![s],
        Some(toml::Value::Array(a)) => a
            .into_iter()
            .map(|v| match v {
                toml::Value::String(s) => Ok(s),
                other => Err(SpecError::key(path, "include", format!("expected a file name, got {}", other.type_str()))),
            })
            .collect::<Result<_, _>>()?,
        Some(other) => return Err(SpecError::key(path, "include", format!("expected a file name (string) or a list of them, got {}", other.type_str()))),
    };
    let canon = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    if stack.contains(&canon) {
        return Err(SpecError::key(path, "include", "includes itself (an include cycle)"));
    }
    stack.push(canon);
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut merged = toml::Table::new();
    for inc in includes {
        let inc_path = dir.join(&inc);
        if !inc_path.is_file() {
            stack.pop();
            return Err(SpecError::key(path, "include", format!("no such file `{}`", inc_path.display())));
        }
        let mut base = load_raw(&inc_path, stack, origins)?;
        base.remove("name");
        merge(&mut merged, base);
    }
    stack.pop();
    origins.record("", &table, path);
    merge(&mut merged, table);
    Ok(merged)
}

fn join_key(prefix: &str, rest: &str) -> String {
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
fn locate(v: &toml::Value, check: &dyn Fn(&toml::Value) -> Option<String>, msg: &str) -> String {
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

/// The closest of `candidates` to `word`, if it is close enough to be a likely typo.
pub fn did_you_mean<'a>(word: &str, candidates: &[&'a str]) -> Option<&'a str> {
    candidates
        .iter()
        .map(|c| (strsim::jaro_winkler(word, c), *c))
        .filter(|(s, _)| *s >= 0.75)
        .max_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal))
        .map(|(_, c)| c)
}

/// Turn serde's messages into the spec's wording: "unknown field `kk`, expected one of `k`, …"
/// → "unknown key (did you mean `k`?)".
fn reword(msg: &str) -> String {
    let msg = msg.trim().replace('\n', " ");
    if let Some(rest) = msg.strip_prefix("unknown field ") {
        let names: Vec<&str> = rest.split('`').skip(1).step_by(2).collect();
        if let Some((unknown, expected)) = names.split_first() {
            let expected: Vec<&str> = expected.to_vec();
            return match did_you_mean(unknown, &expected) {
                Some(s) => format!("unknown key (did you mean `{s}`?)"),
                None if expected.is_empty() => "unknown key (this table takes no keys)".to_string(),
                None => format!("unknown key (expected one of {})", expected.iter().map(|e| format!("`{e}`")).collect::<Vec<_>>().join(", ")),
            };
        }
    }
    if let Some(rest) = msg.strip_prefix("unknown variant ") {
        let names: Vec<&str> = rest.split('`').skip(1).step_by(2).collect();
        if let Some((unknown, expected)) = names.split_first() {
            let list = expected.iter().map(|e| format!("`{e}`")).collect::<Vec<_>>().join(", ");
            return match did_you_mean(unknown, expected) {
                Some(s) => format!("unknown value `{unknown}` (did you mean `{s}`? expected one of {list})"),
                None => format!("unknown value `{unknown}` (expected one of {list})"),
            };
        }
    }
    // "invalid type: string \"2\", expected usize" → "expected a non-negative integer, got string \"2\"".
    for prefix in ["invalid type: ", "invalid value: "] {
        if let Some((got, expected)) = msg.strip_prefix(prefix).and_then(|rest| rest.rsplit_once(", expected ")) {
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
fn section<T: serde::de::DeserializeOwned + Default>(
    table: &toml::Table,
    name: &str,
    file_of: &dyn Fn(&str) -> PathBuf,
) -> Result<T, SpecError> {
    let Some(v) = table.get(name) else { return Ok(T::default()) };
    if !v.is_table() {
        return Err(SpecError::key(&file_of(name), name, format!("expected a table, got {}", v.type_str())));
    }
    from_value::<T>(v, name, file_of)
}

fn from_value<T: serde::de::DeserializeOwned>(v: &toml::Value, name: &str, file_of: &dyn Fn(&str) -> PathBuf) -> Result<T, SpecError> {
    let check = |v: &toml::Value| T::deserialize(v.clone()).err().map(|e| e.message().to_string());
    match T::deserialize(v.clone()) {
        Ok(t) => Ok(t),
        Err(e) => {
            let msg = e.message().to_string();
            let key = join_key(name, &locate(v, &check, &msg));
            Err(SpecError::key(&file_of(&key), key, reword(&msg)))
        }
    }
}

fn param_err(e: ParamError, section: &str, file_of: &dyn Fn(&str) -> PathBuf) -> SpecError {
    let key = join_key(section, &e.key);
    SpecError::key(&file_of(&key), key, e.reason)
}

/// Deserialise and check one experiment point from its merged raw table.
fn resolve_point(table: &toml::Table, file: &Path, default_name: &str, file_of: &dyn Fn(&str) -> PathBuf) -> Result<ExperimentSpec, SpecError> {
    for k in table.keys() {
        if !TOP_KEYS.contains(&k.as_str()) {
            let reason = match did_you_mean(k, &TOP_KEYS) {
                Some(s) => format!("unknown key (did you mean `{s}`?)"),
                None => format!("unknown key (expected one of {})", TOP_KEYS.map(|k| format!("`{k}`")).join(", ")),
            };
            return Err(SpecError::key(&file_of(k), k.clone(), reason));
        }
    }
    let string = |key: &str, default: &str| -> Result<String, SpecError> {
        match table.get(key) {
            None => Ok(default.to_string()),
            Some(toml::Value::String(s)) => Ok(s.clone()),
            Some(other) => Err(SpecError::key(&file_of(key), key, format!("expected a string, got {}", other.type_str()))),
        }
    };
    let name = string("name", default_name)?;
    if !valid_name(&name) {
        return Err(SpecError::key(&file_of("name"), "name", "must be a relative path of `/`-separated A–Z a–z 0–9 `-` `_` `.` segments (no `..`)"));
    }
    let description = string("description", "")?;
    let profile = string("profile", "")?;
    let seed = match table.get("seed") {
        None => 1,
        Some(toml::Value::Integer(i)) if *i >= 0 => *i as u64,
        Some(toml::Value::Integer(_)) => return Err(SpecError::key(&file_of("seed"), "seed", "must be ≥ 0")),
        Some(other) => return Err(SpecError::key(&file_of("seed"), "seed", format!("expected an integer, got {}", other.type_str()))),
    };
    let data: DataSpec = section(table, "data", file_of)?;
    if !table.contains_key("data") {
        return Err(SpecError::key(file, "data", "missing: give `[data] simulate = { preset = \"…\" }` or `[data] dataset = \"folder\"`"));
    }
    data.validate().map_err(|e| param_err(e, "data", file_of))?;
    let kinds = ModelSpec::KINDS.map(|k| format!("`{k}`")).join(", ");
    let model_v = table.get("model").ok_or_else(|| SpecError::key(file, "model", format!("missing: give `[model] kind = …` (one of {kinds})")))?;
    let model_t = model_v.as_table().ok_or_else(|| SpecError::key(&file_of("model"), "model", format!("expected a table, got {}", model_v.type_str())))?;
    match model_t.get("kind") {
        None => return Err(SpecError::key(&file_of("model"), "model.kind", format!("missing (one of {kinds})"))),
        Some(toml::Value::String(k)) if ModelSpec::KINDS.contains(&k.as_str()) => {}
        Some(toml::Value::String(k)) => {
            let reason = match did_you_mean(k, &ModelSpec::KINDS) {
                Some(s) => format!("unknown model kind `{k}` (did you mean `{s}`? kinds: {kinds})"),
                None => format!("unknown model kind `{k}` (kinds: {kinds})"),
            };
            return Err(SpecError::key(&file_of("model.kind"), "model.kind", reason));
        }
        Some(other) => return Err(SpecError::key(&file_of("model.kind"), "model.kind", format!("expected a string, got {}", other.type_str()))),
    }
    let model: ModelSpec = {
        // Deserialise with the tag fixed, so that locating a bad key never blames `kind`.
        let kind = model_t.get("kind").cloned().unwrap_or(toml::Value::String(String::new()));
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
                let check = |v: &toml::Value| ModelSpec::deserialize(with_kind(v)).err().map(|e| e.message().to_string());
                let key = join_key("model", &locate(&params_v, &check, &msg));
                return Err(SpecError::key(&file_of(&key), key, reword(&msg)));
            }
        }
    };
    model.validate().map_err(|e| param_err(e, "model", file_of))?;
    let augment: AugmentSpec = section(table, "augment", file_of)?;
    augment.validate().map_err(|e| param_err(e, "augment", file_of))?;
    let folds: FoldsSpec = section(table, "folds", file_of)?;
    folds.validate().map_err(|e| param_err(e, "folds", file_of))?;
    let train: TrainSpec = section(table, "train", file_of)?;
    train.validate().map_err(|e| param_err(e, "train", file_of))?;
    Ok(ExperimentSpec { name, description, profile, seed, data, model, augment, folds, train })
}

/// One `[sweep]` axis: the dotted key, its values and, from `[sweep.labels]`, optional short
/// labels for the values (used in point labels instead of the rendered value).
type Axis = (String, Vec<toml::Value>, Option<Vec<String>>);

/// Flatten `[sweep]` into axes sorted by key. `[sweep.labels]` maps an axis key to one short
/// label per value (e.g. `"data.simulate" = ["64x27", "128x54"]` for a table-valued axis).
fn sweep_axes(sweep: &toml::Value, file_of: &dyn Fn(&str) -> PathBuf) -> Result<Vec<Axis>, SpecError> {
    let mut sweep = sweep.clone();
    let labels = match sweep.as_table_mut().and_then(|t| t.remove("labels")) {
        None => toml::Table::new(),
        Some(toml::Value::Table(t)) => t,
        Some(other) => return Err(SpecError::key(&file_of("sweep"), "sweep.labels", format!("expected a table of `\"dotted.key\" = [\"label\", …]`, got {}", other.type_str()))),
    };
    let axes = sweep_values(&sweep, file_of)?;
    for k in labels.keys() {
        if !axes.iter().any(|a| &a.0 == k) {
            return Err(SpecError::key(&file_of("sweep"), format!("sweep.labels.\"{k}\""), "labels a key that is not swept"));
        }
    }
    axes.into_iter()
        .map(|(k, values)| {
            let lab = match labels.get(&k) {
                None => None,
                Some(toml::Value::Array(a)) if a.len() == values.len() && a.iter().all(|x| x.is_str()) => {
                    Some(a.iter().filter_map(|x| x.as_str().map(str::to_string)).collect())
                }
                Some(_) => {
                    return Err(SpecError::key(&file_of("sweep"), format!("sweep.labels.\"{k}\""), format!("expected a list of {} strings, one per value", values.len())))
                }
            };
            Ok((k, values, lab))
        })
        .collect()
}

fn sweep_values(sweep: &toml::Value, file_of: &dyn Fn(&str) -> PathBuf) -> Result<Vec<(String, Vec<toml::Value>)>, SpecError> {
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
        return Err(SpecError::key(&file_of("sweep"), "sweep", "expected a table of `\"dotted.key\" = [values…]`"));
    }
    let mut flat = Vec::new();
    walk("", sweep, &mut flat);
    let mut axes = Vec::new();
    for (k, v) in flat {
        let key = format!("sweep.\"{k}\"");
        let toml::Value::Array(values) = v else {
            return Err(SpecError::key(&file_of("sweep"), key, format!("expected a list of values, got {}", v.type_str())));
        };
        if values.is_empty() {
            return Err(SpecError::key(&file_of("sweep"), key, "needs at least one value"));
        }
        let top = k.split('.').next().unwrap_or("");
        if k == "sweep" || k.starts_with("sweep.") || top == "include" || top == "name" {
            return Err(SpecError::key(&file_of("sweep"), key, "this key cannot be swept"));
        }
        axes.push((k, values));
    }
    axes.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(axes)
}

fn set_dotted(t: &mut toml::Table, key: &str, v: toml::Value) -> Result<(), String> {
    let mut parts = key.split('.').peekable();
    let mut cur = t;
    while let Some(p) = parts.next() {
        if parts.peek().is_none() {
            cur.insert(p.to_string(), v);
            return Ok(());
        }
        let entry = cur.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = entry.as_table_mut().ok_or_else(|| format!("`{p}` is not a table"))?;
    }
    Ok(())
}

/// A compact rendering of a swept value for point labels.
fn render(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => serde_json::to_string(other).unwrap_or_else(|_| other.to_string()),
    }
}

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
    let n: usize = axes.iter().map(|a| a.1.len()).product();
    for mut i in 0..n {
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
            let shown = labels.as_ref().map(|l| l[choice[a]].clone()).unwrap_or_else(|| render(&v));
            label.push(format!("{key}={shown}"));
            set_dotted(&mut t, key, v).map_err(|r| SpecError::key(&file_of("sweep"), format!("sweep.\"{key}\""), r))?;
        }
        let label = label.join(",");
        let spec = resolve_point(&t, path, &default_name, &file_of).map_err(|e| match e {
            SpecError::Key { file, key, reason } if !label.is_empty() => SpecError::Key { file, key, reason: format!("{reason} (sweep point {label})") },
            other => other,
        })?;
        points.push(SpecPoint { label, spec });
    }
    // Two points that resolve to the same experiment are a mistake in the sweep.
    for i in 0..points.len() {
        for j in 0..i {
            if points[i].spec == points[j].spec {
                return Err(SpecError::key(&file_of("sweep"), "sweep", format!("points `{}` and `{}` resolve to the same experiment", points[j].label, points[i].label)));
            }
        }
    }
    let name = points.first().map(|p| p.spec.name.clone()).unwrap_or(default_name);
    Ok(SpecFile { path: path.to_path_buf(), name, points })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, text).unwrap();
        p
    }

    const BASE: &str = "seed = 3\n[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"mean_pose\"\n";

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
    fn unknown_keys_are_named_with_a_suggestion() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), "x.toml", &format!("{BASE}[train]\nepochz = 3\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `train.epochz`") && e.contains("did you mean `epochs`"), "{e}");
        let p = write(d.path(), "y.toml", &format!("sed = 1\n{BASE}"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `sed`") && e.contains("did you mean `seed`"), "{e}");
        let p = write(d.path(), "z.toml", &format!("{BASE}[folds]\nscheme = \"lsoo\"\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `folds.scheme`") && e.contains("did you mean `loso`"), "{e}");
    }

    #[test]
    fn serde_type_messages_are_reworded() {
        assert_eq!(reword("invalid type: string \"2\", expected usize"), "expected a non-negative integer, got string \"2\"");
        assert_eq!(reword("invalid value: integer `-1`, expected usize"), "expected a non-negative integer, got integer `-1`");
        assert_eq!(reword("invalid type: floating point `1.5`, expected u32"), "expected a non-negative integer, got the number `1.5`");
        assert_eq!(reword("invalid type: string \"x\", expected f64"), "expected a number, got string \"x\"");
        assert_eq!(reword("invalid type: sequence, expected a boolean"), "expected a boolean (true or false), got a list");
        assert_eq!(reword("invalid type: map, expected i64"), "expected an integer, got a table");
        assert_eq!(reword("invalid type: unit variant, expected string only"), "expected a string");
        assert_eq!(reword("missing field `kind`"), "missing field `kind`");
    }

    #[test]
    fn wrong_types_and_ranges_name_the_key() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), "x.toml", &format!("{BASE}[train]\nepochs = \"ten\"\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `train.epochs`: expected a non-negative integer, got string \"ten\""), "{e}");
        let p = write(d.path(), "y.toml", &format!("{BASE}[train]\nepochs = 0\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `train.epochs`") && e.contains("≥ 1"), "{e}");
        let p = write(d.path(), "w.toml", "[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"knnn\"\n");
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `model.kind`") && e.contains("did you mean `knn`") && e.contains("kernel_ridge"), "{e}");
        let p = write(d.path(), "v.toml", &format!("{BASE}[folds]\nscheme = \"list\"\nfolds = [{{ id = \"a\", train = [1], tset = [2] }}]\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `folds.folds[0].tset`") && e.contains("did you mean `test`"), "{e}");
    }

    #[test]
    fn includes_merge_and_errors_name_the_file_that_set_the_key() {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "base.toml", &format!("name = \"base\"\n{BASE}[train]\nepochs = 5\nbatch = 7\n"));
        let p = write(d.path(), "child.toml", "include = \"base.toml\"\n[train]\nepochs = 9\n");
        let s = load(&p).unwrap();
        assert_eq!(s.name, "child", "a base's name is not inherited");
        assert_eq!(s.points[0].spec.train.epochs, 9);
        assert_eq!(s.points[0].spec.train.batch, 7);
        write(d.path(), "bad_base.toml", &format!("{BASE}[train]\nbatch = 0\n"));
        let p = write(d.path(), "child2.toml", "include = \"bad_base.toml\"\n");
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("bad_base.toml") && e.contains("train.batch"), "{e}");
        let p = write(d.path(), "cyc.toml", "include = \"cyc.toml\"\n");
        assert!(load(&p).unwrap_err().to_string().contains("cycle"));
    }

    #[test]
    fn sweeps_expand_and_hash_inputs_differ() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), "s.toml", &format!("{BASE}[sweep]\n\"train.epochs\" = [1, 2, 3]\n\"augment.flip\" = [true, false]\n"));
        let s = load(&p).unwrap();
        assert_eq!(s.points.len(), 6);
        let ids: std::collections::BTreeSet<String> = s.points.iter().map(|p| canonical_json(&p.spec.identity_json())).collect();
        assert_eq!(ids.len(), 6);
        assert_eq!(s.points[0].label, "augment.flip=true,train.epochs=1");
        let p = write(d.path(), "t.toml", &format!("{BASE}[sweep]\n\"train.epochs\" = [1, 0]\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("train.epochs") && e.contains("sweep point train.epochs=0"), "{e}");
        let p = write(d.path(), "u.toml", &format!("{BASE}[sweep]\n\"train.epochs\" = [1, 1]\n"));
        assert!(load(&p).unwrap_err().to_string().contains("same experiment"));
    }

    #[test]
    fn canonical_json_ignores_key_order() {
        let a: serde_json::Value = serde_json::from_str(r#"{"b":1,"a":{"y":[1,2],"x":null}}"#).unwrap();
        let b: serde_json::Value = serde_json::from_str(r#"{"a":{"x":null,"y":[1,2]},"b":1}"#).unwrap();
        assert_eq!(canonical_json(&a), canonical_json(&b));
        assert_eq!(canonical_json(&a), r#"{"a":{"x":null,"y":[1,2]},"b":1}"#);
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
        let p = write(d.path(), "k.toml", &format!("{knn}[sweep]\n\"model.k\" = [1, 5, 10]\n"));
        let s = load(&p).unwrap();
        assert_eq!(s.points.len(), 3);
        assert_eq!(s.points.iter().map(|p| p.label.as_str()).collect::<Vec<_>>(), ["model.k=1", "model.k=5", "model.k=10"]);
        let p = write(d.path(), "k2.toml", &format!("{knn}k = 0\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("k2.toml") && e.contains("key `model.k`"), "{e}");
        let p = write(d.path(), "k3.toml", &format!("{knn}kk = 3\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `model.kk`") && e.contains("did you mean `k`"), "{e}");
        let p = write(d.path(), "k4.toml", &format!("{knn}k = \"five\"\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `model.k`: expected a non-negative integer, got string \"five\""), "{e}");
    }

    #[test]
    fn data_and_structure_errors() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), "a.toml", "[data]\nsimulate = { preset = \"tiny\" }\ndataset = \"x\"\n[model]\nkind = \"mean_pose\"\n");
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `data`") && e.contains("not both"), "{e}");
        let p = write(d.path(), "b.toml", "[model]\nkind = \"mean_pose\"\n");
        assert!(load(&p).unwrap_err().to_string().contains("key `data`"));
        let p = write(d.path(), "c.toml", "[data]\nsimulate = { preset = \"tiny\" }\n");
        assert!(load(&p).unwrap_err().to_string().contains("key `model`"));
        let p = write(d.path(), "e.toml", &format!("name = \"../up\"\n{BASE}"));
        assert!(load(&p).unwrap_err().to_string().contains("key `name`"));
        let p = write(d.path(), "f.toml", &format!("{BASE}[sweep]\n\"train.epochs\" = 3\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("sweep") && e.contains("list"), "{e}");
        let p = write(d.path(), "g.toml", &format!("{BASE}[folds]\nscheme = \"list\"\nfolds = [{{ id = \"a\", train = [1, 2], test = [2] }}]\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `folds.folds[0].test`") && e.contains("both"), "{e}");
        let p = write(d.path(), "h.toml", &format!("{BASE}[folds]\nholdout = [9, 9]\n"));
        assert!(load(&p).unwrap_err().to_string().contains("key `folds.holdout`"));
        let p = write(d.path(), "i.toml", "include = \"nope.toml\"\n");
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("i.toml") && e.contains("key `include`") && e.contains("nope.toml"), "{e}");
        let e = load(&d.path().join("missing.toml")).unwrap_err().to_string();
        assert!(e.contains("missing.toml") && e.contains("cannot read"), "{e}");
    }

    #[test]
    fn includes_stack_in_order_and_sweeps_apply_to_the_merged_spec() {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "a.toml", &format!("{BASE}[train]\nepochs = 5\nbatch = 7\n"));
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
        assert!(id.get("description").is_none() && id.get("name").is_none() && id.get("seed").is_some());
        assert!(id["data"].get("simulate").is_none() && id["data"].get("train_stride").is_some());
    }

    #[test]
    fn sweep_labels_name_table_valued_points() {
        let d = tempfile::tempdir().unwrap();
        let text = format!("{BASE}[sweep]\n\"train.epochs\" = [1, 2]\n\"data.simulate\" = [{{ preset = \"tiny\" }}, {{ preset = \"tiny\", seed = 5 }}]\n[sweep.labels]\n\"data.simulate\" = [\"a\", \"b\"]\n");
        let p = write(d.path(), "l.toml", &text);
        let s = load(&p).unwrap();
        assert_eq!(s.points.iter().map(|p| p.label.as_str()).collect::<Vec<_>>(), ["data.simulate=a,train.epochs=1", "data.simulate=a,train.epochs=2", "data.simulate=b,train.epochs=1", "data.simulate=b,train.epochs=2"]);
        let p = write(d.path(), "m.toml", &text.replace("[\"a\", \"b\"]", "[\"a\"]"));
        assert!(load(&p).unwrap_err().to_string().contains("sweep.labels"));
        let p = write(d.path(), "n.toml", &format!("{text}\"model.k\" = [\"x\"]\n"));
        assert!(load(&p).unwrap_err().to_string().contains("not swept"));
    }
}
