//! The PAPER'S PUBLISHED NUMBERS, for comparison only: Table I of Clever et al. (IROS 2018) and
//! the per-joint means and stds hard-coded in the original `final_graphs.py all_joint_error`
//! (docs/original-code.md §7.3). These are never results of this crate: the report prints them
//! beside what it computed, in columns labelled "paper".
//! Units: millimetres. Joint order: `data::MARKER_NAMES`. Method order: `Method::PAPER`.
//!
//! Note: Table I gives 114.76 mm for LRR seated while the per-joint figure values average to
//! 117.9 mm; both are kept as published.

use super::Method;

/// One method's Table I row: MPJPE supine, seated, overall (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperTableRow {
    pub supine_mm: f64,
    pub seated_mm: f64,
    pub overall_mm: f64,
}

/// Table I of the paper, in `Method::PAPER` order (KNN, LRR, KRR, Direct, Kin. const., Kin. regr.).
pub const PAPER_TABLE1: [PaperTableRow; 6] = [
    PaperTableRow {
        supine_mm: 102.01,
        seated_mm: 93.42,
        overall_mm: 99.06,
    },
    PaperTableRow {
        supine_mm: 117.01,
        seated_mm: 114.76,
        overall_mm: 116.24,
    },
    PaperTableRow {
        supine_mm: 99.25,
        seated_mm: 97.10,
        overall_mm: 98.51,
    },
    PaperTableRow {
        supine_mm: 73.49,
        seated_mm: 82.44,
        overall_mm: 76.56,
    },
    PaperTableRow {
        supine_mm: 99.74,
        seated_mm: 99.70,
        overall_mm: 99.72,
    },
    PaperTableRow {
        supine_mm: 75.43,
        seated_mm: 79.19,
        overall_mm: 76.72,
    },
];

/// Per-joint mean error, supine (mm), `Method::PAPER` order × `MARKER_NAMES` order.
pub const PAPER_SUPINE_MEAN_MM: [[f64; 10]; 6] = [
    [
        61.11, 62.56, 100.10, 97.28, 170.97, 172.12, 81.18, 101.55, 102.27, 70.97,
    ],
    [
        129.33, 60.72, 105.37, 105.38, 181.24, 189.00, 93.87, 117.35, 96.15, 91.69,
    ],
    [
        110.91, 57.09, 87.25, 90.23, 156.71, 158.92, 84.33, 98.20, 74.68, 74.15,
    ],
    [
        66.52, 53.15, 54.02, 64.24, 97.93, 111.55, 61.13, 90.57, 74.21, 61.55,
    ],
    [
        83.98, 57.32, 84.95, 90.66, 155.10, 158.79, 91.71, 104.12, 83.17, 87.57,
    ],
    [
        68.36, 48.82, 59.12, 66.81, 107.95, 122.88, 63.19, 87.78, 73.51, 55.85,
    ],
];

/// Per-joint error std, supine (mm).
pub const PAPER_SUPINE_STD_MM: [[f64; 10]; 6] = [
    [
        32.23, 17.27, 80.11, 80.74, 149.21, 147.87, 33.44, 34.41, 57.77, 59.93,
    ],
    [
        57.18, 21.38, 51.86, 52.17, 94.37, 93.75, 30.92, 33.35, 52.84, 50.83,
    ],
    [
        46.31, 17.56, 61.51, 64.63, 111.10, 117.26, 28.73, 30.71, 59.11, 57.35,
    ],
    [
        17.77, 12.66, 38.89, 42.21, 82.03, 90.62, 20.82, 21.95, 35.85, 41.64,
    ],
    [
        25.42, 19.14, 63.63, 78.40, 114.66, 125.56, 34.00, 45.93, 50.05, 63.34,
    ],
    [
        18.01, 9.80, 42.16, 49.46, 81.55, 98.28, 21.08, 21.23, 34.20, 43.96,
    ],
];

/// Per-joint mean error, seated (mm).
pub const PAPER_SEATED_MEAN_MM: [[f64; 10]; 6] = [
    [
        96.84, 54.31, 86.68, 84.30, 145.73, 139.11, 80.53, 107.48, 68.77, 70.43,
    ],
    [
        141.47, 58.64, 105.84, 108.83, 182.52, 186.27, 94.86, 120.07, 92.50, 88.00,
    ],
    [
        123.62, 50.30, 88.22, 84.68, 149.81, 141.67, 80.65, 104.80, 74.38, 72.89,
    ],
    [
        82.95, 50.18, 67.41, 68.00, 116.50, 110.99, 67.80, 91.93, 88.31, 80.37,
    ],
    [
        84.95, 59.05, 94.89, 84.52, 140.84, 140.24, 82.18, 103.06, 110.36, 96.87,
    ],
    [
        84.79, 41.81, 74.18, 56.91, 128.03, 102.27, 67.01, 86.49, 79.51, 70.94,
    ],
];

/// Per-joint error std, seated (mm).
pub const PAPER_SEATED_STD_MM: [[f64; 10]; 6] = [
    [
        45.48, 12.46, 62.98, 67.10, 117.35, 113.52, 33.11, 33.58, 40.79, 42.65,
    ],
    [
        53.69, 22.06, 52.89, 50.11, 90.75, 87.13, 35.57, 33.28, 35.17, 33.96,
    ],
    [
        45.30, 15.26, 48.61, 59.54, 85.05, 98.86, 29.74, 30.90, 37.10, 38.58,
    ],
    [
        31.45, 10.58, 43.80, 36.22, 86.77, 75.75, 23.18, 22.03, 25.35, 25.41,
    ],
    [
        31.52, 19.68, 52.94, 70.53, 87.65, 110.83, 37.09, 44.03, 47.34, 53.56,
    ],
    [
        30.65, 9.04, 44.43, 39.16, 78.86, 76.69, 24.02, 22.96, 32.38, 33.10,
    ],
];

/// The paper's Table I row of a method (None for methods the paper did not report).
pub fn paper_table1(m: Method) -> Option<PaperTableRow> {
    m.paper_index().map(|i| PAPER_TABLE1[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_joint_means_agree_with_table1_supine() {
        // The figure's per-joint supine means average to Table I's supine MPJPE (to rounding).
        for (i, row) in PAPER_SUPINE_MEAN_MM.iter().enumerate() {
            let m = row.iter().sum::<f64>() / 10.0;
            assert!(
                (m - PAPER_TABLE1[i].supine_mm).abs() < 0.05,
                "method {i}: {m}"
            );
        }
    }

    #[test]
    fn overall_is_the_1130_590_weighting() {
        // docs/original-code.md §7.3: combined = (1130·supine + 590·seated) / 1720.
        for (i, r) in PAPER_TABLE1.iter().enumerate() {
            let c = (1130.0 * r.supine_mm + 590.0 * r.seated_mm) / 1720.0;
            assert!(
                (c - r.overall_mm).abs() < 0.06,
                "method {i}: {c} vs {}",
                r.overall_mm
            );
        }
    }
}
