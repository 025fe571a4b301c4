//! Planning: spec files → sweep points × folds → units, each with a content hash and a
//! results folder `results/<spec-name>/<hash>/`; a unit is cached when that folder verifies
//! against its file manifest (`unit.json`, [`crate::results::manifest`]): it names the unit's
//! hash, lists `fold-<id>.json` and `fold-<id>.parquet`, and every file of the folder matches it
//! (size and sha256). Nothing runs and nothing is simulated: the dataset's
//! identity is the manifest's content hash for a folder and the `SimParams` hash for a simulated
//! study (whose participants are drawn from the parameters alone).
//!
//! The unit hash is sha256 (first 16 hex digits) of the canonical JSON of: the code version
//! ([`super::code_version`], not the git revision), the dataset hash, the resolved spec without
//! its cosmetic keys and fold scheme (`ExperimentSpec::identity_json`, which holds the seed), and
//! the concrete fold (id, train and test participants). Folds follow docs/original-code.md §7.1.

use super::RunnerError;
use crate::data::{Manifest, Role};
use crate::models::StageSpec;
use crate::results::{verify_folder, Unverified};
use crate::sim::SimParams;
use crate::spec::{canonical_json, ExperimentSpec, FoldScheme, SpecError};
use serde_json::json;
use std::path::{Path, PathBuf};

/// Hex digits of a unit or stage hash.
pub const HASH_LEN: usize = 16;

/// Where a unit's data comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum DataSource {
    /// Simulated on demand into `DataRef::dir` (once; reused when present).
    Simulated(Box<SimParams>),
    /// A dataset folder.
    Folder,
}

/// A unit's dataset: its folder, its identity hash and how it is made.
#[derive(Clone, Debug, PartialEq)]
pub struct DataRef {
    pub dir: PathBuf,
    /// `Manifest::content_hash` of a folder, `SimParams::hash` of a simulated study.
    pub hash: String,
    pub source: DataSource,
    /// Participant ids by role (from the manifest or drawn from the simulation parameters).
    pub design: Vec<u32>,
    pub cv: Vec<u32>,
    /// The labels' dimensions and joint map (`Manifest::label_dims`, `Manifest::joint_map`):
    /// 3 and `None` for the simulator's and the paper's own markers.
    pub label_dims: usize,
    pub joint_map: Option<String>,
}

impl DataRef {
    pub fn kind(&self) -> &'static str {
        match self.source {
            DataSource::Simulated(_) => "simulated",
            DataSource::Folder => "recorded",
        }
    }
}

/// A model's stage (kinematic pre-training), cached in `results/_stages/<name>-<hash>/`.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedStage {
    pub spec: StageSpec,
    pub hash: String,
    pub dir: PathBuf,
    /// The participants it trains on (the design participants).
    pub participants: Vec<u32>,
    pub cached: bool,
}

/// One unit: a spec point × a fold.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedUnit {
    pub spec_path: PathBuf,
    pub spec_name: String,
    pub point_label: String,
    pub fold_id: String,
    pub hash: String,
    /// `results/<spec-name>/<hash>/`
    pub dir: PathBuf,
    pub cached: bool,
    pub spec: crate::spec::ExperimentSpec,
    pub train: Vec<u32>,
    pub test: Vec<u32>,
    pub data: DataRef,
    pub stage: Option<PlannedStage>,
    /// `results/_trained/<hash>/`, shared by the units that differ from this one only in the
    /// model's evaluation-only keys (`PoseModel::evaluation_only_keys`): they train once. None
    /// for a model without such keys.
    pub trained_dir: Option<PathBuf>,
}

impl PlannedUnit {
    /// The training frames of the fold: every `train_stride`-th main-set frame.
    pub fn train_filter(&self) -> crate::data::FrameFilter {
        crate::data::FrameFilter {
            stride: self.spec.data.train_stride,
            main: true,
            uncertainty_sets: false,
        }
    }
    /// The test frames of the fold: every `test_stride`-th main-set frame and the uncertainty
    /// subsets whole.
    pub fn test_filter(&self) -> crate::data::FrameFilter {
        crate::data::FrameFilter {
            stride: self.spec.data.test_stride,
            main: true,
            uncertainty_sets: true,
        }
    }
    pub fn parquet_path(&self) -> PathBuf {
        self.dir.join(format!("fold-{}.parquet", self.fold_id))
    }
    pub fn record_path(&self) -> PathBuf {
        self.dir.join(format!("fold-{}.json", self.fold_id))
    }
    /// The folder that keeps an unfinished unit's checkpoints between runs.
    pub fn partial_dir(&self) -> PathBuf {
        sibling(&self.dir, ".partial")
    }
    pub fn lock_path(&self) -> PathBuf {
        sibling(&self.dir, ".lock")
    }
    /// Is the unit's folder complete and does it verify?
    pub fn is_cached(&self) -> bool {
        self.cache_check().is_ok()
    }
    /// Why the unit's folder is not a finished unit (`Unverified::Absent`: not computed).
    pub fn cache_check(&self) -> Result<(), Unverified> {
        check_unit(&self.dir, &self.hash, &self.fold_id)
    }
}

impl PlannedStage {
    /// Why the stage's folder is not a finished stage (`Unverified::Absent`: not computed).
    pub fn cache_check(&self) -> Result<(), Unverified> {
        check_stage(&self.dir, &self.hash)
    }
}

/// `dir` with `suffix` appended to its last component.
pub fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let mut s = dir.as_os_str().to_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

/// Is `dir` the finished folder of unit `hash` (fold `fold_id`)? See [`check_unit`].
pub fn unit_complete(dir: &Path, hash: &str, fold_id: &str) -> bool {
    check_unit(dir, hash, fold_id).is_ok()
}

/// Check a unit folder against its manifest: it must name `hash`, list the fold's record and
/// table, and match every file on disk.
pub fn check_unit(dir: &Path, hash: &str, fold_id: &str) -> Result<(), Unverified> {
    let json = format!("fold-{fold_id}.json");
    let parquet = format!("fold-{fold_id}.parquet");
    verify_folder(dir, Some(hash), &[&json, &parquet]).map(|_| ())
}

/// Check a stage folder against its manifest (which must list `stage.json`).
pub fn check_stage(dir: &Path, hash: &str) -> Result<(), Unverified> {
    verify_folder(dir, Some(hash), &["stage.json"]).map(|_| ())
}

/// sha256 of the canonical JSON of `v`, first [`HASH_LEN`] hex digits.
pub fn short_hash(v: &serde_json::Value) -> String {
    use sha2::{Digest, Sha256};
    let h = hex::encode(Sha256::digest(canonical_json(v).as_bytes()));
    h[..HASH_LEN].to_string()
}

/// Where simulated studies are materialised: `$BEDPOSE_DATA_DIR`, else `data/` under the
/// working directory.
pub fn data_root() -> PathBuf {
    std::env::var_os("BEDPOSE_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("data"))
}

/// Resolve a point's `[data]` without simulating anything.
pub fn resolve_data(spec: &ExperimentSpec, spec_path: &Path) -> Result<DataRef, RunnerError> {
    if let Some(t) = &spec.data.simulate {
        let params = SimParams::from_table(t).map_err(|e| match e {
            crate::sim::SimError::Param { key, msg } => {
                let key = if key.is_empty() {
                    "data.simulate".to_string()
                } else {
                    format!("data.simulate.{key}")
                };
                RunnerError::Spec(SpecError::key(spec_path, key, msg))
            }
            other => RunnerError::Spec(SpecError::key(
                spec_path,
                "data.simulate",
                other.to_string(),
            )),
        })?;
        let hash = params.hash();
        let who = crate::sim::study::draw_participants(&params);
        let ids = |r: Role| {
            who.iter()
                .filter(|w| w.role == r)
                .map(|w| w.id)
                .collect::<Vec<u32>>()
        };
        let (design, cv) = (ids(Role::Design), ids(Role::Cv));
        // The folder also keys on the code version, so that bumping RESULTS_EPOCH re-simulates.
        let dir = data_root().join(format!(
            "sim-{}",
            short_hash(&json!({ "sim": hash, "code": super::code_version() }))
        ));
        Ok(DataRef {
            dir,
            hash,
            source: DataSource::Simulated(Box::new(params)),
            design,
            cv,
            label_dims: 3,
            joint_map: None,
        })
    } else if let Some(dir) = &spec.data.dataset {
        let manifest = Manifest::read(dir).map_err(|e| RunnerError::Data {
            path: spec_path.to_path_buf(),
            msg: format!("key `data.dataset`: {e}"),
        })?;
        Ok(DataRef {
            dir: dir.clone(),
            hash: manifest.content_hash(),
            source: DataSource::Folder,
            design: manifest.ids_with_role(Role::Design),
            cv: manifest.ids_with_role(Role::Cv),
            label_dims: manifest.label_dims(),
            joint_map: manifest.joint_map().map(str::to_string),
        })
    } else {
        Err(RunnerError::Spec(SpecError::key(
            spec_path,
            "data",
            "give one of `simulate` and `dataset`",
        )))
    }
}

/// A concrete fold: id, training and test participants.
#[derive(Clone, Debug, PartialEq)]
pub struct Fold {
    pub id: String,
    pub train: Vec<u32>,
    pub test: Vec<u32>,
}

/// The folds of a point on its dataset (docs/original-code.md §7.1), checked against the dataset.
pub fn folds_of(
    spec: &ExperimentSpec,
    data: &DataRef,
    spec_path: &Path,
) -> Result<Vec<Fold>, RunnerError> {
    let bad = |key: &str, reason: String| RunnerError::Spec(SpecError::key(spec_path, key, reason));
    check_protocol(spec, data).map_err(|r| bad("protocol", r))?;
    let all: Vec<u32> = data.design.iter().chain(&data.cv).copied().collect();
    let f = &spec.folds;
    match f.scheme {
        FoldScheme::Split => {
            let Some(s) = &f.split else {
                return Err(bad("folds.split", "missing".into()));
            };
            let pick = |r: [u32; 2]| -> Vec<u32> {
                let mut v: Vec<u32> = all
                    .iter()
                    .copied()
                    .filter(|p| (r[0]..=r[1]).contains(p))
                    .collect();
                v.sort_unstable();
                v
            };
            let (train, test) = (pick(s.train), pick(s.test));
            for (what, ids, r) in [("train", &train, s.train), ("test", &test, s.test)] {
                if ids.is_empty() {
                    return Err(bad(
                        &format!("folds.split.{what}"),
                        format!(
                            "no participant of the dataset has an id in {}–{} (it has {all:?})",
                            r[0], r[1]
                        ),
                    ));
                }
            }
            Ok(vec![Fold {
                id: s.id.clone(),
                train,
                test,
            }])
        }
        FoldScheme::Loso => {
            if data.cv.len() < 2 {
                return Err(bad(
                    "folds.scheme",
                    format!(
                        "loso needs at least 2 cross-validation participants; the dataset has {}",
                        data.cv.len()
                    ),
                ));
            }
            let holdout = match &f.holdout {
                Some(h) => {
                    if let Some(p) = h.iter().find(|p| !data.cv.contains(p)) {
                        return Err(bad("folds.holdout", format!("participant {p} is not a cross-validation participant of the dataset (those are {:?})", data.cv)));
                    }
                    h.clone()
                }
                None => data.cv.clone(),
            };
            Ok(holdout
                .iter()
                .map(|&t| Fold {
                    id: format!("p{t}"),
                    train: data.cv.iter().copied().filter(|&p| p != t).collect(),
                    test: vec![t],
                })
                .collect())
        }
        FoldScheme::Design => {
            if !data.design.contains(&f.design_test) {
                return Err(bad("folds.design_test", format!("participant {} is not a design participant of the dataset (those are {:?})", f.design_test, data.design)));
            }
            let train: Vec<u32> = data
                .design
                .iter()
                .copied()
                .filter(|&p| p != f.design_test)
                .collect();
            if train.is_empty() {
                return Err(bad(
                    "folds.scheme",
                    "design needs at least 2 design participants".into(),
                ));
            }
            Ok(vec![Fold {
                id: format!("design-p{}", f.design_test),
                train,
                test: vec![f.design_test],
            }])
        }
        FoldScheme::List => {
            let mut out = Vec::new();
            for (i, d) in f.folds.iter().enumerate() {
                for (what, ids) in [("train", &d.train), ("test", &d.test)] {
                    if let Some(p) = ids.iter().find(|p| !all.contains(p)) {
                        return Err(bad(
                            &format!("folds.folds[{i}].{what}"),
                            format!("participant {p} is not in the dataset (it has {all:?})"),
                        ));
                    }
                }
                out.push(Fold {
                    id: d.id.clone(),
                    train: d.train.clone(),
                    test: d.test.clone(),
                });
            }
            Ok(out)
        }
    }
}

/// A protocol's labels must be the dataset's, and a dataset whose labels came through a joint
/// map (an imported public dataset) must be evaluated under a protocol, so that no number is made
/// without the protocol that says what it means.
fn check_protocol(spec: &ExperimentSpec, data: &DataRef) -> Result<(), String> {
    match (&spec.protocol, &data.joint_map) {
        (None, None) => Ok(()),
        (None, Some(map)) => Err(format!(
            "missing: the dataset's labels came through joint map `{map}` ({}D); name the \
             protocol to evaluate them under (one of {})",
            data.label_dims,
            crate::spec::protocol::names().join(", ")
        )),
        (Some(p), None) => Err(format!(
            "`{}` needs a dataset imported with joint map `{}`; this dataset's labels are the \
             simulator's or the paper's own markers",
            p.name, p.joint_map
        )),
        (Some(p), Some(map)) if *map != p.joint_map || data.label_dims != p.dims => Err(format!(
            "`{}` needs {}D labels through joint map `{}`; the dataset has {}D labels through \
             `{map}` (import with{} --joints-3d, or choose another protocol)",
            p.name,
            p.dims,
            p.joint_map,
            data.label_dims,
            if p.dims == 3 { "" } else { "out" }
        )),
        _ => Ok(()),
    }
}

/// The identity of a unit, for its hash.
pub fn unit_identity(spec: &ExperimentSpec, data: &DataRef, fold: &Fold) -> serde_json::Value {
    let mut s = spec.identity_json();
    if let Some(o) = s.as_object_mut() {
        o.remove("folds");
    }
    json!({
        "code": super::code_version(),
        "dataset": data.hash,
        "spec": s,
        "fold": { "id": fold.id, "train": fold.train, "test": fold.test },
    })
}

/// The identity of what a unit trains: [`unit_identity`] without the model's evaluation-only
/// keys, so that units differing only in them (V = 1…50 MC passes) share one training. None
/// for a model without such keys.
pub fn training_identity(
    spec: &ExperimentSpec,
    data: &DataRef,
    fold: &Fold,
) -> Option<serde_json::Value> {
    let keys = spec.model.build().evaluation_only_keys();
    if keys.is_empty() {
        return None;
    }
    let mut id = unit_identity(spec, data, fold);
    if let Some(m) = id
        .pointer_mut("/spec/model")
        .and_then(|m| m.as_object_mut())
    {
        for k in keys {
            m.remove(*k);
        }
    }
    Some(json!({ "what": "trained weights", "unit": id }))
}

/// The stage a point's model needs, if any.
pub fn plan_stage(
    spec: &ExperimentSpec,
    data: &DataRef,
    results_root: &Path,
    spec_path: &Path,
) -> Result<Option<PlannedStage>, RunnerError> {
    let model = spec.model.build();
    let Some(stage) = model.stage(&spec.train) else {
        return Ok(None);
    };
    if data.design.is_empty() {
        return Err(RunnerError::Spec(SpecError::key(
            spec_path,
            "model.kind",
            format!(
                "`{}` needs a stage (`{}`) on the design participants, and the dataset has none",
                spec.model.kind(),
                stage.name
            ),
        )));
    }
    let id = json!({
        "code": super::code_version(),
        "dataset": data.hash,
        "name": stage.name,
        "stage": stage.identity,
        "participants": data.design,
        "seed": spec.seed,
        // The stage trains with the spec's augmentations (e.g. the seated rule), so they decide it too.
        "augment": spec.augment,
    });
    let hash = short_hash(&id);
    let safe: String = stage
        .name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let dir = results_root.join("_stages").join(format!("{safe}-{hash}"));
    let cached = check_stage(&dir, &hash).is_ok();
    Ok(Some(PlannedStage {
        spec: stage,
        hash,
        dir,
        participants: data.design.clone(),
        cached,
    }))
}

/// Every unit of `spec_paths` (in file, point, fold order), with hash and cache state.
/// Everything is checked before anything is returned; nothing runs.
pub fn plan_specs(
    spec_paths: &[PathBuf],
    results_root: &Path,
) -> Result<Vec<PlannedUnit>, RunnerError> {
    let mut units: Vec<PlannedUnit> = Vec::new();
    // Hashed, so that planning a large sweep stays linear in its units.
    let mut planned: std::collections::HashSet<PathBuf> = std::collections::HashSet::new();
    for path in spec_paths {
        let file = crate::spec::load(path)?;
        for point in &file.points {
            let spec = &point.spec;
            let data = resolve_data(spec, path)?;
            let stage = plan_stage(spec, &data, results_root, path)?;
            for fold in folds_of(spec, &data, path)? {
                let hash = short_hash(&unit_identity(spec, &data, &fold));
                let dir = results_root.join(&spec.name).join(&hash);
                if !planned.insert(dir.clone()) {
                    // The same unit twice (a file given twice, or two points differing only in
                    // cosmetic keys): plan it once.
                    continue;
                }
                let cached = unit_complete(&dir, &hash, &fold.id);
                let trained_dir = training_identity(spec, &data, &fold)
                    .map(|id| results_root.join("_trained").join(short_hash(&id)));
                units.push(PlannedUnit {
                    spec_path: path.clone(),
                    spec_name: spec.name.clone(),
                    point_label: point.label.clone(),
                    fold_id: fold.id.clone(),
                    hash,
                    dir,
                    cached,
                    spec: spec.clone(),
                    train: fold.train.clone(),
                    test: fold.test.clone(),
                    data: data.clone(),
                    stage: stage.clone(),
                    trained_dir,
                });
            }
        }
    }
    Ok(units)
}

/// The unit whose hash is `hash` or starts with it.
pub fn find_unit<'a>(units: &'a [PlannedUnit], hash: &str) -> Result<&'a PlannedUnit, RunnerError> {
    let hits: Vec<&PlannedUnit> = units
        .iter()
        .filter(|u| !hash.is_empty() && u.hash.starts_with(hash))
        .collect();
    match hits.as_slice() {
        [one] => Ok(one),
        [] => Err(RunnerError::NoSuchUnit(hash.to_string())),
        many => Err(RunnerError::AmbiguousUnit(
            hash.to_string(),
            many.iter()
                .map(|u| u.hash.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::emit::{emit_shell, emit_slurm, shell_quote, EmitContext, SlurmOptions};

    fn spec_file(dir: &Path, name: &str, extra: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, format!("seed = 3\n[data]\nsimulate = {{ preset = \"tiny\" }}\n[model]\nkind = \"mean_pose\"\n{extra}")).unwrap();
        p
    }

    fn data(design: Vec<u32>, cv: Vec<u32>) -> DataRef {
        DataRef {
            dir: PathBuf::from("d"),
            hash: "h".into(),
            source: DataSource::Folder,
            design,
            cv,
            label_dims: 3,
            joint_map: None,
        }
    }

    fn point(p: &Path) -> ExperimentSpec {
        crate::spec::load(p).unwrap().points.remove(0).spec
    }

    #[test]
    fn loso_trains_on_the_other_cv_participants_only() {
        let d = tempfile::tempdir().unwrap();
        let s = point(&spec_file(d.path(), "a.toml", ""));
        let folds = folds_of(&s, &data(vec![2, 3], vec![9, 10, 11]), Path::new("a.toml")).unwrap();
        assert_eq!(folds.len(), 3);
        assert_eq!(
            folds[0],
            Fold {
                id: "p9".into(),
                train: vec![10, 11],
                test: vec![9]
            }
        );
        let s = point(&spec_file(d.path(), "b.toml", "[folds]\nholdout = [10]\n"));
        let folds = folds_of(&s, &data(vec![2], vec![9, 10, 11]), Path::new("b.toml")).unwrap();
        assert_eq!(
            folds,
            vec![Fold {
                id: "p10".into(),
                train: vec![9, 11],
                test: vec![10]
            }]
        );
        let e = folds_of(&s, &data(vec![10], vec![9, 11]), Path::new("b.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("b.toml") && e.contains("folds.holdout") && e.contains("participant 10"),
            "{e}"
        );
    }

    #[test]
    fn design_and_list_schemes() {
        let d = tempfile::tempdir().unwrap();
        let s = point(&spec_file(
            d.path(),
            "a.toml",
            "[folds]\nscheme = \"design\"\n",
        ));
        let folds = folds_of(
            &s,
            &data(vec![2, 3, 4, 5], vec![9, 10]),
            Path::new("a.toml"),
        )
        .unwrap();
        assert_eq!(
            folds,
            vec![Fold {
                id: "design-p4".into(),
                train: vec![2, 3, 5],
                test: vec![4]
            }]
        );
        let e = folds_of(&s, &data(vec![2, 3], vec![9, 10]), Path::new("a.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("folds.design_test"), "{e}");
        let s = point(&spec_file(d.path(), "b.toml", "[folds]\nscheme = \"list\"\nfolds = [{ id = \"x\", train = [9], test = [10] }, { id = \"y\", train = [9], test = [12] }]\n"));
        let e = folds_of(&s, &data(vec![2], vec![9, 10]), Path::new("b.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("folds.folds[1].test") && e.contains("12"), "{e}");
    }

    #[test]
    fn evaluation_only_keys_leave_the_training_identity() {
        let d = tempfile::tempdir().unwrap();
        let a = spec_file(d.path(), "a.toml", "");
        let fold = Fold {
            id: "p9".into(),
            train: vec![10],
            test: vec![9],
        };
        let dr = data(vec![], vec![9, 10]);
        let mut s = point(&a);
        s.model = crate::models::ModelSpec::Direct(crate::models::convnet::DirectParams::default());
        let mut v1 = s.clone();
        if let crate::models::ModelSpec::Direct(p) = &mut v1.model {
            p.mc_passes = 1;
        }
        let mut drop = s.clone();
        if let crate::models::ModelSpec::Direct(p) = &mut drop.model {
            p.dropout = 0.2;
        }
        let t = |s: &ExperimentSpec| short_hash(&training_identity(s, &dr, &fold).unwrap());
        let u = |s: &ExperimentSpec| short_hash(&unit_identity(s, &dr, &fold));
        assert_ne!(u(&s), u(&v1), "V is part of the unit");
        assert_eq!(t(&s), t(&v1), "but not of what it trains");
        assert_ne!(t(&s), t(&drop), "dropout is");
        assert!(
            training_identity(&point(&a), &dr, &fold).is_none(),
            "a model without evaluation-only keys shares nothing"
        );
    }

    #[test]
    fn hashes_are_stable_and_cover_what_decides_the_result() {
        let d = tempfile::tempdir().unwrap();
        let a = spec_file(d.path(), "a.toml", "");
        let units = plan_specs(std::slice::from_ref(&a), &d.path().join("results")).unwrap();
        assert_eq!(units.len(), 3);
        assert!(units.iter().all(|u| !u.cached
            && u.hash.len() == HASH_LEN
            && u.dir.ends_with(format!("results/a/{}", u.hash))));
        let again = plan_specs(std::slice::from_ref(&a), &d.path().join("results")).unwrap();
        assert_eq!(units, again);
        let fold = Fold {
            id: "p9".into(),
            train: vec![10],
            test: vec![9],
        };
        let s = point(&a);
        let base = short_hash(&unit_identity(&s, &data(vec![], vec![9, 10]), &fold));
        let mut other_data = data(vec![], vec![9, 10]);
        other_data.hash = "other".into();
        assert_ne!(base, short_hash(&unit_identity(&s, &other_data, &fold)));
        let mut s2 = s.clone();
        s2.description = "words".into();
        s2.name = "renamed".into();
        assert_eq!(
            base,
            short_hash(&unit_identity(&s2, &data(vec![], vec![9, 10]), &fold)),
            "cosmetic keys are not hashed"
        );
        s2.seed = 4;
        assert_ne!(
            base,
            short_hash(&unit_identity(&s2, &data(vec![], vec![9, 10]), &fold))
        );
        let fold2 = Fold {
            train: vec![10, 11],
            ..fold.clone()
        };
        assert_ne!(
            base,
            short_hash(&unit_identity(&s, &data(vec![], vec![9, 10]), &fold2))
        );
        // A simulation override changes the dataset hash and so every unit hash.
        let b = d.path().join("b.toml");
        std::fs::write(
            &b,
            std::fs::read_to_string(&a)
                .unwrap()
                .replace("preset = \"tiny\"", "preset = \"tiny\", seed = 99"),
        )
        .unwrap();
        let ub = plan_specs(&[b], &d.path().join("results")).unwrap();
        assert!(ub.iter().all(|u| units.iter().all(|v| v.hash != u.hash)));
        // The same spec twice is planned once.
        assert_eq!(
            plan_specs(&[a.clone(), a], &d.path().join("results"))
                .unwrap()
                .len(),
            3
        );
    }

    #[test]
    fn unit_lookup_and_emitted_commands() {
        let d = tempfile::tempdir().unwrap();
        let a = spec_file(d.path(), "a.toml", "");
        let units = plan_specs(&[a], &d.path().join("results")).unwrap();
        assert_eq!(
            find_unit(&units, &units[1].hash).unwrap().hash,
            units[1].hash
        );
        assert_eq!(
            find_unit(&units, &units[1].hash[..10]).unwrap().hash,
            units[1].hash
        );
        assert!(matches!(
            find_unit(&units, "zz"),
            Err(RunnerError::NoSuchUnit(_))
        ));
        assert!(matches!(
            find_unit(&units, ""),
            Err(RunnerError::NoSuchUnit(_))
        ));
        let ctx = EmitContext {
            exe: "/x/bedpose".into(),
            cwd: "/w d".into(),
            results_root: "/r".into(),
            data_root: "/d".into(),
        };
        let sh = emit_shell(&units, &ctx).unwrap();
        assert_eq!(sh.lines().count(), 3);
        assert!(
            sh.starts_with(&format!(
                "cd '/w d' && BEDPOSE_DATA_DIR=/d /x/bedpose run --results /r --unit {} ",
                units[0].hash
            )),
            "{sh}"
        );
        let opts = SlurmOptions {
            partition: Some("short".into()),
            cpus_per_task: 3,
            gpus: Some(1),
            extra: vec!["#SBATCH --account=lab".into()],
            ..SlurmOptions::default()
        };
        let sl = emit_slurm(&units, &ctx, &opts).unwrap();
        for want in [
            "#SBATCH --array=0-2",
            "SLURM_ARRAY_TASK_ID",
            "#SBATCH --cpus-per-task=3",
            "#SBATCH --partition=short",
            "#SBATCH --account=lab",
            "--dependency=afterok:",
            "run --prepare-only --results /r",
            "#SBATCH --output=/r/slurm-logs/%A_%a.log",
        ] {
            assert!(sl.contains(want), "`{want}` in {sl}");
        }
        // GPUs for the unit array only.
        assert_eq!(sl.matches("#SBATCH --gpus=1").count(), 1, "{sl}");
        let prep = &sl[..sl.find("BEDPOSE_UNITS").unwrap()];
        assert!(!prep.contains("--gpus"), "{prep}");
        assert_eq!(shell_quote("x", "it's").unwrap(), "'it'\\''s'");
    }
}
