//! The third version's parameters: how the labels are measured (`[measurement]`), with their
//! validation, and the keys the first and second versions do not serialise (so that their
//! parameter hashes and manifests stay what they were).

use super::SimParams;
use crate::sim::SimError;
use serde::{Deserialize, Serialize};

/// The error of `key`, for `msg`.
fn bad(key: &str, msg: String) -> Result<(), SimError> {
    Err(SimError::Param {
        key: key.to_string(),
        msg,
    })
}

/// How the labels (the 10 markers) are measured (docs/simulator.md "The third version"). Every
/// field's 0 turns its source off; all 0 (the default) gives the exact markers of the first and
/// second versions, and is then left out of the serialisation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeasurementParams {
    /// Standard deviation of each marker's offset from its landmark, per axis of the limb's
    /// frame, drawn once per participant and session (m).
    pub placement_sd_m: f64,
    /// Soft-tissue artefact: the marker slides over the bone by this much per radian its
    /// segment has turned from the rest pose, in a direction drawn per session (m/rad).
    pub sta_m_per_rad: f64,
    /// Registration of the motion-capture frame to the mat, once per session: standard
    /// deviation of the translation per axis (m) and of the rotation about each axis (deg).
    pub registration_shift_sd_m: f64,
    pub registration_rot_sd_deg: f64,
    /// Radius over which the mat bends at the hinge (m): labels beyond the bend are measured
    /// in the sharp-fold grid frame, off by the difference of the two path lengths.
    pub hinge_radius_m: f64,
    /// Pairing: each image takes the latest marker reading, older by a delay uniform in
    /// [0, `pairing_lag_max_s`] (one motion-capture period) plus `transport_delay_s` (s).
    pub pairing_lag_max_s: f64,
    pub transport_delay_s: f64,
    /// The mat scans its rows one after another over this time, row 0 first, the image
    /// stamped at the end of the scan (s).
    pub scan_s: f64,
    /// Label faults: the probability per frame that one starts, and its length in frames
    /// (uniform in [`fault_min_frames`, `fault_max_frames`]). A fault swaps a left/right
    /// marker pair with probability `swap_share`, else holds one marker at its last value.
    pub fault_rate_per_frame: f64,
    pub fault_min_frames: usize,
    pub fault_max_frames: usize,
    pub swap_share: f64,
}

impl MeasurementParams {
    /// All sources off (the first and second versions): the labels are the exact markers.
    pub fn is_off(&self) -> bool {
        *self == MeasurementParams::default()
    }

    /// The third version's values (docs/simulator.md "The third version" gives the source of
    /// each).
    pub fn paper_v3() -> MeasurementParams {
        MeasurementParams {
            placement_sd_m: 0.01,
            sta_m_per_rad: 0.01,
            registration_shift_sd_m: 0.005,
            registration_rot_sd_deg: 0.5,
            hinge_radius_m: 0.1,
            pairing_lag_max_s: 0.01,
            transport_delay_s: 0.01,
            scan_s: 1.0 / 7.0,
            fault_rate_per_frame: 0.005,
            fault_min_frames: 2,
            fault_max_frames: 6,
            swap_share: 0.5,
        }
    }
}

/// `false`: serde's `skip_serializing_if` for a flag that is off by default.
pub(crate) fn is_false(b: &bool) -> bool {
    !*b
}

/// `0.0`: serde's `skip_serializing_if` for a quantity that is off at 0.
pub(crate) fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl SimParams {
    /// [`SimParams::to_table`] plus the third version's keys that are left out at their off
    /// values: the table an override is merged into, so that every key can be set from any
    /// preset.
    pub(super) fn full_table(&self) -> Result<toml::Table, SimError> {
        let mut t = self.to_table()?;
        let off = |e: toml::ser::Error| SimError::Param {
            key: "measurement".into(),
            msg: e.to_string(),
        };
        if !t.contains_key("measurement") {
            let m = toml::Table::try_from(MeasurementParams::default()).map_err(off)?;
            t.insert("measurement".into(), toml::Value::Table(m));
        }
        for (table, key, value) in [
            ("sensor", "hysteresis", toml::Value::Float(0.0)),
            ("sensor", "hysteresis_tau_s", toml::Value::Float(0.0)),
            ("participants", "span_ranges", toml::Value::Boolean(false)),
        ] {
            if let Some(toml::Value::Table(sub)) = t.get_mut(table) {
                sub.entry(key).or_insert(value);
            }
        }
        Ok(t)
    }
}

/// The third version's keys: finite, within their ranges, named by key.
pub(super) fn validate_v3(p: &SimParams) -> Result<(), SimError> {
    let m = &p.measurement;
    let within = |key: &str, v: f64, lo: f64, hi: f64, unit: &str| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(())
        } else {
            bad(key, format!("must be within {lo}–{hi}{unit}, got {v}"))
        }
    };
    within(
        "measurement.placement_sd_m",
        m.placement_sd_m,
        0.0,
        0.1,
        " m",
    )?;
    within(
        "measurement.sta_m_per_rad",
        m.sta_m_per_rad,
        0.0,
        0.05,
        " m/rad",
    )?;
    within(
        "measurement.registration_shift_sd_m",
        m.registration_shift_sd_m,
        0.0,
        0.1,
        " m",
    )?;
    within(
        "measurement.registration_rot_sd_deg",
        m.registration_rot_sd_deg,
        0.0,
        10.0,
        " degrees",
    )?;
    within(
        "measurement.hinge_radius_m",
        m.hinge_radius_m,
        0.0,
        0.5,
        " m",
    )?;
    within(
        "measurement.pairing_lag_max_s",
        m.pairing_lag_max_s,
        0.0,
        1.0,
        " s",
    )?;
    within(
        "measurement.transport_delay_s",
        m.transport_delay_s,
        0.0,
        1.0,
        " s",
    )?;
    // A scan longer than the frame period would overlap the next image.
    let period = 1.0 / p.motion.rate_hz;
    within(
        "measurement.scan_s",
        m.scan_s,
        0.0,
        period + 1e-9,
        " s (one frame period)",
    )?;
    within(
        "measurement.fault_rate_per_frame",
        m.fault_rate_per_frame,
        0.0,
        0.5,
        "",
    )?;
    within("measurement.swap_share", m.swap_share, 0.0, 1.0, "")?;
    if m.fault_rate_per_frame > 0.0
        && !((1..=m.fault_max_frames).contains(&m.fault_min_frames) && m.fault_max_frames <= 1000)
    {
        return bad(
            "measurement.fault_min_frames",
            format!(
                "faults need 1 ≤ fault_min_frames ≤ fault_max_frames ≤ 1000, got {} and {}",
                m.fault_min_frames, m.fault_max_frames
            ),
        );
    }
    let s = &p.sensor;
    within("sensor.hysteresis", s.hysteresis, 0.0, 0.5, "")?;
    within(
        "sensor.hysteresis_tau_s",
        s.hysteresis_tau_s,
        0.0,
        60.0,
        " s",
    )?;
    if s.hysteresis > 0.0 && s.hysteresis_tau_s == 0.0 {
        return bad(
            "sensor.hysteresis_tau_s",
            "must be positive when sensor.hysteresis is not 0".into(),
        );
    }
    Ok(())
}
