//! Experiment specs: the TOML files (under `experiments/`) that say what to run — the data (a
//! simulated study or a dataset folder, docs/data-format.md), the model and its parameters, the
//! augmentations (docs/original-code.md §3), the folds, the ConvNets' training schedule
//! (docs/original-code.md §4.4) and the seed. Everything not given takes the paper's value; the
//! folds default to leave-one-participant-out cross validation over the cv participants
//! (paper §IV; docs/original-code.md §7.1). Where the paper and the released code differ, the
//! spec has a key for the choice. The layer sits above `models` and below `eval`
//! (docs/architecture.md).
//!
//! A spec file is read as raw TOML, its includes are merged under it (this file's keys win,
//! tables merge recursively, a base's `name` is never inherited), the `[sweep]` axes are expanded,
//! and every point is deserialised into the typed [`ExperimentSpec`] with all defaults filled in
//! and every value checked (each section's `validate()`), before any work starts. Every error
//! names the file, the dotted key and the reason, in one line:
//! `experiments/x.toml: key `model.kk`: unknown key (did you mean `k`?)`. What of a resolved
//! spec enters a unit's hash is [`ExperimentSpec::identity_json`] (docs/cache.md).
//!
//! - `schema`: the typed sections, their defaults and `validate()`, the resolved spec;
//! - `load`: reading a file, `include`, resolving each point, [`load()`];
//! - `diagnostics`: [`SpecError`] and the wording of every error;
//! - `sweep`: `[sweep]` axes, their expansion into points and the points' labels;
//! - `protocol`: the named, versioned evaluation protocols of imported public datasets.
//!
//! Bounds: every size-like value has a documented upper bound, a named `MAX_…` constant checked
//! at load time (with checked arithmetic for products), so that a hostile spec fails here, in
//! bounded time and memory, with the key and the bound, instead of aborting on an allocation
//! later: the sweep's points ([`MAX_SWEEP_POINTS`]) and axes, the include depth
//! ([`MAX_INCLUDE_DEPTH`]; each file is read once per [`load()`]), the files and their size, the
//! strides, `[train]`'s epochs and batch, the HOG feature vector on a simulated mat; the
//! sections' own bounds sit beside their `validate()` (`features::hog`, `features::augment`,
//! `models::knn`, `models::convnet`) and the simulator's in `sim::params`.
//!
//! Units: none of its own; the sections carry theirs in their key names.

mod diagnostics;
mod load;
pub mod protocol;
mod schema;
mod sweep;

pub use diagnostics::SpecError;
pub use load::{
    default_name, load, merged_table, MAX_INCLUDED_FILES, MAX_INCLUDE_DEPTH, MAX_SPEC_BYTES,
};
pub use schema::{
    check_stored, check_train_bounds, identity_of, valid_fold_id, valid_name, DataSpec,
    ExperimentSpec, FoldDef, FoldScheme, FoldsSpec, SpecFile, SpecPoint, SplitDef,
    MAX_FRAME_STRIDE, MAX_HOG_FEATURES, MAX_TRAIN_BATCH, MAX_TRAIN_EPOCHS, TOP_KEYS,
};
pub use sweep::{MAX_SWEEP_AXES, MAX_SWEEP_POINTS};

pub use crate::core::{canonical_json, did_you_mean};
pub use crate::models::train_spec::{Backend, TrainSpec};

/// What the spec's unit tests share: a spec writer and a minimal valid spec.
#[cfg(test)]
mod test_util {
    use std::path::{Path, PathBuf};

    /// Write `text` to `dir/name` (making its folders) and return the path.
    pub(super) fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, text).unwrap();
        p
    }

    pub(super) const BASE: &str =
        "seed = 3\n[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"mean_pose\"\n";
}

#[cfg(test)]
mod tests {
    use super::canonical_json;

    #[test]
    fn canonical_json_ignores_key_order() {
        let a: serde_json::Value =
            serde_json::from_str(r#"{"b":1,"a":{"y":[1,2],"x":null}}"#).unwrap();
        let b: serde_json::Value =
            serde_json::from_str(r#"{"a":{"x":null,"y":[1,2]},"b":1}"#).unwrap();
        assert_eq!(canonical_json(&a), canonical_json(&b));
        assert_eq!(canonical_json(&a), r#"{"a":{"x":null,"y":[1,2]},"b":1}"#);
    }
}
