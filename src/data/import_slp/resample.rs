//! The optional resampling of SLP's 192×84 mat at 1.02 cm onto the paper's 64×27 mat at 2.86 cm
//! (docs/slp.md "Resampling"). The target grid is centred on the source mat (it is 1.830 m ×
//! 0.772 m, the source 1.958 m × 0.857 m, so 6.40 cm at each end and 4.23 cm at each side fall
//! outside it). Each target taxel takes the area-weighted mean of the source taxels it overlaps,
//! so that pressure × area, the force, is conserved exactly over the covered part of the mat;
//! the force on the uncovered border is lost, and the importer records the fraction kept.

/// A regular grid of square taxels, positioned by its top-left corner in mat coordinates
/// (`u` across the mat from column 0's edge, `v` along it from row 0's edge, metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    pub rows: usize,
    pub cols: usize,
    pub pitch_m: f64,
    pub u0_m: f64,
    pub v0_m: f64,
}

impl Grid {
    /// The grid of `rows × cols` at `pitch_m`, centred on a `width_m × length_m` mat.
    pub fn centred(rows: usize, cols: usize, pitch_m: f64, length_m: f64, width_m: f64) -> Grid {
        Grid {
            rows,
            cols,
            pitch_m,
            u0_m: (width_m - cols as f64 * pitch_m) / 2.0,
            v0_m: (length_m - rows as f64 * pitch_m) / 2.0,
        }
    }
    /// Fractional column and row (taxel centres at integers) of mat point (u, v).
    pub fn col_row(&self, u_m: f64, v_m: f64) -> (f64, f64) {
        (
            (u_m - self.u0_m) / self.pitch_m - 0.5,
            (v_m - self.v0_m) / self.pitch_m - 0.5,
        )
    }
}

/// Overlap weights of 1D source cells onto target cells: for each target cell, the list of
/// (source index, overlap length in metres).
fn overlaps(
    n_t: usize,
    p_t: f64,
    o_t: f64,
    n_s: usize,
    p_s: f64,
    o_s: f64,
) -> Vec<Vec<(usize, f64)>> {
    (0..n_t)
        .map(|t| {
            let (a, b) = (o_t + t as f64 * p_t, o_t + (t + 1) as f64 * p_t);
            let first = (((a - o_s) / p_s).floor().max(0.0)) as usize;
            let mut v = Vec::new();
            let mut s = first;
            while s < n_s {
                let (c, d) = (o_s + s as f64 * p_s, o_s + (s + 1) as f64 * p_s);
                if c >= b {
                    break;
                }
                let w = b.min(d) - a.max(c);
                if w > 0.0 {
                    v.push((s, w));
                }
                s += 1;
            }
            v
        })
        .collect()
}

/// Resample a `src` map (row-major, `from.rows × from.cols`) onto `to`; returns the target map
/// (row-major) and the fraction of the source's force (Σ value × taxel area) it keeps.
pub fn resample(src: &[f64], from: &Grid, to: &Grid) -> (Vec<f64>, f64) {
    let ow_r = overlaps(
        to.rows,
        to.pitch_m,
        to.v0_m,
        from.rows,
        from.pitch_m,
        from.v0_m,
    );
    let ow_c = overlaps(
        to.cols,
        to.pitch_m,
        to.u0_m,
        from.cols,
        from.pitch_m,
        from.u0_m,
    );
    let area_t = to.pitch_m * to.pitch_m;
    let mut out = vec![0.0; to.rows * to.cols];
    for (r, wr) in ow_r.iter().enumerate() {
        for (c, wc) in ow_c.iter().enumerate() {
            let mut f = 0.0;
            for &(sr, a) in wr {
                for &(sc, b) in wc {
                    f += src[sr * from.cols + sc] * a * b;
                }
            }
            out[r * to.cols + c] = f / area_t;
        }
    }
    let force_src: f64 = src.iter().sum::<f64>() * from.pitch_m * from.pitch_m;
    let force_out: f64 = out.iter().sum::<f64>() * area_t;
    let kept = if force_src > 0.0 {
        force_out / force_src
    } else {
        1.0
    };
    (out, kept)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_is_conserved_over_the_covered_part() {
        let from = Grid {
            rows: 192,
            cols: 84,
            pitch_m: 0.01,
            u0_m: 0.0,
            v0_m: 0.0,
        };
        let to = Grid::centred(64, 27, 0.0286, 1.92, 0.84);
        assert!((to.u0_m - 0.0339).abs() < 1e-9 && (to.v0_m - 0.0448).abs() < 1e-9);
        // Uniform pressure: every target taxel has the same value, and the kept fraction is the
        // covered area's.
        let src = vec![2.0; 192 * 84];
        let (out, kept) = resample(&src, &from, &to);
        assert!(out.iter().all(|v| (v - 2.0).abs() < 1e-9));
        let covered = (64.0 * 0.0286) * (27.0 * 0.0286) / (1.92 * 0.84);
        assert!((kept - covered).abs() < 1e-9, "{kept} vs {covered}");
        // A point load inside the covered part keeps all of its force.
        let mut one = vec![0.0; 192 * 84];
        one[100 * 84 + 40] = 7.0;
        let (o, kept) = resample(&one, &from, &to);
        assert!((kept - 1.0).abs() < 1e-9);
        assert!(o.iter().filter(|v| **v > 0.0).count() <= 4);
        // Mat coordinates map to the centres.
        let (c, r) = to.col_row(to.u0_m + 0.5 * to.pitch_m, to.v0_m + 2.5 * to.pitch_m);
        assert!(c.abs() < 1e-12 && (r - 2.0).abs() < 1e-12);
    }
}
