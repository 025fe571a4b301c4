//! The homography of `align_PTr_RGB.npy`, from (0-based) RGB image coordinates to pressure-mat
//! pixel coordinates, checked before it is used: a singular, folded or collapsed map would put
//! every joint of a participant on one point or line of the mat, or scatter them, without any
//! single joint falling off the mat.
//!
//! The checks look at the part of the RGB image that the mat covers: the mat's four corners,
//! mapped back through the inverse. A homography of a camera looking at a flat mat maps them to
//! a convex quadrilateral of a sensible size, all four on the same side of the map's horizon
//! (the line it sends to infinity). Refused: a determinant that is zero relative to the rows'
//! lengths (Hadamard's bound), corners on both sides of the horizon (the map folds the image
//! over), a non-convex quadrilateral, one taxel spanning less than [`MIN_RGB_PX_PER_TAXEL`] or
//! more than [`MAX_RGB_PX_PER_TAXEL`] RGB pixels, and sides whose scales differ by more than
//! [`MAX_SIDE_SCALE_RATIO`] (a map that collapses one direction). SLP's maps are mild: the
//! published map of subject 7 gives 4.2–5.3 RGB pixels per taxel along the four sides.

/// Smallest and largest mean size of one taxel in RGB pixels (the square root of the mat's
/// area in the image over its taxel count).
pub const MIN_RGB_PX_PER_TAXEL: f64 = 1.0 / 64.0;
pub const MAX_RGB_PX_PER_TAXEL: f64 = 1024.0;
/// Largest ratio between the scales (RGB pixels per taxel) of the mat's four sides.
pub const MAX_SIDE_SCALE_RATIO: f64 = 16.0;
/// Smallest |det| relative to the product of the rows' lengths.
const MIN_RELATIVE_DET: f64 = 1e-12;

/// A checked homography.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Homography {
    h: [[f64; 3]; 3],
    /// The sign of the third coordinate (w) of every point of the mat's side of the horizon.
    sign: f64,
}

fn mul(m: &[[f64; 3]; 3], p: [f64; 3]) -> [f64; 3] {
    let r = |i: usize| m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2];
    [r(0), r(1), r(2)]
}

impl Homography {
    /// Check `h` (row-major) for a mat of `rows × cols` taxels; the error says what is wrong
    /// (the caller adds the file's name).
    pub fn new(h: [[f64; 3]; 3], rows: usize, cols: usize) -> Result<Self, String> {
        if let Some(i) = h.iter().flatten().position(|v| !v.is_finite()) {
            return Err(format!(
                "element {i} (row {}, column {}) is not finite",
                i / 3,
                i % 3
            ));
        }
        let cof = |r0: usize, r1: usize, c0: usize, c1: usize| {
            h[r0][c0] * h[r1][c1] - h[r0][c1] * h[r1][c0]
        };
        // The adjugate (transposed cofactors) and the determinant.
        let adj = [
            [cof(1, 2, 1, 2), -cof(0, 2, 1, 2), cof(0, 1, 1, 2)],
            [-cof(1, 2, 0, 2), cof(0, 2, 0, 2), -cof(0, 1, 0, 2)],
            [cof(1, 2, 0, 1), -cof(0, 2, 0, 1), cof(0, 1, 0, 1)],
        ];
        let det = h[0][0] * adj[0][0] + h[0][1] * adj[1][0] + h[0][2] * adj[2][0];
        let hadamard: f64 = h
            .iter()
            .map(|r| r.iter().map(|v| v * v).sum::<f64>().sqrt())
            .product();
        if !(det.is_finite() && det.abs() > MIN_RELATIVE_DET * hadamard) {
            return Err(format!(
                "the homography is singular (determinant {det:e}, rows' lengths' product \
                 {hadamard:e}): it maps the RGB image onto a line or a point of the mat"
            ));
        }
        // The mat's corners (pixel edges) in the RGB image, through the inverse (the adjugate
        // up to the factor 1/det, which flips every w alike).
        let (r, c) = (rows as f64 - 0.5, cols as f64 - 0.5);
        let corners = [[-0.5, -0.5], [c, -0.5], [c, r], [-0.5, r]];
        let q: Vec<[f64; 3]> = corners
            .iter()
            .map(|m| mul(&adj, [m[0], m[1], 1.0]).map(|v| v / det))
            .collect();
        let wmax = q.iter().map(|p| p[2].abs()).fold(0.0, f64::max);
        let sign = q[0][2].signum();
        if q.iter()
            .any(|p| p[2].signum() != sign || p[2].abs() <= 1e-9 * wmax)
            || !(wmax.is_finite() && wmax > 0.0)
        {
            return Err(format!(
                "the homography is folded: the mat's corners lie on both sides of its horizon \
                 (their w in the RGB image: {:.3e}, {:.3e}, {:.3e}, {:.3e}), so it sends part \
                 of the image through infinity",
                q[0][2], q[1][2], q[2][2], q[3][2]
            ));
        }
        let p: Vec<[f64; 2]> = q.iter().map(|v| [v[0] / v[2], v[1] / v[2]]).collect();
        let at = |i: usize| p[i % 4];
        let cross = |i: usize| {
            let (a, b, c) = (at(i), at(i + 1), at(i + 2));
            (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        };
        let turns = [cross(0), cross(1), cross(2), cross(3)];
        let shown = || {
            p.iter()
                .map(|v| format!("({:.1}, {:.1})", v[0], v[1]))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if !(turns.iter().all(|t| *t > 0.0) || turns.iter().all(|t| *t < 0.0)) {
            return Err(format!(
                "the homography is degenerate: the mat's corners map to a non-convex or \
                 collapsed quadrilateral in the RGB image ({})",
                shown()
            ));
        }
        let area = 0.5
            * (0..4)
                .map(|i| at(i)[0] * at(i + 1)[1] - at(i + 1)[0] * at(i)[1])
                .sum::<f64>()
                .abs();
        let scale = (area / (rows * cols) as f64).sqrt();
        if !(MIN_RGB_PX_PER_TAXEL..=MAX_RGB_PX_PER_TAXEL).contains(&scale) {
            return Err(format!(
                "the homography is absurdly scaled: one taxel spans {scale:.3e} RGB pixels \
                 (expected {MIN_RGB_PX_PER_TAXEL}–{MAX_RGB_PX_PER_TAXEL}; the mat's corners map \
                 to {})",
                shown()
            ));
        }
        let side = |i: usize, taxels: usize| {
            let (a, b) = (at(i), at(i + 1));
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() / taxels as f64
        };
        let sides = [side(0, cols), side(1, rows), side(2, cols), side(3, rows)];
        let (lo, hi) = sides.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), s| {
            (lo.min(*s), hi.max(*s))
        });
        if !hi.is_finite() || hi > MAX_SIDE_SCALE_RATIO * lo {
            return Err(format!(
                "the homography is collapsed: the mat's sides span {lo:.3e} to {hi:.3e} RGB \
                 pixels per taxel, a ratio over {MAX_SIDE_SCALE_RATIO} (the mat's corners map \
                 to {})",
                shown()
            ));
        }
        Ok(Homography { h, sign })
    }

    /// The mat pixel (x along the columns, y along the rows) of RGB point (x, y); `None` for a
    /// point on the other side of the horizon from the mat (behind the camera).
    pub fn apply(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let [px, py, w] = mul(&self.h, [x, y, 1.0]);
        (w.signum() == self.sign && w != 0.0).then(|| (px / w, py / w))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published homography of SLP's subject 7 (align_PTr_RGB.npy of the dataset's patch).
    const SUBJECT7: [[f64; 3]; 3] = [
        [1.71815518e-01, -5.04237242e-04, -1.72845127e+01],
        [-6.64197375e-02, 1.62954919e-01, 1.78290459e+01],
        [-2.64984582e-04, -1.68378912e-04, 1.0],
    ];

    #[test]
    fn accepts_slps_map_and_maps_points() {
        let h = Homography::new(SUBJECT7, 192, 84).unwrap();
        // Head of subject 7, pose 2, from the dataset's example notebook: mat pixel (33.0, 21.9).
        let (x, y) = h.apply(275.21550985, 124.53856041).unwrap();
        assert!(
            (x - 33.0415).abs() < 1e-3 && (y - 21.8998).abs() < 1e-3,
            "{x} {y}"
        );
        // The identity is a map of one RGB pixel per taxel.
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(Homography::new(id, 192, 84).is_ok());
    }

    #[test]
    fn refuses_degenerate_maps() {
        let e = |h: [[f64; 3]; 3]| Homography::new(h, 192, 84).unwrap_err();
        // Rank 1: every point to (40, 90).
        let r1 = [[0.0, 0.0, 40.0], [0.0, 0.0, 90.0], [0.0, 0.0, 1.0]];
        assert!(e(r1).contains("singular"), "{}", e(r1));
        // Rank 2, nearly: the rows are dependent up to rounding.
        let r2 = [[0.2, 0.1, 3.0], [0.4, 0.2, 6.0], [0.0, 0.0, 1.0]];
        assert!(e(r2).contains("singular"), "{}", e(r2));
        // The horizon (w = 0) crosses the mat.
        let fold = [[0.25, 0.0, -60.0], [0.0, 0.25, -40.0], [0.0, 0.02, -2.0]];
        assert!(e(fold).contains("folded"), "{}", e(fold));
        // The mat covers a millionth of a pixel per taxel… or a million pixels.
        let tiny = [[1e6, 0.0, 0.0], [0.0, 1e6, 0.0], [0.0, 0.0, 1.0]];
        assert!(e(tiny).contains("absurdly scaled"), "{}", e(tiny));
        let huge = [[1e-6, 0.0, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, 1.0]];
        assert!(e(huge).contains("absurdly scaled"), "{}", e(huge));
        // One direction squashed 100 times.
        let squash = [[1.0, 0.0, 0.0], [0.0, 100.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(e(squash).contains("collapsed"), "{}", e(squash));
        let nan = [[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(e(nan).contains("row 0, column 0"), "{}", e(nan));
    }

    #[test]
    fn a_point_behind_the_horizon_is_not_mapped() {
        let h = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.001, 1.0]];
        let h = Homography::new(h, 192, 84).unwrap();
        assert!(h.apply(10.0, 10.0).is_some());
        assert!(h.apply(10.0, -2000.0).is_none());
    }
}
