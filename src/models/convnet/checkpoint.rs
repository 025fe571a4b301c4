//! Checkpoints and finished trainings in a work folder.
//!
//! A checkpoint is one folder, `checkpoint/`, holding `checkpoint.npz` (the weights and Adam's
//! moments) and `checkpoint.json` ([`CkptState`]: the training identity, Adam's step, the position
//! (epoch, batch) and the loss curve so far, plus the size and sha256 of the `.npz`). It is one
//! atomic unit: both files are written and synced into a fresh `checkpoint.tmp-<n>/`, the previous
//! `checkpoint/` is renamed to `checkpoint.old-<n>/`, the new folder renamed to `checkpoint/`, the
//! old one deleted. A kill at any point leaves at least one complete folder; loading considers
//! `checkpoint/`, `checkpoint.tmp-*/` and `checkpoint.old-*/`, keeps those whose `.npz` matches
//! its `checkpoint.json` and whose identity is the current one, and resumes from the one furthest
//! on (training is deterministic, so any complete checkpoint of the identity is a correct place to
//! resume from). New weights are therefore never paired with an older optimiser state. The
//! checkpoint files of older versions (`checkpoint.npz` + `checkpoint.json` beside each other,
//! written by two renames) cannot be told complete and are ignored.
//!
//! `trained.json` ([`Trained`]) marks the weights file beside it as the finished result of one
//! training identity (with the file's size and sha256), after which the checkpoint is dropped.

use super::net::{self, Weights};
use super::optimiser::Adam;
use crate::core::test_hooks::kill_point;
use crate::models::{LossPoint, ModelError};
use crate::results::manifest::file_digest;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Resumable training state (checkpoint.json).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CkptState {
    pub identity: String,
    pub epoch: usize,
    pub batch: usize,
    pub adam_t: u64,
    pub loss_curve: Vec<LossPoint>,
    pub epoch_loss_sum: f64,
    pub epoch_images: usize,
    pub epoch_seconds: f64,
}

/// `checkpoint.json` on disk: the state and the `.npz` it goes with.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
struct CkptFile {
    #[serde(flatten)]
    state: CkptState,
    npz_bytes: u64,
    npz_sha256: String,
}

/// The checkpoint folder in a work folder.
pub(super) const CKPT_DIR: &str = "checkpoint";
/// The checkpoint's state, relative to the work folder.
#[cfg(test)]
pub(super) const CKPT_JSON: &str = "checkpoint/checkpoint.json";
/// The checkpoint's arrays, relative to the work folder.
#[cfg(test)]
pub(super) const CKPT_NPZ: &str = "checkpoint/checkpoint.npz";
const STATE_FILE: &str = "checkpoint.json";
const ARRAYS_FILE: &str = "checkpoint.npz";
/// Upper bound on `checkpoint.json` (the loss curve so far and the training state).
const MAX_STATE_BYTES: u64 = 256 << 20;
/// Checkpoint files of older versions, directly in the work folder.
const LEGACY_FILES: [&str; 2] = ["checkpoint.json", "checkpoint.npz"];

fn io_err(path: &Path, e: impl std::fmt::Display) -> ModelError {
    ModelError::Io {
        path: path.to_path_buf(),
        msg: e.to_string(),
    }
}

/// A name for a new temporary or aside folder that nothing else uses.
fn fresh(dir: &Path, tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    loop {
        let p = dir.join(format!(
            "{CKPT_DIR}.{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        if std::fs::symlink_metadata(&p).is_err() {
            return p;
        }
    }
}

/// `checkpoint/`, then every `checkpoint.tmp-*/` and `checkpoint.old-*/` in `dir`.
fn candidates(dir: &Path) -> Vec<PathBuf> {
    let mut out = vec![dir.join(CKPT_DIR)];
    let mut rest: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .filter(|e| {
                    e.file_name().to_str().is_some_and(|n| {
                        n.starts_with(&format!("{CKPT_DIR}.tmp-"))
                            || n.starts_with(&format!("{CKPT_DIR}.old-"))
                    }) && e.file_type().is_ok_and(|t| t.is_dir())
                })
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default();
    rest.sort();
    out.extend(rest);
    out
}

/// Remove every checkpoint folder but `keep` (and the older versions' loose files).
fn remove_other_checkpoints(dir: &Path, keep: Option<&Path>) {
    for c in candidates(dir) {
        if Some(c.as_path()) != keep && c.exists() {
            let _ = std::fs::remove_dir_all(&c);
        }
    }
    for f in LEGACY_FILES {
        let _ = std::fs::remove_file(dir.join(f));
    }
}

pub(super) fn save_ckpt(
    dir: &Path,
    w: &Weights,
    adam: &Adam,
    st: &CkptState,
) -> Result<(), ModelError> {
    let shapes = w.shapes();
    let mut arrays: Vec<(String, Vec<usize>, &[f32])> = Vec::new();
    for (i, (n, s)) in shapes.iter().enumerate() {
        arrays.push((n.to_string(), s.clone(), w.tensors[i].as_slice()));
        arrays.push((format!("adam_m.{n}"), s.clone(), adam.m[i].as_slice()));
        arrays.push((format!("adam_v.{n}"), s.clone(), adam.v[i].as_slice()));
    }
    // 1. The whole checkpoint in a fresh folder, synced.
    let tmp = fresh(dir, "tmp");
    std::fs::create_dir_all(&tmp).map_err(|e| io_err(&tmp, e))?;
    let npz = tmp.join(ARRAYS_FILE);
    net::save_arrays_npz(&npz, &arrays).map_err(|msg| ModelError::Io {
        path: npz.clone(),
        msg,
    })?;
    let (npz_bytes, npz_sha256) = file_digest(&npz).map_err(|e| io_err(&npz, e))?;
    let js = tmp.join(STATE_FILE);
    let file = CkptFile {
        state: st.clone(),
        npz_bytes,
        npz_sha256,
    };
    let bytes = serde_json::to_vec_pretty(&file).map_err(|source| ModelError::Encode {
        what: "checkpoint state",
        source,
    })?;
    crate::core::write_atomic(&js, &bytes).map_err(|e| io_err(&js, e))?;
    crate::core::fs::sync_dir(&tmp);
    kill_point("ckpt-written");
    // 2. The previous checkpoint aside, the new one in its place, the old one gone.
    let ck = dir.join(CKPT_DIR);
    if std::fs::symlink_metadata(&ck).is_ok() {
        let old = fresh(dir, "old");
        std::fs::rename(&ck, &old).map_err(|e| io_err(&ck, e))?;
        kill_point("ckpt-aside");
    }
    std::fs::rename(&tmp, &ck).map_err(|e| io_err(&ck, e))?;
    crate::core::fs::sync_dir(dir);
    kill_point("ckpt-renamed");
    remove_other_checkpoints(dir, Some(&ck));
    Ok(())
}

/// A checkpoint folder's state, if it is complete (its `.npz` matches its `checkpoint.json`) and
/// of this identity.
fn complete_state(c: &Path, identity: &str) -> Option<CkptState> {
    let bytes =
        crate::core::fs::read_limited(&c.join(STATE_FILE), MAX_STATE_BYTES, "MAX_STATE_BYTES")
            .ok()?;
    let f: CkptFile = serde_json::from_slice(&bytes).ok()?;
    if f.state.identity != identity {
        return None;
    }
    let (bytes, sha) = file_digest(&c.join(ARRAYS_FILE)).ok()?;
    (bytes == f.npz_bytes && sha == f.npz_sha256).then_some(f.state)
}

pub(super) fn load_ckpt(
    dir: &Path,
    identity: &str,
    w0: &Weights,
    adam: &mut Adam,
) -> Result<Option<(Weights, CkptState)>, ModelError> {
    // The complete checkpoint furthest on (`checkpoint/` first among equals).
    let mut best: Option<(PathBuf, CkptState)> = None;
    for c in candidates(dir) {
        let Some(st) = complete_state(&c, identity) else {
            continue;
        };
        if best
            .as_ref()
            .is_none_or(|(_, b)| (st.epoch, st.batch) > (b.epoch, b.batch))
        {
            best = Some((c, st));
        }
    }
    let Some((ck, st)) = best else {
        return Ok(None);
    };
    let npz = ck.join(ARRAYS_FILE);
    let shapes = w0.shapes();
    let mut expected = Vec::new();
    for (n, s) in &shapes {
        expected.push((n.to_string(), s.clone()));
        expected.push((format!("adam_m.{n}"), s.clone()));
        expected.push((format!("adam_v.{n}"), s.clone()));
    }
    // Each array of exactly its expected shape (checked by the reader before allocating).
    let arrs = net::load_arrays_npz(&npz, &expected).map_err(|msg| ModelError::Io {
        path: npz.clone(),
        msg,
    })?;
    let mut w = w0.clone();
    let mut arrs = arrs.into_iter();
    for i in 0..shapes.len() {
        if let (Some(t), Some(m), Some(v)) = (arrs.next(), arrs.next(), arrs.next()) {
            (w.tensors[i], adam.m[i], adam.v[i]) = (t, m, v);
        }
    }
    adam.t = st.adam_t;
    Ok(Some((w, st)))
}

/// Marker of a finished training in a work folder: its identity, loss curve, and the size and
/// sha256 of the weights file it marks (absent in markers of older versions).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Trained {
    pub identity: String,
    pub loss_curve: Vec<LossPoint>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_bytes: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights_sha256: Option<String>,
}
pub(super) const TRAINED_JSON: &str = "trained.json";

/// The weights and loss curve of a training already finished in `dir` with this identity (and,
/// where the marker records them, the weights file's size and sha256).
pub(super) fn load_trained(
    dir: &Path,
    file: &str,
    identity: &str,
    in_ch: usize,
    out: usize,
    flat: usize,
) -> Option<(Weights, Vec<LossPoint>)> {
    let t: Trained = serde_json::from_slice(&std::fs::read(dir.join(TRAINED_JSON)).ok()?).ok()?;
    if t.identity != identity {
        return None;
    }
    let path = dir.join(file);
    if let (Some(bytes), Some(sha)) = (t.weights_bytes, &t.weights_sha256) {
        if file_digest(&path).ok()? != (bytes, sha.clone()) {
            return None;
        }
    }
    let w = Weights::load_npz(&path, in_ch, out, flat).ok()?;
    // A kill after the marker and before the checkpoint went leaves one: it is no longer needed.
    remove_other_checkpoints(dir, None);
    Some((w, t.loss_curve))
}

/// Save the trained weights and the marker, then drop the checkpoint (it is ~3× the weights).
pub(super) fn save_trained(
    dir: &Path,
    file: &str,
    identity: &str,
    w: &Weights,
    curve: &[LossPoint],
) -> Result<(), ModelError> {
    let f = dir.join(file);
    w.save_npz(&f).map_err(|msg| ModelError::Io {
        path: f.clone(),
        msg,
    })?;
    kill_point("trained-weights");
    let (bytes, sha) = file_digest(&f).map_err(|e| io_err(&f, e))?;
    let t = Trained {
        identity: identity.to_string(),
        loss_curve: curve.to_vec(),
        weights_bytes: Some(bytes),
        weights_sha256: Some(sha),
    };
    let js = dir.join(TRAINED_JSON);
    let bytes = serde_json::to_vec_pretty(&t).map_err(|source| ModelError::Encode {
        what: "trained weights index",
        source,
    })?;
    crate::core::write_atomic(&js, &bytes).map_err(|e| io_err(&js, e))?;
    kill_point("trained-json");
    remove_other_checkpoints(dir, None);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn weights() -> Weights {
        Weights::init(1, 30, 32, 32, &mut crate::core::seed::rng(1, "init"))
    }

    fn state(epoch: usize, batch: usize) -> CkptState {
        CkptState {
            identity: "id".into(),
            epoch,
            batch,
            adam_t: (10 * epoch + batch) as u64,
            loss_curve: vec![],
            epoch_loss_sum: 0.5,
            epoch_images: 3,
            epoch_seconds: 1.0,
        }
    }

    fn adam_for(w: &Weights) -> Adam {
        let sizes: Vec<usize> = w.tensors.iter().map(|t| t.len()).collect();
        Adam::new(1e-3, 0.0, &sizes)
    }

    #[test]
    fn a_checkpoint_is_one_folder_and_loads_whole() {
        let d = tempfile::tempdir().unwrap();
        let w = weights();
        let mut adam = adam_for(&w);
        adam.m[0][0] = 0.25;
        save_ckpt(d.path(), &w, &adam, &state(1, 0)).unwrap();
        let mut w2 = w.clone();
        w2.tensors[0][0] += 1.0;
        adam.m[0][0] = 0.5;
        save_ckpt(d.path(), &w2, &adam, &state(1, 2)).unwrap();
        let names: Vec<String> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, [CKPT_DIR], "one folder, no leftovers");
        assert!(d.path().join(CKPT_JSON).is_file() && d.path().join(CKPT_NPZ).is_file());
        let mut a2 = adam_for(&w);
        let (wl, st) = load_ckpt(d.path(), "id", &w, &mut a2).unwrap().unwrap();
        assert_eq!(st, state(1, 2));
        assert_eq!(wl.tensors, w2.tensors);
        assert_eq!((a2.m[0][0], a2.t), (0.5, 12));
        assert!(load_ckpt(d.path(), "other", &w, &mut a2).unwrap().is_none());
    }

    #[test]
    fn a_kill_between_the_renames_or_a_torn_pair_loses_nothing_and_mixes_nothing() {
        let d = tempfile::tempdir().unwrap();
        let w = weights();
        let adam = adam_for(&w);
        save_ckpt(d.path(), &w, &adam, &state(1, 0)).unwrap();
        // As a kill after "ckpt-aside": the old checkpoint aside, the new one still temporary.
        let mut w2 = w.clone();
        w2.tensors[1][0] = 7.0;
        let probe = tempfile::tempdir().unwrap();
        save_ckpt(probe.path(), &w2, &adam, &state(2, 0)).unwrap();
        std::fs::rename(d.path().join(CKPT_DIR), d.path().join("checkpoint.old-9-0")).unwrap();
        std::fs::rename(
            probe.path().join(CKPT_DIR),
            d.path().join("checkpoint.tmp-9-1"),
        )
        .unwrap();
        let mut a = adam_for(&w);
        let (wl, st) = load_ckpt(d.path(), "id", &w, &mut a).unwrap().unwrap();
        assert_eq!(
            (st.epoch, wl.tensors[1][0]),
            (2, 7.0),
            "the furthest complete one"
        );
        // A temporary folder whose arrays do not match its state is not used.
        let tmp = d.path().join("checkpoint.tmp-9-1");
        std::fs::write(tmp.join(ARRAYS_FILE), b"torn").unwrap();
        let (wl, st) = load_ckpt(d.path(), "id", &w, &mut a).unwrap().unwrap();
        assert_eq!((st.epoch, wl.tensors[1][0]), (1, w.tensors[1][0]));
        // The loose pair of older versions is ignored; a new save tidies everything up.
        std::fs::write(d.path().join("checkpoint.json"), b"{}").unwrap();
        save_ckpt(d.path(), &w2, &adam, &state(3, 0)).unwrap();
        let mut names: Vec<String> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, [CKPT_DIR]);
        // Finishing drops the checkpoint and records the weights' digest.
        save_trained(d.path(), "weights.npz", "id", &w2, &[]).unwrap();
        assert!(!d.path().join(CKPT_DIR).exists());
        let (wt, _) = load_trained(d.path(), "weights.npz", "id", 1, 30, w.flat).unwrap();
        assert_eq!(wt.tensors, w2.tensors);
        let f = d.path().join("weights.npz");
        let mut bytes = std::fs::read(&f).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&f, bytes).unwrap();
        assert!(load_trained(d.path(), "weights.npz", "id", 1, 30, w.flat).is_none());
    }
}
