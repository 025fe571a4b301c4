//! Checkpoints and finished trainings in a work folder. A checkpoint (`checkpoint.npz` with the
//! weights and Adam's moments, `checkpoint.json` with [`CkptState`]: Adam's step, the position
//! (epoch, batch) and the loss curve so far) lets an interrupted training resume exactly where
//! it stopped; `trained.json` ([`Trained`]) marks the weights file beside it as the finished
//! result of one training identity, after which the checkpoint is dropped.

use super::net::{self, Weights};
use super::optimiser::Adam;
use crate::models::{LossPoint, ModelError};
use serde::{Deserialize, Serialize};
use std::path::Path;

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

pub(super) const CKPT_JSON: &str = "checkpoint.json";
pub(super) const CKPT_NPZ: &str = "checkpoint.npz";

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
    let npz = dir.join(CKPT_NPZ);
    net::save_arrays_npz(&npz, &arrays).map_err(|msg| ModelError::Io {
        path: npz.clone(),
        msg,
    })?;
    let js = dir.join(CKPT_JSON);
    let bytes = serde_json::to_vec_pretty(st).map_err(|source| ModelError::Encode {
        what: "checkpoint state",
        source,
    })?;
    crate::core::write_atomic(&js, &bytes).map_err(|e| ModelError::Io {
        path: js,
        msg: e.to_string(),
    })
}

pub(super) fn load_ckpt(
    dir: &Path,
    identity: &str,
    w0: &Weights,
    adam: &mut Adam,
) -> Result<Option<(Weights, CkptState)>, ModelError> {
    let js = dir.join(CKPT_JSON);
    if !js.exists() {
        return Ok(None);
    }
    let txt = std::fs::read(&js).map_err(|e| ModelError::Io {
        path: js.clone(),
        msg: e.to_string(),
    })?;
    let st: CkptState = serde_json::from_slice(&txt).map_err(|e| ModelError::Io {
        path: js.clone(),
        msg: e.to_string(),
    })?;
    if st.identity != identity {
        return Ok(None);
    }
    let npz = dir.join(CKPT_NPZ);
    let shapes = w0.shapes();
    let mut names = Vec::new();
    for (n, _) in &shapes {
        names.push(n.to_string());
        names.push(format!("adam_m.{n}"));
        names.push(format!("adam_v.{n}"));
    }
    let arrs = net::load_arrays_npz(&npz, &names).map_err(|msg| ModelError::Io {
        path: npz.clone(),
        msg,
    })?;
    let mut w = w0.clone();
    for (i, (_, s)) in shapes.iter().enumerate() {
        for k in 0..3 {
            if &arrs[3 * i + k].0 != s {
                return Err(ModelError::Io {
                    path: npz.clone(),
                    msg: format!("array {} has the wrong shape", names[3 * i + k]),
                });
            }
        }
        w.tensors[i] = arrs[3 * i].1.clone();
        adam.m[i] = arrs[3 * i + 1].1.clone();
        adam.v[i] = arrs[3 * i + 2].1.clone();
    }
    adam.t = st.adam_t;
    Ok(Some((w, st)))
}

/// Marker of a finished training in a work folder: its identity and loss curve.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Trained {
    pub identity: String,
    pub loss_curve: Vec<LossPoint>,
}
pub(super) const TRAINED_JSON: &str = "trained.json";

/// The weights and loss curve of a training already finished in `dir` with this identity.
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
    let w = Weights::load_npz(&dir.join(file), in_ch, out, flat).ok()?;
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
    let t = Trained {
        identity: identity.to_string(),
        loss_curve: curve.to_vec(),
    };
    let js = dir.join(TRAINED_JSON);
    let bytes = serde_json::to_vec_pretty(&t).map_err(|source| ModelError::Encode {
        what: "trained weights index",
        source,
    })?;
    crate::core::write_atomic(&js, &bytes).map_err(|e| ModelError::Io {
        path: js,
        msg: e.to_string(),
    })?;
    for c in [CKPT_JSON, CKPT_NPZ] {
        let _ = std::fs::remove_file(dir.join(c));
    }
    Ok(())
}
