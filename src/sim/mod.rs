//! The simulated pressure-mat study (docs/simulator.md): a dataset of the original study's layout,
//! size and difficulty, made from physics rather than from noise.
//!
//! - [`params`]: every quantity as a documented parameter with its unit (`[simulate]` TOML).
//! - [`body`]: capsule bodies from height and weight (Winter's fractions), the skeleton with the
//!   DOFs the estimator lacks (wrist/ankle flexion, spine roll), markers on the body surface.
//! - [`bed`]: the two-plane configurable bed (head rest raised by β about the hinge).
//! - [`contact`]: Winkler mattress, per-segment equilibrium, load passed to the parent.
//! - [`sensor`]: area integration, crosstalk, hysteresis, noise, dead band (the display floor),
//!   quantisation, saturation (mmHg).
//! - [`measure`]: the third version's measured labels: marker placement and soft-tissue
//!   artefact, the session's registration, the hinge's bend, the pairing lag and the mat's scan,
//!   label faults.
//! - [`motion`]: the six patterns per side at 7 Hz and the uncertainty-test subsets.
//! - [`study`]: participants (11 M / 6 F, 1.57–1.83 m, 45–94 kg) and the parallel generation.
//!
//! Presets: `paper` (the second version of the study: the variation of real people on a real
//! mat, `SimParams::paper_v2`; also named `paper-v2`, same hash), `paper-v1` (the first version,
//! kept for comparison; its data are byte for byte what the first generator wrote) and
//! `paper-v3` (the third version: the second plus labels that are measured rather than known,
//! a cohort spanning the paper's ranges, the mat's display floor and hysteresis;
//! `SimParams::paper_v3`) have ids 2–8 (design, 1670 frames each) and 9–18 (cross-validation, 1720
//! main-set frames each plus the 50 leg-in-air and 50 leg-on-mat frames of the uncertainty test,
//! subsets 1 and 2): 28,890 main-set frames, 29,890 in all. `tiny` (tests; the second version's physics) has ids 2–3 (design,
//! 38 frames) and 4–6 (cross-validation, 46 frames), with every motion, both postures and both
//! uncertainty subsets; `tiny-v3` is the same with the third version.
//!
//! Units: metres, kilograms, newtons, pascals inside; the images are in sensor units
//! (mmHg × `units_per_mmhg`, 0–saturation). Coordinates: the original dataset's padded mat frame
//! (x toward the participant's left, y toward the head, z up; see [`bed`]).

pub mod bed;
pub mod body;
pub mod contact;
pub mod measure;
pub mod motion;
pub mod params;
pub mod sensor;
pub mod study;
#[cfg(test)]
mod tests;

pub use params::SimParams;

use crate::data::{Dataset, Manifest, ParticipantData};
use std::path::Path;

/// Version of the generator: bump it whenever the same parameters would give other data, so
/// that cached `data/sim-<hash>/` folders are not reused. Part of [`SimParams::hash`].
pub const GENERATOR_VERSION: &str = "bedpose-sim 2";

/// Errors of the simulator: a bad parameter (named by its key) or a failure to write.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("[simulate] key `{key}`: {msg}")]
    Param { key: String, msg: String },
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
}

impl SimError {
    pub fn is_input(&self) -> bool {
        match self {
            Self::Param { .. } => true,
            Self::Data(e) => e.is_input(),
        }
    }
}

impl SimParams {
    /// The simulator's parameters back from a manifest's `params` table (the extra keys the
    /// simulator adds there are dropped).
    pub fn from_manifest_params(t: &toml::Table) -> Result<SimParams, SimError> {
        let mut t = t.clone();
        for k in ["joints_true_names", "segment_names", "params_hash"] {
            t.remove(k);
        }
        let p: SimParams = toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| SimError::Param {
                key: String::new(),
                msg: e.message().to_string(),
            })?;
        Ok(p)
    }
}

/// Simulate the study of `p`: its manifest (source "preset <name>"; checksums are filled in by
/// `Dataset::write`) and the participants' data.
pub fn simulate(p: &SimParams) -> Result<(Manifest, Vec<ParticipantData>), SimError> {
    simulate_with_progress(p, &|_| {})
}

/// [`simulate`] with a progress callback (called with the number of frames finished since its
/// last call, from any thread).
pub fn simulate_with_progress(
    p: &SimParams,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(Manifest, Vec<ParticipantData>), SimError> {
    let (who, data) = study::simulate_study(p, progress)?;
    let mut m = study::manifest(p, &who, &format!("preset {}", p.preset))?;
    for (info, d) in m.participants.iter_mut().zip(&data) {
        info.frames = d.n_frames();
    }
    Ok((m, data))
}

/// Make sure `out` holds the study of `p` and load it. A folder whose manifest records the same
/// parameter hash is loaded as it is; otherwise the study is simulated and written atomically
/// (a temporary sibling folder renamed into place, replacing what was there).
pub fn materialise(p: &SimParams, out: &Path) -> Result<Dataset, SimError> {
    let hash = p.hash();
    if out.join("manifest.toml").is_file() {
        if let Ok(m) = Manifest::read(out) {
            if m.params.get("params_hash").and_then(|v| v.as_str()) == Some(hash.as_str()) {
                return Ok(Dataset::load(out)?);
            }
        }
    }
    let (m, data) = simulate(p)?;
    Dataset::write(out, &m, &data, true)?;
    Ok(Dataset::load(out)?)
}
