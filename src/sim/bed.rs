//! The two-plane configurable bed (docs/simulator.md "Frame and bed") and small vector helpers.
//!
//! World frame = the original dataset's padded mat frame, metres: x toward the participant's
//! left (column 0 is on the right), y toward the head (row 0 at the head end), z up from the flat
//! section. The flat section (rows ≥ `head_rest_rows`) is the plane z = 0; the head rest is
//! hinged at the line y = y_h between the last head-rest row and the next, raised by β: a point
//! at arc length s from the hinge sits at y = y_h + s·cos β, z = s·sin β.
//!
//! Both planes share one local frame per plane, (x, s, w): x lateral as in the world, s the arc
//! length from the hinge along the plane (negative on the flat section), w the height above the
//! plane along its normal. The mat is a flexible sheet lying on both planes, so its taxels keep
//! their pitch along s.

use crate::data::MatGeometry;

pub type V3 = [f64; 3];

#[inline]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn scale(a: V3, k: f64) -> V3 {
    [a[0] * k, a[1] * k, a[2] * k]
}
#[inline]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
/// `a + k·b`.
#[inline]
pub fn axpy(a: V3, k: f64, b: V3) -> V3 {
    [a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2]]
}
/// Unit vector of `a`, or `fallback` when `a` is (nearly) zero.
pub fn unit_or(a: V3, fallback: V3) -> V3 {
    let n = norm(a);
    if n > 1e-9 {
        scale(a, 1.0 / n)
    } else {
        fallback
    }
}
/// The part of `a` orthogonal to the unit vector `u`.
pub fn ortho(a: V3, u: V3) -> V3 {
    axpy(a, -dot(a, u), u)
}

/// Which bed plane a point or segment lies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Plane {
    Flat,
    HeadRest,
}

/// The bed in one posture: mat geometry, head-rest angle and the contact grid (the mat plus a
/// margin of bed around it, sampled `ns`×`ns` times per taxel).
#[derive(Clone, Debug)]
pub struct Bed {
    pub mat: MatGeometry,
    pub beta_rad: f64,
    /// y of the hinge line (m).
    pub hinge_y_m: f64,
    /// Head-rest tangent (toward the head) and normal.
    pub u_hr: V3,
    pub n_hr: V3,
    /// Bed margin around the mat (taxels) and sub-samples per taxel side.
    pub margin: usize,
    pub ns: usize,
    /// Sub-point grid size (rows, cols) over the mat plus margin.
    pub grid_rows: usize,
    pub grid_cols: usize,
    /// Arc coordinate s (m) of each sub-point row, and x (m) of each sub-point column.
    pub row_s_m: Vec<f64>,
    pub col_x_m: Vec<f64>,
    /// Sub-point rows `0..hinge_row` lie on the head rest (s > 0), the rest on the flat section.
    pub hinge_row: usize,
}

impl Bed {
    pub fn new(mat: MatGeometry, beta_deg: f64, margin: usize, ns: usize) -> Bed {
        let d = mat.pitch_m;
        let beta = beta_deg.to_radians();
        let grid_rows = (mat.rows + 2 * margin) * ns;
        let grid_cols = (mat.cols + 2 * margin) * ns;
        let m = margin as f64;
        let nsf = ns as f64;
        // Fractional mat row / column of each sub-point centre.
        let row_s_m: Vec<f64> = (0..grid_rows)
            .map(|i| {
                let rho = (i as f64 + 0.5) / nsf - 0.5 - m;
                (mat.head_rest_rows as f64 - 0.5 - rho) * d
            })
            .collect();
        let col_x_m: Vec<f64> = (0..grid_cols)
            .map(|j| {
                let gamma = (j as f64 + 0.5) / nsf - 0.5 - m;
                mat.col_to_x(gamma)
            })
            .collect();
        let hinge_row = row_s_m.iter().take_while(|s| **s > 0.0).count();
        Bed {
            mat,
            beta_rad: beta,
            hinge_y_m: mat.hinge_y_m(),
            u_hr: [0.0, beta.cos(), beta.sin()],
            n_hr: [0.0, -beta.sin(), beta.cos()],
            margin,
            ns,
            grid_rows,
            grid_cols,
            row_s_m,
            col_x_m,
            hinge_row,
        }
    }

    /// True when the head rest is (numerically) flat: both planes are one.
    pub fn is_flat(&self) -> bool {
        self.beta_rad.abs() < 1e-6
    }

    /// Local (x, s, w) of a world point relative to `plane`.
    #[inline]
    pub fn local(&self, p: V3, plane: Plane) -> V3 {
        let q = [p[0], p[1] - self.hinge_y_m, p[2]];
        match plane {
            Plane::Flat => q,
            Plane::HeadRest => [
                q[0],
                q[1] * self.u_hr[1] + q[2] * self.u_hr[2],
                q[1] * self.n_hr[1] + q[2] * self.n_hr[2],
            ],
        }
    }

    /// World point of local (x, s, w) on `plane`.
    pub fn world(&self, l: V3, plane: Plane) -> V3 {
        match plane {
            Plane::Flat => [l[0], l[1] + self.hinge_y_m, l[2]],
            Plane::HeadRest => [
                l[0],
                self.hinge_y_m + l[1] * self.u_hr[1] + l[2] * self.n_hr[1],
                l[1] * self.u_hr[2] + l[2] * self.n_hr[2],
            ],
        }
    }

    /// Unit normal of `plane` (world).
    pub fn normal(&self, plane: Plane) -> V3 {
        match plane {
            Plane::Flat => [0.0, 0.0, 1.0],
            Plane::HeadRest => self.n_hr,
        }
    }

    /// Signed height of a world point above the bed (the valley of the two planes): negative
    /// inside the mattress.
    #[inline]
    pub fn clearance(&self, p: V3) -> f64 {
        if self.is_flat() {
            p[2]
        } else {
            let w = (p[1] - self.hinge_y_m) * self.n_hr[1] + p[2] * self.n_hr[2];
            p[2].min(w)
        }
    }

    /// The plane under a world point: the head rest when the point lies beyond the hinge along
    /// the head rest.
    pub fn plane_of(&self, p: V3) -> Plane {
        if self.is_flat() {
            return Plane::Flat;
        }
        let l = self.local(p, Plane::HeadRest);
        if l[1] > 0.0 {
            Plane::HeadRest
        } else {
            Plane::Flat
        }
    }

    /// Sub-point row range of `plane` (the whole grid when the bed is flat).
    pub fn plane_rows(&self, plane: Plane) -> std::ops::Range<usize> {
        if self.is_flat() {
            return 0..self.grid_rows;
        }
        match plane {
            Plane::HeadRest => 0..self.hinge_row,
            Plane::Flat => self.hinge_row..self.grid_rows,
        }
    }

    /// Fractional sub-point row of arc coordinate s, and column of x (inverse of the tables).
    pub fn s_to_row(&self, s: f64) -> f64 {
        let d = self.mat.pitch_m;
        let rho = self.mat.head_rest_rows as f64 - 0.5 - s / d;
        (rho + self.margin as f64 + 0.5) * self.ns as f64 - 0.5
    }
    pub fn x_to_col(&self, x: f64) -> f64 {
        let gamma = self.mat.x_to_col(x);
        (gamma + self.margin as f64 + 0.5) * self.ns as f64 - 0.5
    }

    /// Area of one sub-point (m²).
    pub fn sub_area_m2(&self) -> f64 {
        let a = self.mat.pitch_m / self.ns as f64;
        a * a
    }

    /// The sub-point grid index of mat taxel (r, c), sub-sample (a, b).
    pub fn mat_sub_index(&self, r: usize, c: usize, a: usize, b: usize) -> usize {
        let i = (r + self.margin) * self.ns + a;
        let j = (c + self.margin) * self.ns + b;
        i * self.grid_cols + j
    }
}

/// Lowest height w at which the vertical line (qx, qs) enters the capsule with local endpoints
/// `a`, `b` and radius `r`; `f64::INFINITY` when it misses. Exact (cylinder body plus spherical
/// caps), after I. Quilez's ray–capsule intersection.
#[inline]
pub fn capsule_floor(qx: f64, qs: f64, a: V3, b: V3, r: f64) -> f64 {
    const W0: f64 = -10.0;
    let ba = sub(b, a);
    let oa = [qx - a[0], qs - a[1], W0 - a[2]];
    let baba = dot(ba, ba);
    let bard = ba[2];
    let baoa = dot(ba, oa);
    let rdoa = oa[2];
    let oaoa = dot(oa, oa);
    let rr = r * r;
    let aa = baba - bard * bard;
    if aa > 1e-12 * baba.max(1e-12) {
        let bb = baba * rdoa - baoa * bard;
        let cc = baba * oaoa - baoa * baoa - rr * baba;
        let h = bb * bb - aa * cc;
        if h < 0.0 {
            return f64::INFINITY;
        }
        let t = (-bb - h.sqrt()) / aa;
        let y = baoa + t * bard;
        if y > 0.0 && y < baba {
            return W0 + t;
        }
        let oc = if y <= 0.0 {
            oa
        } else {
            [qx - b[0], qs - b[1], W0 - b[2]]
        };
        let b2 = oc[2];
        let c2 = dot(oc, oc) - rr;
        let h2 = b2 * b2 - c2;
        if h2 > 0.0 {
            W0 - b2 - h2.sqrt()
        } else {
            f64::INFINITY
        }
    } else {
        // Axis along the line: the lower of the two end spheres.
        let lo = if a[2] <= b[2] { a } else { b };
        let dx = qx - lo[0];
        let ds = qs - lo[1];
        let q = rr - dx * dx - ds * ds;
        if q > 0.0 {
            lo[2] - q.sqrt()
        } else {
            f64::INFINITY
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capsule_floor_matches_geometry() {
        // Horizontal capsule at height 0.1, radius 0.05, along x from 0 to 1.
        let a = [0.0, 0.0, 0.1];
        let b = [1.0, 0.0, 0.1];
        assert!((capsule_floor(0.5, 0.0, a, b, 0.05) - 0.05).abs() < 1e-12);
        let w = capsule_floor(0.5, 0.03, a, b, 0.05);
        assert!((w - (0.1 - (0.05f64 * 0.05 - 0.03 * 0.03).sqrt())).abs() < 1e-12);
        // Beyond the end: the cap sphere.
        let w = capsule_floor(1.03, 0.0, a, b, 0.05);
        assert!((w - (0.1 - (0.05f64 * 0.05 - 0.03 * 0.03).sqrt())).abs() < 1e-12);
        assert!(capsule_floor(0.5, 0.06, a, b, 0.05).is_infinite());
        // Vertical capsule.
        let w = capsule_floor(0.0, 0.0, [0.0, 0.0, 0.3], [0.0, 0.0, 0.8], 0.04);
        assert!((w - 0.26).abs() < 1e-12);
        // Tilted capsule: compare with brute force.
        let a = [0.1, 0.2, 0.05];
        let b = [0.3, 0.25, 0.4];
        let r = 0.04;
        for &(qx, qs) in &[
            (0.12, 0.2),
            (0.2, 0.22),
            (0.29, 0.26),
            (0.1, 0.17),
            (0.1, 0.155),
        ] {
            let exact = capsule_floor(qx, qs, a, b, r);
            let mut best = f64::INFINITY;
            for k in 0..=20000 {
                let l = k as f64 / 20000.0;
                let p = axpy(a, l, sub(b, a));
                let d2 = (qx - p[0]).powi(2) + (qs - p[1]).powi(2);
                if d2 <= r * r {
                    best = best.min(p[2] - (r * r - d2).sqrt());
                }
            }
            assert!(
                exact.is_infinite() == best.is_infinite(),
                "{exact} vs {best}"
            );
            if exact.is_finite() {
                assert!((exact - best).abs() < 1e-4, "{exact} vs {best}");
            }
        }
    }

    #[test]
    fn head_rest_geometry() {
        let bed = Bed::new(MatGeometry::paper(), 60.0, 2, 3);
        let p = bed.world([0.5, 0.3, 0.0], Plane::HeadRest);
        assert!((p[1] - (bed.hinge_y_m + 0.15)).abs() < 1e-12);
        assert!((p[2] - 0.3 * 60f64.to_radians().sin()).abs() < 1e-12);
        let l = bed.local(p, Plane::HeadRest);
        assert!((l[1] - 0.3).abs() < 1e-12 && l[2].abs() < 1e-12);
        assert!(bed.clearance(p).abs() < 1e-12);
        // Row tables: a head-rest row has s > 0, and the hinge falls after mat row 24.
        assert_eq!(bed.hinge_row, (25 + 2) * 3);
        assert!((bed.s_to_row(bed.row_s_m[10]) - 10.0).abs() < 1e-9);
        assert!((bed.x_to_col(bed.col_x_m[7]) - 7.0).abs() < 1e-9);
    }
}
