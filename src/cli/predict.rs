//! `bedpose predict`: estimate one frame's pose with a trained ConvNet (issue 6) and print JSON.
//!
//! The unit folder holds the trained `weights.npz` (and `const_lengths.json` for the
//! constant-length kinematic net) and the unit's `fold-<id>.json` record, whose resolved spec
//! gives the model's parameters; the record may also be given with `--record`. The estimate is the
//! MC-dropout mean with its per-joint uncertainty (original-method.md §4.5), in millimetres.

use super::CliError;
use crate::data::{frames::FrameFilter, Dataset, Frames, MARKER_NAMES};
use crate::features::preprocess::network_input;
use crate::models::convnet::kinematics::{EXTRA_JOINT_NAMES, N_LINKS};
use crate::models::convnet::train::{select_channels, NetConfig};
use crate::models::convnet::{mc, net, WEIGHTS_FILE};
use crate::models::{ModelSpec, NoProgress};
use crate::runner::store::UnitRecord;
use std::path::{Path, PathBuf};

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

fn find_record(unit: &Path) -> Result<PathBuf, CliError> {
    for dir in [Some(unit), unit.parent()].into_iter().flatten() {
        let Ok(rd) = std::fs::read_dir(dir) else {
            continue;
        };
        let mut c: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("fold-") && n.ends_with(".json"))
            })
            .collect();
        c.sort();
        if c.len() == 1 {
            return Ok(c.remove(0));
        }
        if c.len() > 1 {
            return Err(CliError::Input(format!(
                "{}: several fold-*.json records; pick one with --record",
                dir.display()
            )));
        }
    }
    Err(CliError::Input(format!(
        "{}: no fold-*.json record here or in the parent folder; give --record",
        unit.display()
    )))
}

pub fn run(a: Args) -> Result<(), CliError> {
    let wpath = a.unit.join(WEIGHTS_FILE);
    if !wpath.exists() {
        return Err(CliError::Input(format!(
            "{}: no trained weights (is this a ConvNet unit folder?)",
            wpath.display()
        )));
    }
    let rpath = match &a.record {
        Some(r) => r.clone(),
        None => find_record(&a.unit)?,
    };
    let rec = UnitRecord::read(&rpath).map_err(|e| CliError::Input(e.to_string()))?;
    let model: ModelSpec =
        serde_json::from_value(rec.spec.get("model").cloned().unwrap_or_default())
            .map_err(|e| CliError::Input(format!("{}: spec.model: {e}", rpath.display())))?;
    let cfg = match &model {
        ModelSpec::Direct(p) => NetConfig::direct(p),
        ModelSpec::Kinematic(p) => NetConfig::kinematic(p),
        other => {
            return Err(CliError::Input(format!(
                "{}: model kind `{}` is not a ConvNet",
                rpath.display(),
                other.kind()
            )))
        }
    };
    let passes = a.passes.unwrap_or(cfg.mc_passes);
    if passes == 0 {
        return Err(CliError::Input("--passes must be ≥ 1".into()));
    }
    let ds = Dataset::load(&a.dataset).map_err(|e| CliError::Input(e.to_string()))?;
    let mat = ds.manifest.mat.clone();
    let all = Frames::gather(
        &ds,
        &[a.participant],
        FrameFilter {
            stride: 1,
            main: true,
            uncertainty_sets: true,
        },
    )
    .map_err(CliError::Input)?;
    let pos = all
        .frame_index
        .iter()
        .position(|&f| f == a.frame)
        .ok_or_else(|| {
            CliError::Input(format!(
                "participant {} has no frame {}",
                a.participant, a.frame
            ))
        })?;
    let one = all.select(&[pos]);
    let flat = net::flat_features(2 * mat.rows, 2 * mat.cols);
    let w =
        net::Weights::load_npz(&wpath, cfg.in_ch(), cfg.n_out(), flat).map_err(CliError::Input)?;
    let const_lengths: Option<[f32; N_LINKS]> = {
        let f = a.unit.join("const_lengths.json");
        if f.exists() {
            let txt =
                std::fs::read(&f).map_err(|e| CliError::Input(format!("{}: {e}", f.display())))?;
            let v: Vec<f32> = serde_json::from_slice(&txt)
                .map_err(|e| CliError::Input(format!("{}: {e}", f.display())))?;
            let arr: [f32; N_LINKS] = v.try_into().map_err(|_| {
                CliError::Input(format!("{}: expected {N_LINKS} lengths", f.display()))
            })?;
            Some(arr)
        } else {
            None
        }
    };
    let x = select_channels(&network_input(&one, &mat), cfg.channels);
    let seed = a.seed.unwrap_or(rec.seed);
    let dev = crate::models::convnet::train::device_for(crate::spec::Backend::Flex)
        .map_err(|e| CliError::Failed(e.to_string()))?;
    let r = mc::mc_estimate(
        &cfg,
        &w,
        &x,
        const_lengths.as_ref(),
        passes,
        seed,
        &[],
        &dev,
        &NoProgress,
    )
    .map_err(|e| CliError::Failed(e.to_string()))?;
    let gt: Vec<[f32; 3]> = (0..10)
        .map(|j| {
            [
                one.markers_m[[0, j, 0]] * 1000.0,
                one.markers_m[[0, j, 1]] * 1000.0,
                one.markers_m[[0, j, 2]] * 1000.0,
            ]
        })
        .collect();
    let pred: Vec<[f32; 3]> = (0..10)
        .map(|j| {
            [
                r.mean_mm[[0, j, 0]],
                r.mean_mm[[0, j, 1]],
                r.mean_mm[[0, j, 2]],
            ]
        })
        .collect();
    let err: Vec<f32> = pred
        .iter()
        .zip(&gt)
        .map(|(p, g)| {
            ((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2) + (p[2] - g[2]).powi(2)).sqrt()
        })
        .collect();
    let mut out = serde_json::json!({
        "unit": a.unit,
        "record": rpath,
        "unit_hash": rec.hash,
        "spec_name": rec.spec_name,
        "fold_id": rec.fold_id,
        "model_kind": model.kind(),
        "participant": a.participant,
        "frame": a.frame,
        "mc_passes": passes,
        "seed": seed,
        "joint_names": MARKER_NAMES,
        "pred_mm": pred,
        "std_mm": r.std_mm.row(0).to_vec(),
        "gt_mm": gt,
        "error_mm": err,
    });
    if let Some(e) = &r.extra_mean_mm {
        let ex: Vec<[f32; 3]> = (0..EXTRA_JOINT_NAMES.len())
            .map(|j| [e[[0, j, 0]], e[[0, j, 1]], e[[0, j, 2]]])
            .collect();
        out["extra_joint_names"] = serde_json::json!(EXTRA_JOINT_NAMES);
        out["extra_pred_mm"] = serde_json::json!(ex);
    }
    println!(
        "{}",
        serde_json::to_string_pretty(&out).map_err(|e| CliError::Failed(e.to_string()))?
    );
    Ok(())
}
