//! `bedpose import-slp <folder> --out <dataset> [--resample paper] [--joints-3d <folder>]
//! [--force]`: read the SLP pressure dataset in its distributed layout and write the project's
//! dataset format. See `bedpose::data::import_slp` for the mapping and docs/slp.md.

use bedpose::data::import_slp::{self, Resample, SlpOptions};
use std::path::PathBuf;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Grid {
    /// SLP's own 192×84 mat at 1.02 cm.
    Native,
    /// The paper's 64×27 mat at 2.86 cm, area-weighted (force-conserving over the covered part).
    Paper,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unit {
    Mm,
    M,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The SLP `danaLab` folder, or the folder that holds it.
    pub folder: PathBuf,
    /// The dataset folder to write (e.g. data/slp).
    #[arg(long)]
    pub out: PathBuf,
    /// The grid to write the pressure on.
    #[arg(long, value_enum, default_value = "native")]
    pub resample: Grid,
    /// 3D joints, `<folder>/<subject>/<cover>/<pose>_gt_jtr.npy` (24 SMPL joints × 3, e.g.
    /// BodyMAP's released ground truth, in BodyPressure's mat frame of 1 cm per SLP pixel);
    /// without it the labels are SLP's 2D joints.
    #[arg(long, value_name = "FOLDER")]
    pub joints_3d: Option<PathBuf>,
    /// Unit of the 3D joint files.
    #[arg(long, value_enum, default_value = "mm")]
    pub joints_3d_unit: Unit,
    /// Replace an existing dataset at --out (by renames: a kill leaves the old or the new one;
    /// refused when the source lies inside --out).
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut log = |line: &str| eprintln!("{line}");
    let mut stage = super::import_original::stage_hook();
    let opts = SlpOptions {
        resample: match args.resample {
            Grid::Native => Resample::Native,
            Grid::Paper => Resample::Paper,
        },
        joints_3d: args.joints_3d.clone(),
        joints_3d_unit_m: match args.joints_3d_unit {
            Unit::Mm => 0.001,
            Unit::M => 1.0,
        },
    };
    let imp = import_slp::import_with_stages(
        &args.folder,
        &args.out,
        args.force,
        &opts,
        &mut log,
        &mut stage,
    )?;
    for w in &imp.warnings {
        eprintln!("warning: {w}");
    }
    let m = &imp.manifest;
    let frames: usize = m.participants.iter().map(|p| p.frames).sum();
    println!(
        "imported {} participants, {frames} frames (uncover {}, cover1 {}, cover2 {}) into {}",
        m.participants.len(),
        imp.frames_per_cover[0],
        imp.frames_per_cover[1],
        imp.frames_per_cover[2],
        args.out.display()
    );
    println!(
        "  mat {}×{} at {} m; labels {}D through {}",
        m.mat.rows,
        m.mat.cols,
        m.mat.pitch_m,
        m.label_dims(),
        m.joint_map().unwrap_or("-")
    );
    Ok(())
}
