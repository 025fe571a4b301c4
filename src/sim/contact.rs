//! Mattress contact (docs/simulator.md "Contact and pressure").
//!
//! Physical model, stated:
//! - The mattress is a Winkler foundation: the pressure at a point of the bed is
//!   p = k·max(0, penetration) (Pa), the penetration measured along the bed plane's normal
//!   from the undeformed surface to the body's lower surface. k is the stiffness divided by the
//!   participant's soft-tissue factor (tissue compliance in series with the foam).
//! - Each segment is rigid and sinks along its plane's normal by its own depth δ until the
//!   force under it equals the load it carries (Newton's method on the convex, piecewise
//!   linear force–sink curve, exact to rounding). Segments sink independently: joints may part
//!   by the difference of two sink depths (a few mm), which the markers (taken from the
//!   unsunk pose) do not see.
//! - A segment whose lowest point is more than `contact_gap_m` above the bed carries nothing
//!   and passes its whole load to its parent (a raised forearm loads the upper arm, a raised
//!   arm the thorax: the paper's double-inverted-pendulum ambiguity). Load a segment cannot
//!   carry within `max_sink_m` also goes to its parent.
//! - On the raised head rest a segment presses with the normal component L·cos β of its load
//!   L. The tangential component L·sin β pushes down the slope onto the pelvis, whose vertical
//!   share L·sin²β presses on the flat section; the horizontal share L·sin β·cos β is shear
//!   (friction), which a pressure mat does not sense. So the sensed total is the weight on the
//!   flat part plus L·(cos β + sin²β) for the head-rest part.
//! - Under a bony prominence (sacrum, heels, scapulae, occiput) the tissue between bone and
//!   mattress is thin, so the body is locally stiffer: the stiffness at a bed point is
//!   multiplied by w = 1 + Σ gain·exp(−d²/2σ²) over the segment's prominences, d the point's
//!   distance on the bed plane from the prominence. The same load then sinks the segment less
//!   and concentrates under the bone (w = 1 everywhere when every gain is 0).
//! - Where footprints overlap (an arm beside the trunk), each bed point belongs to the segment
//!   whose sunk surface is lowest there; loads are re-solved on those exclusive footprints for
//!   `overlap_iterations` rounds, so that the force balance stays exact.

use super::bed::{Bed, Plane};
use super::body::{Body, Capsule, Posed, N_SEG, PARENT, PELVIS};
use super::body::{FOOT, HEAD};
use super::params::ContactParams;

/// Share of a limb capsule's axis, from its proximal joint, that does not count as touching.
const PROXIMAL_SKIP: f64 = 0.3;

/// Reusable buffers for one bed grid (one per thread).
pub struct ContactSolver {
    /// Pressure of every sub-point of the bed grid (Pa), zero where nothing presses.
    pub pressure_pa: Vec<f64>,
    best: Vec<f64>,
    owner: Vec<u8>,
    /// Per segment: (bed point, floor height t, stiffness weight w).
    footprints: Vec<Vec<(u32, f64, f64)>>,
    touched: Vec<u32>,
    scratch: Vec<(f64, f64)>,
}

/// What one solve found, per segment.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactSummary {
    /// Normal force each segment presses on the bed with (N).
    pub force_n: [f64; N_SEG],
    /// Whether each segment touched the bed (carried any load).
    pub contact: [bool; N_SEG],
    /// The plane each segment lies on.
    pub plane: [Plane; N_SEG],
    /// Sink depth of each segment (m).
    pub sink_m: [f64; N_SEG],
    /// Load no segment could carry (N; only when even the pelvis hits `max_sink_m`).
    pub unsupported_n: f64,
}

impl ContactSolver {
    pub fn new(bed: &Bed) -> Self {
        let n = bed.grid_rows * bed.grid_cols;
        Self {
            pressure_pa: vec![0.0; n],
            best: vec![f64::INFINITY; n],
            owner: vec![u8::MAX; n],
            footprints: vec![Vec::new(); N_SEG],
            touched: Vec::new(),
            scratch: Vec::new(),
        }
    }

    /// Solve the contact of `posed` on `bed`, leaving the pressure field in `pressure_pa`.
    pub fn solve(
        &mut self,
        bed: &Bed,
        body: &Body,
        posed: &Posed,
        p: &ContactParams,
        k_pa_per_m: f64,
    ) -> ContactSummary {
        for &i in &self.touched {
            self.pressure_pa[i as usize] = 0.0;
        }
        self.touched.clear();
        let (planes, local) = local_capsules(bed, posed);
        let candidate = self.find_footprints(bed, body, posed, p, &planes, &local);

        let ka = k_pa_per_m * bed.sub_area_m2();
        let g = p.gravity_m_s2;
        let mut sink = [0.0; N_SEG];
        let mut force = [0.0; N_SEG];
        let mut unsupported = 0.0;
        let rounds = p.overlap_iterations + 1;
        for round in 0..rounds {
            // Ownership of overlapping footprints (all points owned in the first round).
            let exclusive = round > 0;
            if exclusive {
                self.assign_owners(&sink, &force);
            }
            // Loads from the leaves to the root.
            let mut passed = [0.0; N_SEG];
            let mut pelvis_extra = 0.0;
            unsupported = 0.0;
            for s in (0..N_SEG).rev() {
                let mut load = body.seg_mass_kg[s] * g + passed[s];
                if s == PELVIS {
                    load += pelvis_extra;
                }
                force[s] = 0.0;
                sink[s] = 0.0;
                let mut carried_frac = 0.0;
                if candidate[s] && load > 0.0 {
                    self.scratch.clear();
                    for &(idx, t, w) in &self.footprints[s] {
                        if !exclusive || self.owner[idx as usize] == s as u8 {
                            self.scratch.push((t, w));
                        }
                    }
                    if !self.scratch.is_empty() {
                        let beta = if planes[s] == Plane::HeadRest {
                            bed.beta_rad
                        } else {
                            0.0
                        };
                        let normal = load * beta.cos();
                        let (d, f) = solve_sink(&self.scratch, ka, normal, p.max_sink_m);
                        sink[s] = d;
                        force[s] = f;
                        carried_frac = if normal > 0.0 { f / normal } else { 0.0 };
                        if s != PELVIS {
                            pelvis_extra += carried_frac * load * beta.sin() * beta.sin();
                        }
                    }
                }
                let rest = (1.0 - carried_frac) * load;
                if PARENT[s] == usize::MAX {
                    unsupported += rest;
                } else {
                    passed[PARENT[s]] += rest;
                }
            }
        }
        // Final ownership from the final sink depths, then each segment's δ re-solved on exactly
        // those points for the normal force it carries: the pressure field below integrates to
        // the carried forces to rounding.
        let exclusive = rounds > 1;
        if exclusive {
            self.assign_owners(&sink, &force);
            self.resolve_owned(ka, p.max_sink_m, &mut sink, &mut force);
        }
        self.press(k_pa_per_m, exclusive, &sink, &force);
        let mut contact = [false; N_SEG];
        for s in 0..N_SEG {
            contact[s] = force[s] > 0.0;
        }
        ContactSummary {
            force_n: force,
            contact,
            plane: planes,
            sink_m: sink,
            unsupported_n: unsupported,
        }
    }

    /// The footprint of every segment that reaches the bed (the bed points under it within
    /// `max_sink_m` of its lowest point, with their floor heights and stiffness weights), left
    /// in `footprints`; whether each segment has one.
    fn find_footprints(
        &mut self,
        bed: &Bed,
        body: &Body,
        posed: &Posed,
        p: &ContactParams,
        planes: &[Plane; N_SEG],
        local: &[Vec<Capsule>],
    ) -> [bool; N_SEG] {
        let mut candidate = [false; N_SEG];
        // Footprints of the segments that reach the bed.
        for s in 0..N_SEG {
            self.footprints[s].clear();
            if local[s].is_empty() {
                continue;
            }
            let h_min = local[s]
                .iter()
                .map(|c| c.a[2].min(c.b[2]) - c.r)
                .fold(f64::INFINITY, f64::min);
            // A limb touches the bed only when more than its proximal end does: a forearm raised
            // from a resting elbow meets the bed with its elbow cap alone, which is the upper
            // arm's contact, so it carries nothing and loads its parent. (Not for the feet, whose
            // capsule starts at the heel.)
            let h_touch = if s > HEAD && !FOOT.contains(&s) {
                local[s]
                    .iter()
                    .map(|c| (c.a[2] + PROXIMAL_SKIP * (c.b[2] - c.a[2])).min(c.b[2]) - c.r)
                    .fold(f64::INFINITY, f64::min)
            } else {
                h_min
            };
            if h_touch > p.contact_gap_m {
                continue;
            }
            let reach = h_min + p.max_sink_m;
            let (mut xmin, mut xmax, mut smin, mut smax) = (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            );
            for c in &local[s] {
                // Only the part of a capsule below `reach` can press; bound its footprint.
                let rr = c.r;
                xmin = xmin.min(c.a[0].min(c.b[0]) - rr);
                xmax = xmax.max(c.a[0].max(c.b[0]) + rr);
                smin = smin.min(c.a[1].min(c.b[1]) - rr);
                smax = smax.max(c.a[1].max(c.b[1]) + rr);
            }
            let rows = bed.plane_rows(planes[s]);
            let j0 = bed.x_to_col(xmin).ceil().max(0.0) as usize;
            let j1 = (bed.x_to_col(xmax).floor() + 1.0).clamp(0.0, bed.grid_cols as f64) as usize;
            let i0 = (bed.s_to_row(smax).ceil().max(rows.start as f64)) as usize;
            let i1 = ((bed.s_to_row(smin).floor() + 1.0).clamp(rows.start as f64, rows.end as f64))
                as usize;
            // This segment's prominences on its plane: (x, s, gain).
            let bony: Vec<(f64, f64, f64)> = posed
                .bony
                .iter()
                .filter(|b| b.segment == s)
                .map(|b| {
                    let q = bed.local(b.at, planes[s]);
                    (q[0], q[1], b.gain)
                })
                .collect();
            let inv2s2 = 0.5 / (body.bony_sigma_m * body.bony_sigma_m);
            let fp = &mut self.footprints[s];
            for i in i0..i1.max(i0) {
                let qs = bed.row_s_m[i];
                for j in j0..j1.max(j0) {
                    let qx = bed.col_x_m[j];
                    let mut t = f64::INFINITY;
                    for c in &local[s] {
                        t = t.min(super::bed::capsule_floor(qx, qs, c.a, c.b, c.r));
                    }
                    if t < reach {
                        let mut w = 1.0;
                        for &(bx, bs, gain) in &bony {
                            let d2 = (qx - bx) * (qx - bx) + (qs - bs) * (qs - bs);
                            w += gain * (-d2 * inv2s2).exp();
                        }
                        fp.push(((i * bed.grid_cols + j) as u32, t, w));
                    }
                }
            }
            candidate[s] = !fp.is_empty();
        }
        candidate
    }

    /// Each footprint point owned by the segment whose sunk surface is lowest there (among the
    /// segments that carry a force).
    fn assign_owners(&mut self, sink: &[f64; N_SEG], force: &[f64; N_SEG]) {
        for s in 0..N_SEG {
            for &(idx, _, _) in &self.footprints[s] {
                self.best[idx as usize] = f64::INFINITY;
                self.owner[idx as usize] = u8::MAX;
            }
        }
        for s in 0..N_SEG {
            if force[s] <= 0.0 {
                continue;
            }
            for &(idx, t, _) in &self.footprints[s] {
                let v = t - sink[s];
                let i = idx as usize;
                if v < self.best[i] {
                    self.best[i] = v;
                    self.owner[i] = s as u8;
                }
            }
        }
    }

    /// Re-solve each segment's δ on exactly the points it owns with its final normal load.
    fn resolve_owned(
        &mut self,
        ka: f64,
        max_sink: f64,
        sink: &mut [f64; N_SEG],
        force: &mut [f64; N_SEG],
    ) {
        for s in 0..N_SEG {
            if force[s] <= 0.0 {
                continue;
            }
            self.scratch.clear();
            for &(idx, t, w) in &self.footprints[s] {
                if self.owner[idx as usize] == s as u8 {
                    self.scratch.push((t, w));
                }
            }
            if self.scratch.is_empty() {
                continue;
            }
            let (d, f) = solve_sink(&self.scratch, ka, force[s], max_sink);
            sink[s] = d;
            force[s] = f;
        }
    }

    /// Add the pressure of every segment that carries a force over its footprint (only the
    /// points it owns when `exclusive`) to `pressure_pa`.
    fn press(
        &mut self,
        k_pa_per_m: f64,
        exclusive: bool,
        sink: &[f64; N_SEG],
        force: &[f64; N_SEG],
    ) {
        for s in 0..N_SEG {
            if force[s] <= 0.0 {
                continue;
            }
            for &(idx, t, w) in &self.footprints[s] {
                let i = idx as usize;
                if exclusive && self.owner[i] != s as u8 {
                    continue;
                }
                let pen = sink[s] - t;
                if pen > 0.0 {
                    self.pressure_pa[i] += k_pa_per_m * w * pen;
                    self.touched.push(idx);
                }
            }
        }
    }
}

/// The plane of each segment (where its centroid lies) and its capsules in that plane's
/// local frame.
fn local_capsules(bed: &Bed, posed: &Posed) -> ([Plane; N_SEG], Vec<Vec<Capsule>>) {
    let mut planes = [Plane::Flat; N_SEG];
    let mut local: Vec<Vec<Capsule>> = vec![Vec::new(); N_SEG];
    // Plane of each segment: where its centroid lies.
    for s in 0..N_SEG {
        let caps: Vec<&Capsule> = posed
            .capsules
            .iter()
            .filter(|(k, _)| *k == s)
            .map(|(_, c)| c)
            .collect();
        if caps.is_empty() {
            continue;
        }
        let mut c = [0.0; 3];
        for cap in &caps {
            for k in 0..3 {
                c[k] += 0.5 * (cap.a[k] + cap.b[k]) / caps.len() as f64;
            }
        }
        planes[s] = bed.plane_of(c);
        local[s] = caps
            .iter()
            .map(|cap| Capsule {
                a: bed.local(cap.a, planes[s]),
                b: bed.local(cap.b, planes[s]),
                r: cap.r,
            })
            .collect();
    }
    (planes, local)
}

/// Sink depth δ ≤ `max_sink` with ka·Σ wᵢ·max(0, δ − tᵢ) = `load` over the points (tᵢ, wᵢ),
/// and the force carried there.
fn solve_sink(t: &[(f64, f64)], ka: f64, load: f64, max_sink: f64) -> (f64, f64) {
    // (force, Σ w of the points in contact: the slope of the force in δ over ka).
    let force = |d: f64| -> (f64, f64) {
        let mut f = 0.0;
        let mut n = 0.0;
        for &(ti, wi) in t {
            if ti < d {
                f += wi * (d - ti);
                n += wi;
            }
        }
        (ka * f, n)
    };
    let (fmax, _) = force(max_sink);
    if fmax <= load {
        return (max_sink, fmax);
    }
    // Newton from above on a convex increasing function: monotone, finitely many pieces.
    let mut d = max_sink;
    for _ in 0..100 {
        let (f, n) = force(d);
        let err = f - load;
        if err.abs() <= 1e-12 * load.max(1e-12) || n == 0.0 {
            break;
        }
        let next = d - err / (ka * n);
        if (next - d).abs() < 1e-15 {
            break;
        }
        d = next;
    }
    let (f, _) = force(d);
    (d, f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sink_solution_is_exact() {
        let t = [(0.0, 1.0), (0.01, 1.0), (0.02, 1.0), (0.03, 1.0)];
        let (d, f) = solve_sink(&t, 1000.0, 25.0, 0.2);
        assert!((f - 25.0).abs() < 1e-9);
        // 1000·(d + d−0.01) = 25 → d = 0.0175 (below the third point).
        assert!((d - 0.0175).abs() < 1e-12, "{d}");
        let (d, f) = solve_sink(&t, 1000.0, 1e9, 0.05);
        assert_eq!(d, 0.05);
        assert!((f - 1000.0 * (0.05 + 0.04 + 0.03 + 0.02)).abs() < 1e-9);
        // A stiffer point (w = 3) carries three times the load per mm of penetration.
        let t = [(0.0, 3.0), (0.01, 1.0)];
        let (d, f) = solve_sink(&t, 1000.0, 25.0, 0.2);
        assert!((f - 25.0).abs() < 1e-9);
        // Only the first point touches (d < 0.01): 3000·d = 25 → d = 1/120.
        assert!((d - 25.0 / 3000.0).abs() < 1e-12, "{d}");
    }
}
