//! The typed sections of a spec and their checks: `[data]`, `[folds]` (with `[model]`,
//! `[augment]` and `[train]` owned by the layers that use them), the resolved
//! [`ExperimentSpec`] of one point, and what of it decides a unit's hash.
//!
//! Every section fills in its defaults and has a `validate()` that returns
//! a [`ParamError`] keyed relative to the section; [`super::load()`] makes the key dotted and
//! names the file.

use super::diagnostics::reword;
use crate::core::ParamError;
use crate::features::augment::AugmentSpec;
use crate::models::train_spec::TrainSpec;
use crate::models::ModelSpec;
use crate::sim::{SimError, SimParams};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// `[data]`: a simulated study or a dataset folder (exactly one), and the frame strides.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataSpec {
    /// `sim::SimParams::from_table` input: `preset` plus overrides.
    pub simulate: Option<toml::Table>,
    /// A dataset folder (docs/data-format.md), relative to the working directory.
    pub dataset: Option<PathBuf>,
    /// Keep every n-th main-set frame of each training participant.
    pub train_stride: usize,
    /// Keep every n-th main-set frame of the test participant (uncertainty subsets kept whole).
    pub test_stride: usize,
}

impl Default for DataSpec {
    fn default() -> Self {
        Self {
            simulate: None,
            dataset: None,
            train_stride: 1,
            test_stride: 1,
        }
    }
}

impl DataSpec {
    /// Check every value, the simulated study's parameters included ([`Self::simulate_params`]).
    pub fn validate(&self) -> Result<(), ParamError> {
        self.validate_fields()?;
        self.simulate_params()?;
        Ok(())
    }

    /// [`Self::validate`] without resolving `simulate` (which [`super::load()`] does once per
    /// distinct table).
    pub(super) fn validate_fields(&self) -> Result<(), ParamError> {
        match (&self.simulate, &self.dataset) {
            (Some(_), Some(_)) => {
                return Err(ParamError::new(
                    "",
                    "give exactly one of `simulate` and `dataset`, not both",
                ))
            }
            (None, None) => {
                return Err(ParamError::new(
                    "",
                    "give one of `simulate = { preset = \"…\" }` and `dataset = \"folder\"`",
                ))
            }
            _ => {}
        }
        for (key, v) in [
            ("train_stride", self.train_stride),
            ("test_stride", self.test_stride),
        ] {
            if v == 0 {
                return Err(ParamError::new(key, "must be ≥ 1"));
            }
            if v > MAX_FRAME_STRIDE {
                return Err(ParamError::new(
                    key,
                    format!(
                        "{v} is more than allowed (at most {MAX_FRAME_STRIDE}, `MAX_FRAME_STRIDE`)"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The simulator's parameters of `simulate = {…}` (None for a dataset folder), resolved and
    /// checked against every bound of `sim::params`, so that a bad simulated study fails at
    /// load time; the error's key is under `simulate`.
    pub fn simulate_params(&self) -> Result<Option<SimParams>, ParamError> {
        let Some(t) = &self.simulate else {
            return Ok(None);
        };
        SimParams::from_table(t).map(Some).map_err(|e| match e {
            SimError::Param { key, msg } if key.is_empty() => {
                ParamError::new("simulate", reword(&msg))
            }
            SimError::Param { key, msg } => {
                ParamError::new(format!("simulate.{key}"), reword(&msg))
            }
            other => ParamError::new("simulate", other.to_string()),
        })
    }
}

/// Upper bound on `data.train_stride` and `data.test_stride` (keep every n-th frame). A stride
/// past a participant's frame count keeps one frame; 10⁶ is five times the most frames the
/// simulator makes per participant, so no real stride is refused.
pub const MAX_FRAME_STRIDE: usize = 1_000_000;

/// Upper bound on `train.epochs` (the paper trains for 300). 10⁵ epochs is generous; a typo of
/// 10¹² epochs fails here, at load time, instead of running for ever.
pub const MAX_TRAIN_EPOCHS: usize = 100_000;

/// Upper bound on `train.batch` (images per training batch; the paper's 128). One batch of the
/// 3×128×54 f32 network input is 83 kB per image, so 8192 images are 680 MB of input before the
/// activations: larger batches would abort on allocation rather than train.
pub const MAX_TRAIN_BATCH: usize = 8192;

/// The size bounds of `[train]` (owned by the spec: `TrainSpec::validate` checks the rest),
/// keyed relative to `[train]`.
pub fn check_train_bounds(t: &TrainSpec) -> Result<(), ParamError> {
    if t.epochs > MAX_TRAIN_EPOCHS {
        return Err(ParamError::new(
            "epochs",
            format!(
                "{} is more than allowed (at most {MAX_TRAIN_EPOCHS}, `MAX_TRAIN_EPOCHS`)",
                t.epochs
            ),
        ));
    }
    if t.batch > MAX_TRAIN_BATCH {
        return Err(ParamError::new(
            "batch",
            format!(
                "{} is more than allowed (at most {MAX_TRAIN_BATCH}, `MAX_TRAIN_BATCH`)",
                t.batch
            ),
        ));
    }
    Ok(())
}

/// Check the resolved spec stored in a unit record (`results::UnitRecord::spec`, JSON) against
/// the same bounds as a spec file's: each of `[data]`, `[model]`, `[augment]`, `[folds]` and
/// `[train]` that is there is read with the spec's schema and checked by its own `validate()`
/// (with [`check_train_bounds`]), so that a record cannot carry a value no spec may set. A
/// section left out is not checked (records written by hand for a report often hold only
/// `model.kind`). The key is dotted from the spec's top level.
pub fn check_stored(spec: &serde_json::Value) -> Result<(), ParamError> {
    fn section<T: serde::de::DeserializeOwned>(
        o: &serde_json::Map<String, serde_json::Value>,
        key: &str,
    ) -> Result<Option<T>, ParamError> {
        match o.get(key) {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(v) => T::deserialize(without_nulls(v.clone()))
                .map(Some)
                .map_err(|e| ParamError::new(key, reword(&e.to_string()))),
        }
    }
    // A `None` is stored as `null`; TOML has none, so a spec leaves the key out instead.
    fn without_nulls(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(o) => o
                .into_iter()
                .filter(|(_, x)| !x.is_null())
                .map(|(k, x)| (k, without_nulls(x)))
                .collect(),
            serde_json::Value::Array(a) => a.into_iter().map(without_nulls).collect(),
            other => other,
        }
    }
    let under = |sec: &'static str| {
        move |e: ParamError| {
            let key = if e.key.is_empty() {
                sec.to_string()
            } else {
                format!("{sec}.{}", e.key)
            };
            ParamError::new(key, e.reason)
        }
    };
    let Some(o) = spec.as_object() else {
        return Err(ParamError::new(
            "",
            "expected a table of the spec's sections",
        ));
    };
    if let Some(d) = section::<DataSpec>(o, "data")? {
        d.validate_fields().map_err(under("data"))?;
    }
    if let Some(m) = section::<ModelSpec>(o, "model")? {
        m.validate().map_err(under("model"))?;
    }
    if let Some(a) = section::<AugmentSpec>(o, "augment")? {
        a.validate().map_err(under("augment"))?;
    }
    if let Some(f) = section::<FoldsSpec>(o, "folds")? {
        f.validate().map_err(under("folds"))?;
    }
    if let Some(t) = section::<TrainSpec>(o, "train")? {
        t.validate()
            .and_then(|()| check_train_bounds(&t))
            .map_err(under("train"))?;
    }
    Ok(())
}

/// Upper bound on the length of one image's HOG feature vector, checked at load time for a
/// simulated study (whose mat is known then; a dataset folder's mat is not read at load time).
/// The paper's setting gives 3328; the baselines hold frames × features in f64, so 2·10⁵
/// features (60 times the paper's) are 1.6 MB per frame, 6.4 GB for a 4000-frame fold: room for
/// any ablation, while `orientations = 10¹¹` fails here instead of aborting on allocation.
pub const MAX_HOG_FEATURES: usize = 200_000;

/// How the folds are formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FoldScheme {
    /// Leave one cross-validation participant out (paper §IV; docs/original-code.md §7.1).
    #[default]
    Loso,
    /// An explicit list of folds.
    List,
    /// Train on the design participants except `design_test`, test on it.
    Design,
    /// One fold: train on the dataset's participants whose ids lie in `split.train`, test on
    /// those in `split.test` (inclusive id ranges; set by a protocol, docs/slp.md).
    Split,
}

/// The id ranges of `scheme = "split"` (inclusive; participants the dataset lacks are skipped).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitDef {
    pub id: String,
    pub train: [u32; 2],
    pub test: [u32; 2],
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
    /// split: the id ranges (absent from the stored spec otherwise, so that older specs keep
    /// their hashes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub split: Option<SplitDef>,
}

impl Default for FoldsSpec {
    fn default() -> Self {
        Self {
            scheme: FoldScheme::Loso,
            holdout: None,
            folds: Vec::new(),
            design_test: 4,
            split: None,
        }
    }
}

/// A fold id must be usable in a file name.
pub fn valid_fold_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 64
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
        && !id.starts_with('.')
}

impl FoldsSpec {
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.scheme != FoldScheme::Loso && self.holdout.is_some() {
            return Err(ParamError::new(
                "holdout",
                "only applies to scheme = \"loso\"",
            ));
        }
        if self.scheme != FoldScheme::List && !self.folds.is_empty() {
            return Err(ParamError::new(
                "folds",
                "only applies to scheme = \"list\"",
            ));
        }
        match (&self.split, self.scheme == FoldScheme::Split) {
            (Some(_), false) => {
                return Err(ParamError::new(
                    "split",
                    "only applies to scheme = \"split\"",
                ))
            }
            (None, true) => {
                return Err(ParamError::new(
                    "split",
                    "scheme = \"split\" needs split = { id = \"a\", train = [1, 80], test = [81, 102] }",
                ))
            }
            (Some(s), true) => {
                if !valid_fold_id(&s.id) {
                    return Err(ParamError::new(
                        "split.id",
                        "must be 1–64 characters of A–Z, a–z, 0–9, `-`, `_`, `.`",
                    ));
                }
                for (k, r) in [("train", s.train), ("test", s.test)] {
                    if r[0] > r[1] {
                        return Err(ParamError::new(
                            format!("split.{k}"),
                            format!("[{}, {}] is not a range (first > last)", r[0], r[1]),
                        ));
                    }
                }
                if s.train[0] <= s.test[1] && s.test[0] <= s.train[1] {
                    return Err(ParamError::new(
                        "split.test",
                        "overlaps split.train: a participant would be in both",
                    ));
                }
            }
            (None, false) => {}
        }
        if let Some(h) = &self.holdout {
            if h.is_empty() {
                return Err(ParamError::new(
                    "holdout",
                    "must name at least one participant (or be left out: every cv participant)",
                ));
            }
            let mut seen = std::collections::BTreeSet::new();
            for id in h {
                if !seen.insert(id) {
                    return Err(ParamError::new(
                        "holdout",
                        format!("participant {id} listed twice"),
                    ));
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
                    return Err(ParamError::new(
                        format!("folds[{i}].id"),
                        "must be 1–64 characters of A–Z, a–z, 0–9, `-`, `_`, `.`",
                    ));
                }
                if !ids.insert(f.id.clone()) {
                    return Err(ParamError::new(
                        format!("folds[{i}].id"),
                        format!("fold id `{}` used twice", f.id),
                    ));
                }
                if f.train.is_empty() {
                    return Err(ParamError::new(
                        format!("folds[{i}].train"),
                        "must name at least one participant",
                    ));
                }
                if f.test.is_empty() {
                    return Err(ParamError::new(
                        format!("folds[{i}].test"),
                        "must name at least one participant",
                    ));
                }
                if let Some(p) = f.test.iter().find(|p| f.train.contains(p)) {
                    return Err(ParamError::new(
                        format!("folds[{i}].test"),
                        format!("participant {p} is in both train and test"),
                    ));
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
    /// The evaluation protocol (`protocol = "…"`), absent for the simulated and the paper's
    /// studies (and from their stored specs, so that their hashes do not change).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub protocol: Option<super::protocol::Protocol>,
}

impl ExperimentSpec {
    /// The resolved spec as JSON (what the unit record stores).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }
    /// What decides the result, for the unit hash (docs/cache.md): the resolved spec without the cosmetic keys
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
pub const TOP_KEYS: [&str; 12] = [
    "name",
    "description",
    "profile",
    "seed",
    "include",
    "data",
    "model",
    "augment",
    "folds",
    "train",
    "sweep",
    "protocol",
];

/// Is `name` a safe relative results path (segments of A–Z a–z 0–9 `-` `_` `.`, no `..`)?
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.split('/').all(|seg| {
            !seg.is_empty()
                && !seg.starts_with('.')
                && seg
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
        })
}

#[cfg(test)]
mod tests {
    use crate::spec::load;
    use crate::spec::test_util::{write, BASE};

    #[test]
    fn data_and_structure_errors() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), "a.toml", "[data]\nsimulate = { preset = \"tiny\" }\ndataset = \"x\"\n[model]\nkind = \"mean_pose\"\n");
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("key `data`") && e.contains("not both"), "{e}");
        let p = write(d.path(), "b.toml", "[model]\nkind = \"mean_pose\"\n");
        assert!(load(&p).unwrap_err().to_string().contains("key `data`"));
        let p = write(
            d.path(),
            "c.toml",
            "[data]\nsimulate = { preset = \"tiny\" }\n",
        );
        assert!(load(&p).unwrap_err().to_string().contains("key `model`"));
        let p = write(d.path(), "e.toml", &format!("name = \"../up\"\n{BASE}"));
        assert!(load(&p).unwrap_err().to_string().contains("key `name`"));
        let p = write(
            d.path(),
            "f.toml",
            &format!("{BASE}[sweep]\n\"train.epochs\" = 3\n"),
        );
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("sweep") && e.contains("list"), "{e}");
        let p = write(d.path(), "g.toml", &format!("{BASE}[folds]\nscheme = \"list\"\nfolds = [{{ id = \"a\", train = [1, 2], test = [2] }}]\n"));
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("key `folds.folds[0].test`") && e.contains("both"),
            "{e}"
        );
        let p = write(
            d.path(),
            "h.toml",
            &format!("{BASE}[folds]\nholdout = [9, 9]\n"),
        );
        assert!(load(&p)
            .unwrap_err()
            .to_string()
            .contains("key `folds.holdout`"));
        let p = write(d.path(), "i.toml", "include = \"nope.toml\"\n");
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("i.toml") && e.contains("key `include`") && e.contains("nope.toml"),
            "{e}"
        );
        let e = load(&d.path().join("missing.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("missing.toml") && e.contains("cannot read"),
            "{e}"
        );
    }
}
