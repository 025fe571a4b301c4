//! `bedpose features <dataset> --participant N --kind hog|stack --out file.npy`: what a model
//! sees for every frame of one participant, un-augmented (the test-time input;
//! docs/original-code.md §3.2 steps 2–3, §6):
//! - `hog`: N × 3328 float64, HOG of the 2×-upsampled pressure (the baselines' features);
//! - `stack`: N × 3 × 128 × 54 float32, the ConvNets' input (pressure, Sobel magnitude, bed
//!   height in cm), on the paper's mat.

use super::CliError;
use bedpose::data::frames::FrameFilter;
use bedpose::data::{Dataset, Frames};
use bedpose::features::baseline::hog_set;
use bedpose::features::hog::HogParams;
use bedpose::features::preprocess::network_input;
use bedpose::models::NoProgress;
use ndarray_npy::WriteNpyExt;
use std::path::PathBuf;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// HOG features of the upsampled pressure (N × n_features, f64).
    Hog,
    /// The 3-channel network input (N × 3 × 2·rows × 2·cols, f32).
    Stack,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The dataset folder (from `bedpose simulate` or `bedpose import-original`).
    pub dataset: PathBuf,
    /// Participant id.
    #[arg(long)]
    pub participant: u32,
    #[arg(long, value_enum, default_value = "hog")]
    pub kind: Kind,
    /// Output `.npy` file (written atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Keep every n-th frame of the main set (the uncertainty sets are always kept whole).
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.stride == 0 {
        return Err(CliError::arg("--stride must be ≥ 1").into());
    }
    let ds = Dataset::load(&args.dataset)?;
    if ds.participant(args.participant).is_none() {
        let ids: Vec<String> = ds.participants.iter().map(|p| p.id.to_string()).collect();
        return Err(CliError::arg(format!(
            "{}: participant {} is not in the dataset (it has {})",
            args.dataset.display(),
            args.participant,
            ids.join(", ")
        ))
        .into());
    }
    let filter = FrameFilter {
        stride: args.stride,
        ..FrameFilter::TEST
    };
    let frames = Frames::gather(&ds, &[args.participant], filter)?;
    let mat = &ds.manifest.mat;
    let mut bytes = Vec::new();
    let shape: Vec<usize> = match args.kind {
        Kind::Hog => {
            let set = hog_set(&frames, mat, &HogParams::default(), None, &NoProgress);
            set.x
                .write_npy(&mut bytes)
                .map_err(|e| CliError::failed("encoding npy", e))?;
            set.x.shape().to_vec()
        }
        Kind::Stack => {
            let st = network_input(&frames, mat);
            st.write_npy(&mut bytes)
                .map_err(|e| CliError::failed("encoding npy", e))?;
            st.shape().to_vec()
        }
    };
    bedpose::core::write_atomic(&args.out, &bytes)
        .map_err(|e| CliError::failed(args.out.display().to_string(), e))?;
    println!(
        "wrote {} {:?} to {}",
        if args.kind == Kind::Hog {
            "hog"
        } else {
            "stack"
        },
        shape,
        args.out.display()
    );
    Ok(())
}
