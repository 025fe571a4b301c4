//! `bedpose predict`: estimate one frame's pose with a trained ConvNet and print JSON.
//!
//! The unit folder holds the trained `weights.npz` (and `const_lengths.json` for the
//! constant-length kinematic net) and the unit's `fold-<id>.json` record, whose resolved spec
//! gives the model's parameters; the record may also be given with `--record`. The estimate is the
//! MC-dropout mean with its per-joint uncertainty (docs/original-code.md §4.5), in millimetres;
//! the work is `bedpose::models::convnet::predict`'s, which checks every file of the unit before
//! using it: a unit that cannot be used is bad input (exit 2) naming the file and the key.

use super::CliError;
use bedpose::data::{Dataset, MARKER_NAMES};
use bedpose::models::convnet::kinematics::EXTRA_JOINT_NAMES;
use bedpose::models::convnet::{FrameQuery, TrainedUnit, MAX_MC_PASSES};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The trained unit's folder (with weights.npz).
    #[arg(long)]
    pub unit: PathBuf,
    /// The unit's record (fold-<id>.json); default: the only fold-*.json in the unit folder or its parent.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Dataset folder holding the frame.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Participant id.
    #[arg(long)]
    pub participant: u32,
    /// Frame index in the participant's file.
    #[arg(long)]
    pub frame: u32,
    /// MC-dropout passes (default: the spec's).
    #[arg(long)]
    pub passes: Option<usize>,
    /// Seed of the MC-dropout masks (default: the unit's seed).
    #[arg(long)]
    pub seed: Option<u64>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    match a.passes {
        Some(0) => return Err(CliError::arg("--passes must be ≥ 1").into()),
        Some(n) if n > MAX_MC_PASSES => {
            return Err(CliError::arg(format!(
                "--passes: {n} is more than allowed (at most {MAX_MC_PASSES}, `MAX_MC_PASSES`)"
            ))
            .into())
        }
        _ => {}
    }
    let unit = TrainedUnit::open(&a.unit, a.record.as_deref())?;
    let ds = Dataset::load(&a.dataset)?;
    let p = unit.predict_frame(
        &ds,
        &FrameQuery {
            participant: a.participant,
            frame: a.frame,
            passes: a.passes,
            seed: a.seed,
        },
    )?;
    let rec = &unit.record;
    let mut out = serde_json::json!({
        "unit": a.unit,
        "record": unit.record_path,
        "unit_hash": rec.hash,
        "spec_name": rec.spec_name,
        "fold_id": rec.fold_id,
        "model_kind": unit.model.kind(),
        "participant": a.participant,
        "frame": a.frame,
        "mc_passes": p.passes,
        "seed": p.seed,
        "joint_names": MARKER_NAMES,
        "pred_mm": p.pred_mm,
        "std_mm": p.std_mm,
        "gt_mm": p.gt_mm,
        "error_mm": p.error_mm,
    });
    if let Some(ex) = &p.extra_pred_mm {
        out["extra_joint_names"] = serde_json::json!(EXTRA_JOINT_NAMES);
        out["extra_pred_mm"] = serde_json::json!(ex);
    }
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
