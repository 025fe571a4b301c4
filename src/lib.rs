//! bedpose: a reproducible benchmark and experiment harness for 3D human pose estimation from a
//! bed's pressure-mat image, reimplementing Clever et al., "3D Human Pose Estimation on a
//! Configurable Bed from a Pressure Image" (IROS 2018).
//!
//! The modules form layers. Each may use only the modules listed *below* it, never one above,
//! so data flows one way (from bottom to top):
//!
//! | layer      | owns                                                                          |
//! |------------|-------------------------------------------------------------------------------|
//! | `fuzz`     | fuzz targets: hostile bytes through each reader of outside data, with oracles |
//! | `runner`   | planning units and their hashes, the cache, locks, parallel runs, provenance  |
//! | `report`   | tables and figures from loaded results (never plans, never trains)            |
//! | `eval`     | per-joint error, MPJPE, participant-level inference, discard and threshold curves |
//! | `spec`     | the experiment schema, include, diagnostics, sweep expansion                  |
//! | `models`   | the model trait, the HOG baselines, the ConvNets                              |
//! | `features` | crop and upsample, Sobel, the bed-height channel, augmentations, HOG          |
//! | `sim`      | the simulated study                                                           |
//! | `results`  | a fold's output, the stored prediction table and unit record                  |
//! | `data`     | the dataset format, NPZ input and output, mat geometry, importers             |
//! | `core`     | atomic writes, hashing, seeds, did-you-mean, TOML merge, progress, pools      |
//!
//! The command line (clap, exit codes, progress bars) and the benchmarks' argument parsing live
//! in the binary (`src/main.rs`, `src/cli/`, `src/bench/`), never in the library.
//! `tests/architecture.rs` reads the sources and fails when a module uses one above it.
//! docs/architecture.md has the module map.

/// The declared order of the layers, bottom first; `tests/architecture.rs` checks it.
pub const LAYERS: [&str; 11] = [
    "core", "data", "results", "sim", "features", "models", "spec", "eval", "report", "runner",
    "fuzz",
];

pub mod core;
pub mod data;
pub mod eval;
pub mod features;
pub mod fuzz;
pub mod models;
pub mod report;
pub mod results;
pub mod runner;
pub mod sim;
pub mod spec;
