//! How hard a dataset is, and how much like a real mat it looks (docs/simulator.md "Realism
//! diagnostics"): computed the same way from any dataset, simulated or recorded, so that a
//! simulated study can be held against the recorded one.
//!
//! All on the main set. Pressure measures on supine frames (head rest flat), regions located from
//! the paper's markers (so the rules are the same for any dataset with them):
//! - head: within 8 cm of the head marker on the mat plane;
//! - upper back (scapulae): within 12 cm of the chest marker;
//! - sacrum: within 8 cm of the point 47 % of the way from the chest marker to the knees' midpoint
//!   (where the sacrum lies for adult proportions);
//! - heels: within 8 cm of each ankle marker (the marker sits on the ankle's outer side).
//!
//! Pose measures on the cross-validation participants' main frames (all participants when the
//! dataset names no roles), in the 10 markers' coordinates:
//! - oracle nearest neighbour: for each frame (every `query_stride`-th), the frame of another
//!   participant nearest in the 30 coordinates; its mean per-marker distance (mm). A study whose
//!   nearest other-person pose is close rewards memorising over generalising.
//! - mean pose: each participant's frames against the mean pose (per posture) of the others (mm).
//!
//! Label noise, where the dataset stores the exact markers beside the measured ones (the
//! simulator's third version): per marker, the mean distance of the label from the exact
//! landmark over the main set (the floor no estimator can beat), on frames where the marker
//! is still and where it moves, and their difference (what the pairing lag and the mat's scan
//! add while a limb moves); and the share of faulty labels.

use crate::data::{Dataset, Posture, Role, Subset, MARKER_NAMES, N_MARKERS};
use rayon::prelude::*;
use serde::Serialize;
use std::fmt::Write as _;

/// The region names, in the order of [`Realism::regions`].
pub const REGION_NAMES: [&str; 5] = ["head", "upper back", "sacrum", "heels", "elsewhere"];

/// Pressure in one region over the supine frames (sensor units).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RegionStats {
    pub name: String,
    /// Mean over frames of the region's highest taxel.
    pub mean_peak: f64,
    /// Highest taxel of the region over all frames.
    pub max_peak: f64,
    /// Mean of the region's loaded (non-zero) taxels.
    pub mean_loaded: f64,
    /// Share of all ceiling taxels (of all supine frames) that lie in this region.
    pub ceiling_share: f64,
}

/// One participant's placement and contact.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ParticipantRealism {
    pub id: u32,
    pub weight_kg: f64,
    /// Mean chest-marker position over supine frames (m, mat frame).
    pub chest_x_m: f64,
    pub chest_y_m: f64,
    /// Mean loaded area of a supine frame (m²).
    pub contact_area_m2: f64,
    /// Oracle nearest-neighbour distance (mm) of this participant's frames, when computed.
    pub oracle_nn_mm: Option<f64>,
    /// Mean-pose error (mm) of this participant's frames, when computed.
    pub mean_pose_mm: Option<f64>,
}

/// The diagnostics of one dataset.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Realism {
    /// What the dataset is (manifest source).
    pub source: String,
    pub saturation: f64,
    pub supine_frames: usize,
    /// Share of supine frames with at least one ceiling taxel.
    pub saturated_frame_share: f64,
    /// Ceiling taxels among the loaded taxels of supine frames.
    pub saturated_taxel_share: f64,
    /// Mean and maximum over supine frames of the frame's peak.
    pub mean_frame_peak: f64,
    pub max_frame_peak: f64,
    /// Empty when the dataset has no paper markers to locate them.
    pub regions: Vec<RegionStats>,
    pub participants: Vec<ParticipantRealism>,
    /// Spread across participants of the mean chest position (mm, standard deviation and range).
    pub lateral_sd_mm: f64,
    pub lateral_range_mm: f64,
    pub longitudinal_sd_mm: f64,
    pub longitudinal_range_mm: f64,
    /// Least-squares slope of contact area on weight (m² per 10 kg) and Pearson's r.
    pub area_per_10kg_m2: Option<f64>,
    pub area_weight_r: Option<f64>,
    /// Mean over the queried frames (mm).
    pub oracle_nn_mm: Option<f64>,
    pub mean_pose_mm: Option<f64>,
    pub query_stride: usize,
    /// Only for datasets that store the exact markers (left out of the JSON otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label_noise: Option<LabelNoise>,
}

/// How far the labels lie from the exact landmarks (main set; per marker, paper order; mm).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct LabelNoise {
    pub frames: usize,
    /// Mean distance of the label from the exact landmark, all frames.
    pub floor_mm: Vec<f64>,
    /// The same over frames where the exact marker is still, and where it moves (more than
    /// [`MOVING_M_PER_FRAME`] since the previous frame of the same motion).
    pub still_mm: Vec<Option<f64>>,
    pub moving_mm: Vec<Option<f64>>,
    /// Moving minus still: the timing's share (pairing lag and scan) of the noise.
    pub timing_mm: Vec<Option<f64>>,
    /// Share of the labels with a fault (swapped or held).
    pub fault_share: f64,
}

/// A marker moving more than this between frames (m) is "moving": 5 mm a frame is 35 mm/s at
/// 7 Hz, well above the trunk's sway.
pub const MOVING_M_PER_FRAME: f64 = 0.005;

/// The label noise of a dataset with `markers_exact`; `None` without.
pub fn label_noise(ds: &Dataset) -> Option<LabelNoise> {
    let dist = |a: ndarray::ArrayView1<f32>, b: ndarray::ArrayView1<f32>| {
        a.iter()
            .zip(b.iter())
            .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    // Sums and counts: all, still, moving.
    let mut acc = [[(0.0f64, 0usize); 3]; N_MARKERS];
    let (mut frames, mut faulty) = (0usize, 0usize);
    for p in &ds.participants {
        let Some(ex) = &p.markers_exact else {
            continue;
        };
        for f in 0..p.n_frames() {
            if p.subset[f] != Subset::Main as u8 {
                continue;
            }
            frames += 1;
            let same_run =
                f > 0 && p.motion[f - 1] == p.motion[f] && p.subset[f - 1] == p.subset[f];
            for (k, a) in acc.iter_mut().enumerate() {
                let d = 1000.0
                    * dist(
                        p.markers.slice(ndarray::s![f, k, ..]),
                        ex.slice(ndarray::s![f, k, ..]),
                    );
                let moved = same_run
                    && dist(
                        ex.slice(ndarray::s![f, k, ..]),
                        ex.slice(ndarray::s![f - 1, k, ..]),
                    ) > MOVING_M_PER_FRAME;
                for i in [0, if moved { 2 } else { 1 }] {
                    a[i].0 += d;
                    a[i].1 += 1;
                }
            }
            if let Some(codes) = &p.label_fault {
                faulty += codes.row(f).iter().filter(|c| **c != 0).count();
            }
        }
    }
    if frames == 0 {
        return None;
    }
    let mean = |(s, n): (f64, usize)| (n > 0).then(|| s / n as f64);
    let still: Vec<Option<f64>> = acc.iter().map(|a| mean(a[1])).collect();
    let moving: Vec<Option<f64>> = acc.iter().map(|a| mean(a[2])).collect();
    Some(LabelNoise {
        frames,
        floor_mm: acc.iter().map(|a| mean(a[0]).unwrap_or(0.0)).collect(),
        timing_mm: still
            .iter()
            .zip(&moving)
            .map(|(s, m)| s.zip(*m).map(|(s, m)| m - s))
            .collect(),
        still_mm: still,
        moving_mm: moving,
        fault_share: faulty as f64 / (frames * N_MARKERS) as f64,
    })
}

const HEAD: usize = 0;
const CHEST: usize = 1;
const KNEES: [usize; 2] = [6, 7];
const ANKLES: [usize; 2] = [8, 9];

/// Sample standard deviation and range; (0, 0) for fewer than two values.
fn sd_and_range(v: &[f64]) -> (f64, f64) {
    if v.len() < 2 {
        return (0.0, 0.0);
    }
    let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    (super::stats::std_sample(v), hi - lo)
}

/// The regions' centres and radii on the mat plane, (region, x, y, radius) in metres, from one
/// frame's markers (`mk(marker, axis)`, metres); the heels have one disc per ankle.
fn region_centres(mk: impl Fn(usize, usize) -> f64) -> Vec<(usize, f64, f64, f64)> {
    let knee = (
        0.5 * (mk(KNEES[0], 0) + mk(KNEES[1], 0)),
        0.5 * (mk(KNEES[0], 1) + mk(KNEES[1], 1)),
    );
    let sac = (
        mk(CHEST, 0) + 0.47 * (knee.0 - mk(CHEST, 0)),
        mk(CHEST, 1) + 0.47 * (knee.1 - mk(CHEST, 1)),
    );
    vec![
        (0, mk(HEAD, 0), mk(HEAD, 1), 0.08),
        (1, mk(CHEST, 0), mk(CHEST, 1), 0.12),
        (2, sac.0, sac.1, 0.08),
        (3, mk(ANKLES[0], 0), mk(ANKLES[0], 1), 0.08),
        (3, mk(ANKLES[1], 0), mk(ANKLES[1], 1), 0.08),
    ]
}

/// Least-squares slope of the second coordinate on the first, per 10 units of the first, and
/// Pearson's r, over (weight, area) pairs; `None` for fewer than three pairs or no spread.
fn slope_and_r(pairs: &[(f64, f64)]) -> (Option<f64>, Option<f64>) {
    if pairs.len() < 3 {
        return (None, None);
    }
    let n = pairs.len() as f64;
    let mx = pairs.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pairs.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pairs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = pairs.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx > 0.0 && syy > 0.0 {
        (Some(10.0 * sxy / sxx), Some(sxy / (sxx * syy).sqrt()))
    } else {
        (None, None)
    }
}

/// Compute the diagnostics of `ds`; the pose measures query every `query_stride`-th frame
/// (0 skips them).
pub fn diagnose(ds: &Dataset, query_stride: usize) -> Realism {
    let m = &ds.manifest;
    let g = &m.mat;
    let sat = g.saturation as f64;
    let paper_markers = m.joint_map().is_none() && m.label_dims() == 3;
    let (rows, cols) = (g.rows, g.cols);
    let taxel_xy: Vec<(f64, f64)> = (0..rows * cols)
        .map(|i| (g.col_to_x((i % cols) as f64), g.row_to_y((i / cols) as f64)))
        .collect();
    let mut peaks = Vec::new();
    let mut sat_frames = 0usize;
    let (mut loaded, mut ceiling) = (0usize, 0usize);
    let nreg = REGION_NAMES.len();
    let mut reg_peak_sum = vec![0.0; nreg];
    let mut reg_peak_max = vec![0.0f64; nreg];
    let mut reg_load_sum = vec![0.0; nreg];
    let mut reg_load_n = vec![0usize; nreg];
    let mut reg_ceiling = vec![0usize; nreg];
    let mut who = Vec::new();
    for p in &ds.participants {
        let info = m.participant(p.id);
        let (mut cx, mut cy, mut area, mut nf) = (0.0, 0.0, 0.0, 0usize);
        for f in 0..p.n_frames() {
            if p.subset[f] != Subset::Main as u8 || p.posture[f] != Posture::Supine as u8 {
                continue;
            }
            let img = p.pressure.index_axis(ndarray::Axis(0), f);
            let Some(img) = img.as_slice() else { continue };
            let mk = |k: usize, d: usize| p.markers[[f, k, d]] as f64;
            nf += 1;
            cx += mk(CHEST, 0);
            cy += mk(CHEST, 1);
            let mut peak = 0.0f64;
            let mut n_loaded = 0usize;
            let mut any_sat = false;
            // Region centres and radii on the mat plane.
            let centres = if paper_markers {
                region_centres(mk)
            } else {
                Vec::new()
            };
            let mut rpeak = vec![0.0f64; nreg];
            for (i, &v) in img.iter().enumerate() {
                let v = v as f64;
                if v <= 0.0 {
                    continue;
                }
                n_loaded += 1;
                peak = peak.max(v);
                let is_sat = v >= sat;
                if is_sat {
                    ceiling += 1;
                    any_sat = true;
                }
                if paper_markers {
                    let (x, y) = taxel_xy[i];
                    let r = centres
                        .iter()
                        .find(|(_, a, b, rad)| (x - a).powi(2) + (y - b).powi(2) <= rad * rad)
                        .map(|c| c.0)
                        .unwrap_or(nreg - 1);
                    rpeak[r] = rpeak[r].max(v);
                    reg_load_sum[r] += v;
                    reg_load_n[r] += 1;
                    if is_sat {
                        reg_ceiling[r] += 1;
                    }
                }
            }
            for r in 0..nreg {
                reg_peak_sum[r] += rpeak[r];
                reg_peak_max[r] = reg_peak_max[r].max(rpeak[r]);
            }
            loaded += n_loaded;
            area += n_loaded as f64 * g.pitch_m * g.pitch_m;
            peaks.push(peak);
            sat_frames += any_sat as usize;
        }
        let nfd = nf.max(1) as f64;
        who.push(ParticipantRealism {
            id: p.id,
            weight_kg: info.map(|i| i.weight_kg).unwrap_or(0.0),
            chest_x_m: cx / nfd,
            chest_y_m: cy / nfd,
            contact_area_m2: area / nfd,
            oracle_nn_mm: None,
            mean_pose_mm: None,
        });
    }
    let n_sup = peaks.len();
    let nsf = n_sup.max(1) as f64;
    let regions = if paper_markers {
        (0..nreg)
            .map(|r| RegionStats {
                name: REGION_NAMES[r].to_string(),
                mean_peak: reg_peak_sum[r] / nsf,
                max_peak: reg_peak_max[r],
                mean_loaded: reg_load_sum[r] / reg_load_n[r].max(1) as f64,
                ceiling_share: reg_ceiling[r] as f64 / ceiling.max(1) as f64,
            })
            .collect()
    } else {
        Vec::new()
    };
    let xs: Vec<f64> = who.iter().map(|w| w.chest_x_m * 1000.0).collect();
    let ys: Vec<f64> = who.iter().map(|w| w.chest_y_m * 1000.0).collect();
    let (lat_sd, lat_range) = sd_and_range(&xs);
    let (lon_sd, lon_range) = sd_and_range(&ys);
    // Contact area against weight, where the weights are known.
    let pairs: Vec<(f64, f64)> = who
        .iter()
        .filter(|w| w.weight_kg > 0.0 && w.contact_area_m2 > 0.0)
        .map(|w| (w.weight_kg, w.contact_area_m2))
        .collect();
    let (slope, r) = slope_and_r(&pairs);
    let mut out = Realism {
        source: m.source.clone(),
        saturation: sat,
        supine_frames: n_sup,
        saturated_frame_share: sat_frames as f64 / nsf,
        saturated_taxel_share: ceiling as f64 / loaded.max(1) as f64,
        mean_frame_peak: peaks.iter().sum::<f64>() / nsf,
        max_frame_peak: peaks.iter().cloned().fold(0.0, f64::max),
        regions,
        participants: who,
        lateral_sd_mm: lat_sd,
        lateral_range_mm: lat_range,
        longitudinal_sd_mm: lon_sd,
        longitudinal_range_mm: lon_range,
        area_per_10kg_m2: slope,
        area_weight_r: r,
        oracle_nn_mm: None,
        mean_pose_mm: None,
        query_stride,
        label_noise: label_noise(ds),
    };
    if query_stride > 0 {
        pose_measures(ds, query_stride, &mut out);
    }
    out
}

/// The main-set poses of the participants the pose measures use: (id, posture, 30 coordinates).
fn poses(ds: &Dataset) -> Vec<(u32, u8, [f32; 3 * N_MARKERS])> {
    let has_roles = ds.manifest.participants.iter().any(|p| p.role == Role::Cv);
    let mut out = Vec::new();
    for p in &ds.participants {
        let cv = ds
            .manifest
            .participant(p.id)
            .is_some_and(|i| i.role == Role::Cv);
        if has_roles && !cv {
            continue;
        }
        let dims = p.markers.shape()[2].min(3);
        let nm = p.markers.shape()[1].min(N_MARKERS);
        for f in 0..p.n_frames() {
            if p.subset[f] != Subset::Main as u8 {
                continue;
            }
            let mut v = [0.0f32; 3 * N_MARKERS];
            for k in 0..nm {
                for d in 0..dims {
                    v[3 * k + d] = p.markers[[f, k, d]];
                }
            }
            out.push((p.id, p.posture[f], v));
        }
    }
    out
}

fn mean_marker_mm(a: &[f32; 3 * N_MARKERS], b: &[f32; 3 * N_MARKERS]) -> f64 {
    (0..N_MARKERS)
        .map(|k| {
            let d: f32 = (0..3).map(|j| (a[3 * k + j] - b[3 * k + j]).powi(2)).sum();
            d.sqrt() as f64
        })
        .sum::<f64>()
        / N_MARKERS as f64
        * 1000.0
}

fn pose_measures(ds: &Dataset, stride: usize, out: &mut Realism) {
    let all = poses(ds);
    if all.is_empty() {
        return;
    }
    let queries: Vec<usize> = (0..all.len()).step_by(stride).collect();
    // Oracle nearest neighbour among the other participants' frames (squared distance in the 30
    // coordinates picks it; its mean per-marker distance is reported).
    let nn: Vec<(u32, f64)> = queries
        .par_iter()
        .filter_map(|&q| {
            let (id, _, a) = &all[q];
            let mut best = (f32::INFINITY, usize::MAX);
            for (j, (jd, _, b)) in all.iter().enumerate() {
                if jd == id {
                    continue;
                }
                let d: f32 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
                if d < best.0 {
                    best = (d, j);
                }
            }
            (best.1 != usize::MAX).then(|| (*id, mean_marker_mm(a, &all[best.1].2)))
        })
        .collect();
    // Mean pose of the others, per posture.
    let ids: Vec<u32> = {
        let mut v: Vec<u32> = all.iter().map(|p| p.0).collect();
        v.dedup();
        v
    };
    let mut mp_all = Vec::new();
    for &id in &ids {
        let mut means = Vec::new();
        for posture in [0u8, 1u8] {
            let others: Vec<&[f32; 30]> = all
                .iter()
                .filter(|p| p.0 != id && p.1 == posture)
                .map(|p| &p.2)
                .collect();
            let mut m = [0.0f32; 30];
            if !others.is_empty() {
                for o in &others {
                    for k in 0..30 {
                        m[k] += o[k] / others.len() as f32;
                    }
                }
            }
            means.push((!others.is_empty()).then_some(m));
        }
        let errs: Vec<f64> = all
            .iter()
            .filter(|p| p.0 == id)
            .filter_map(|p| {
                means
                    .get(p.1 as usize)
                    .and_then(|m| m.as_ref())
                    .map(|m| mean_marker_mm(&p.2, m))
            })
            .collect();
        mp_all.extend(errs.iter().map(|e| (id, *e)));
    }
    let mean_of = |v: &[(u32, f64)], id: Option<u32>| -> Option<f64> {
        let xs: Vec<f64> = v
            .iter()
            .filter(|x| id.is_none_or(|i| x.0 == i))
            .map(|x| x.1)
            .collect();
        (!xs.is_empty()).then(|| super::stats::mean(&xs))
    };
    out.oracle_nn_mm = mean_of(&nn, None);
    out.mean_pose_mm = mean_of(&mp_all, None);
    for w in &mut out.participants {
        w.oracle_nn_mm = mean_of(&nn, Some(w.id));
        w.mean_pose_mm = mean_of(&mp_all, Some(w.id));
    }
}

impl Realism {
    /// A Markdown section (tables of the measures and of the participants).
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let f = |v: Option<f64>, d: usize| match v {
            Some(x) => format!("{x:.d$}"),
            None => "–".into(),
        };
        let _ = writeln!(s, "Dataset: {}. Computed from the dataset itself, as `bedpose inspect --diagnostics` does (main set; pressure on {} supine frames, ceiling {}).\n", self.source, self.supine_frames, self.saturation);
        let _ = writeln!(s, "| Measure | Value |\n|---|---|");
        let _ = writeln!(
            s,
            "| Supine frames with a ceiling taxel | {:.1} % |",
            100.0 * self.saturated_frame_share
        );
        let _ = writeln!(
            s,
            "| Ceiling taxels among loaded taxels | {:.3} % |",
            100.0 * self.saturated_taxel_share
        );
        let _ = writeln!(
            s,
            "| Frame peak, mean / max | {:.1} / {:.1} |",
            self.mean_frame_peak, self.max_frame_peak
        );
        let _ = writeln!(
            s,
            "| Placement across participants, lateral sd / range (mm) | {:.1} / {:.1} |",
            self.lateral_sd_mm, self.lateral_range_mm
        );
        let _ = writeln!(
            s,
            "| Placement across participants, longitudinal sd / range (mm) | {:.1} / {:.1} |",
            self.longitudinal_sd_mm, self.longitudinal_range_mm
        );
        let _ = writeln!(
            s,
            "| Contact area per 10 kg of weight (m²), Pearson r | {} , {} |",
            f(self.area_per_10kg_m2, 4),
            f(self.area_weight_r, 2)
        );
        let _ = writeln!(
            s,
            "| Oracle nearest other-participant pose (mm, {}) | {} |",
            every(self.query_stride),
            f(self.oracle_nn_mm, 1)
        );
        let _ = writeln!(
            s,
            "| Mean pose of the other participants (mm) | {} |",
            f(self.mean_pose_mm, 1)
        );
        if !self.regions.is_empty() {
            let _ = writeln!(s, "\n| Region (supine) | Mean peak | Max | Mean loaded taxel | Share of ceiling taxels |\n|---|---|---|---|---|");
            for r in &self.regions {
                let _ = writeln!(
                    s,
                    "| {} | {:.1} | {:.0} | {:.1} | {:.1} % |",
                    r.name,
                    r.mean_peak,
                    r.max_peak,
                    r.mean_loaded,
                    100.0 * r.ceiling_share
                );
            }
        }
        if let Some(l) = &self.label_noise {
            let _ = writeln!(s, "\nLabel noise: measured labels against the exact landmarks the dataset stores ({} main-set frames; {:.2} % of the labels faulty). Moving: the exact marker moved more than {} mm since the previous frame; moving − still is what the timing adds.\n\n| Marker | Label − landmark (mm) | Still | Moving | Moving − still |\n|---|---|---|---|---|", l.frames, 100.0 * l.fault_share, 1000.0 * MOVING_M_PER_FRAME);
            for (k, name) in MARKER_NAMES.iter().enumerate() {
                let _ = writeln!(
                    s,
                    "| {name} | {:.1} | {} | {} | {} |",
                    l.floor_mm[k],
                    f(l.still_mm[k], 1),
                    f(l.moving_mm[k], 1),
                    f(l.timing_mm[k], 1)
                );
            }
        }
        let _ = writeln!(s, "\n| Participant | Weight (kg) | Chest x, y (m) | Contact area (m²) | Oracle NN (mm) | Mean pose (mm) |\n|---|---|---|---|---|---|");
        for w in &self.participants {
            let _ = writeln!(
                s,
                "| {} | {:.1} | {:.3}, {:.3} | {:.3} | {} | {} |",
                w.id,
                w.weight_kg,
                w.chest_x_m,
                w.chest_y_m,
                w.contact_area_m2,
                f(w.oracle_nn_mm, 1),
                f(w.mean_pose_mm, 1)
            );
        }
        s
    }
}

fn every(n: usize) -> String {
    match n {
        0 => "not computed".into(),
        1 => "every frame".into(),
        2 => "every 2nd frame".into(),
        3 => "every 3rd frame".into(),
        n => format!("every {n}th frame"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::SimParams;

    fn tiny() -> Dataset {
        simulated("tiny")
    }

    fn simulated(preset: &str) -> Dataset {
        let p = SimParams::preset(preset).unwrap();
        let (manifest, participants) = crate::sim::simulate(&p).unwrap();
        Dataset {
            root: std::path::PathBuf::from(preset),
            manifest,
            participants,
        }
    }

    #[test]
    fn label_noise_is_measured_where_the_exact_markers_are_stored() {
        let r = diagnose(&tiny(), 0);
        assert!(r.label_noise.is_none());
        assert!(!r.to_markdown().contains("Label noise"));
        assert!(!serde_json::to_string(&r).unwrap().contains("label_noise"));
        let mut ds = simulated("tiny-v3");
        let l = diagnose(&ds, 0).label_noise.unwrap();
        assert!(l.frames > 0);
        // Placement alone puts every label centimetres off its landmark.
        assert!(
            l.floor_mm.iter().all(|v| *v > 3.0 && *v < 150.0),
            "{:?}",
            l.floor_mm
        );
        // Labels equal to the exact markers: no noise, no faults.
        for p in &mut ds.participants {
            p.markers = p.markers_exact.clone().unwrap();
            p.label_fault = None;
        }
        let r = diagnose(&ds, 0);
        let l = r.label_noise.as_ref().unwrap();
        assert!(l.floor_mm.iter().all(|v| *v == 0.0) && l.fault_share == 0.0);
        assert!(r.to_markdown().contains("Label noise"));
    }

    #[test]
    fn oracle_finds_a_copied_person_and_measures_the_rest() {
        let mut ds = tiny();
        let r = diagnose(&ds, 1);
        assert!(r.supine_frames > 0);
        assert_eq!(r.regions.len(), REGION_NAMES.len());
        assert!(r.oracle_nn_mm.unwrap() > 1.0, "{:?}", r.oracle_nn_mm);
        assert!(r.mean_pose_mm.unwrap() > r.oracle_nn_mm.unwrap());
        assert!(r.lateral_sd_mm > 0.0 && r.mean_frame_peak > 0.0);
        let loaded: f64 = r.regions.iter().map(|g| g.mean_loaded).sum();
        assert!(loaded > 0.0);
        // Participant 5 moves exactly as participant 4: 4's nearest other pose is 0 mm away.
        let (i4, i5) = (
            ds.participants.iter().position(|p| p.id == 4).unwrap(),
            ds.participants.iter().position(|p| p.id == 5).unwrap(),
        );
        ds.participants[i5].markers = ds.participants[i4].markers.clone();
        ds.participants[i5].subset = ds.participants[i4].subset.clone();
        ds.participants[i5].posture = ds.participants[i4].posture.clone();
        let r = diagnose(&ds, 1);
        let p4 = r.participants.iter().find(|w| w.id == 4).unwrap();
        assert!(p4.oracle_nn_mm.unwrap() < 1e-6, "{:?}", p4.oracle_nn_mm);
        let p6 = r.participants.iter().find(|w| w.id == 6).unwrap();
        assert!(p6.oracle_nn_mm.unwrap() > 1.0);
        // Design participants take no part in the pose measures.
        assert!(r
            .participants
            .iter()
            .find(|w| w.id == 2)
            .unwrap()
            .oracle_nn_mm
            .is_none());
    }

    #[test]
    fn the_ceiling_is_counted_where_it_is() {
        let mut ds = tiny();
        let sat = ds.manifest.mat.saturation;
        // Put one ceiling taxel under the head marker of every supine main frame of participant 4.
        let g = ds.manifest.mat;
        for p in &mut ds.participants {
            p.pressure.mapv_inplace(|v| v.min(sat - 1.0));
        }
        let p = ds.participants.iter_mut().find(|p| p.id == 4).unwrap();
        let mut n = 0;
        for f in 0..p.n_frames() {
            if p.subset[f] != 0 || p.posture[f] != 0 {
                continue;
            }
            let c = g.x_to_col(p.markers[[f, 0, 0]] as f64).round() as usize;
            let r = g.y_to_row(p.markers[[f, 0, 1]] as f64).round() as usize;
            p.pressure[[f, r, c]] = sat;
            n += 1;
        }
        let r = diagnose(&ds, 0);
        assert!(n > 0);
        let head = &r.regions[0];
        assert!(head.ceiling_share > 0.99, "{:?}", r.regions);
        assert!(r.saturated_frame_share > 0.0);
        assert_eq!(r.oracle_nn_mm, None);
    }
}
