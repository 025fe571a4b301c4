//! bedpose: a reproducible benchmark and experiment harness for 3D human pose estimation from a
//! bed's pressure-mat image, reimplementing Clever et al., "3D Human Pose Estimation on a
//! Configurable Bed from a Pressure Image" (IROS 2018).
//!
//! Data flows one way: `sim`/`data` → `features` → `models` (behind `runner`) → `runner::store`
//! (Parquet + JSON per fold) → `eval` → `report`.

pub mod cli;
pub mod data;
pub mod eval;
pub mod features;
pub mod models;
pub mod report;
pub mod runner;
pub mod seed;
pub mod sim;
pub mod spec;
