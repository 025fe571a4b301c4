//! The pressure image drawn as a heat map with markers on it, like the paper's figures
//! (docs/original-code.md §8.7 `visualize_pressure_map`): colormap `bwr` from 0 to the mat's
//! saturation, nearest-neighbour cells, the padded working grid (§2.1: `pad` zero taxels per
//! side) on a cyan background, x limits [−2, padded cols + 2], y limits [padded rows + 2, −2]
//! (row 0, the head end, at the top).
//!
//! Projection (§2.2): a point (x, y, z) in metres in the mat frame lands on padded column x/d and
//! padded row (padded rows − 1) − y/d; z is dropped, as in the original. Writes PNG or SVG by the
//! output's extension.

use super::{DrawError, ReportError};
use crate::data::MatGeometry;
use ndarray::ArrayView2;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::RGBColor;
use std::path::Path;
use std::sync::Once;

/// How an overlay's points are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OverlayKind {
    /// Filled circles with black edges (the original's ground-truth style).
    Markers,
    /// The paper's skeleton: lines between the 10 markers, plus dots.
    Skeleton,
    /// Small faint dots (Monte Carlo samples).
    Cloud,
}

/// Points to draw on the map, in metres in the mat frame.
#[derive(Clone, Debug)]
pub struct Overlay {
    pub points_m: Vec<[f32; 3]>,
    pub color: RGBColor,
    pub kind: OverlayKind,
    /// Legend entry, if any.
    pub label: Option<String>,
}

/// Marker index pairs joined by the skeleton overlay (marker order of `data::MARKER_NAMES`):
/// head–chest, chest–elbows, elbows–wrists, chest–knees, knees–ankles.
pub const SKELETON_EDGES: [(usize, usize); 9] = [
    (0, 1),
    (1, 2),
    (2, 4),
    (1, 3),
    (3, 5),
    (1, 6),
    (6, 8),
    (1, 7),
    (7, 9),
];

/// Pixels per taxel of the PNG / SVG.
const CELL_PX: f64 = 9.0;
/// Upper bound on the map's longer side in pixels: a mat too large for [`CELL_PX`] pixels per
/// taxel is drawn with smaller cells, so that the bitmap stays within some 50 MB whatever the
/// geometry (a 1 × 190,000-taxel mat, within the geometry's bounds, would be 1.7 million pixels
/// wide at 9 pixels per taxel).
const MAX_MAP_SIDE_PX: f64 = 4096.0;

/// Width and height in pixels of the map of `mat` (the padded grid and a 2-taxel margin).
fn map_px(mat: &MatGeometry) -> (u32, u32) {
    let (pc, pr) = (
        mat.padded_cols() as f64 + 4.0,
        mat.padded_rows() as f64 + 4.0,
    );
    let cell = CELL_PX.min(MAX_MAP_SIDE_PX / pc.max(pr));
    ((pc * cell).ceil() as u32, (pr * cell).ceil() as u32)
}
const FONT: &str = "sans-serif";

static FONT_ONCE: Once = Once::new();

fn register_font() {
    FONT_ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, bytes);
    });
}

/// Matplotlib's `bwr` colormap at `t` in [0, 1]: blue → white → red.
pub fn bwr(t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    if t <= 0.5 {
        let u = t / 0.5;
        RGBColor((255.0 * u).round() as u8, (255.0 * u).round() as u8, 255)
    } else {
        let u = (t - 0.5) / 0.5;
        RGBColor(
            255,
            (255.0 * (1.0 - u)).round() as u8,
            (255.0 * (1.0 - u)).round() as u8,
        )
    }
}

/// (padded column, padded row) of a mat-frame point (m), fractional.
pub fn project(mat: &MatGeometry, p: [f32; 3]) -> (f64, f64) {
    let d = mat.pitch_m;
    let col = p[0] as f64 / d;
    let row = (mat.padded_rows() as f64 - 1.0) - p[1] as f64 / d;
    (col, row)
}

/// Draw `pressure` (rows×cols of `mat`) with `overlays` and `title` to `out` (.png or .svg),
/// atomically. A drawing that fails is `ReportError::Plot`, a file that cannot be put in place
/// `ReportError::Write`, both naming `out`.
pub fn draw_pressure_map(
    out: &Path,
    pressure: ArrayView2<f32>,
    mat: &MatGeometry,
    overlays: &[Overlay],
    title: &str,
) -> Result<(), ReportError> {
    let plot_err = |msg: String| ReportError::Plot {
        path: out.to_path_buf(),
        msg,
    };
    if pressure.shape() != [mat.rows, mat.cols] {
        return Err(plot_err(format!(
            "pressure image is {:?}, the mat is {}×{}",
            pressure.shape(),
            mat.rows,
            mat.cols
        )));
    }
    register_font();
    // The geometry's bounds keep the cell loop and every size below in range (the head rest is
    // not drawn: a showcase's mat takes the paper's, which a smaller mat need not fit).
    MatGeometry {
        head_rest_rows: 0,
        ..*mat
    }
    .validate()
    .map_err(|e| plot_err(format!("mat geometry: {e}")))?;
    let legend_h = if overlays.iter().any(|o| o.label.is_some()) {
        22 * overlays.iter().filter(|o| o.label.is_some()).count() as u32
    } else {
        0
    };
    let (map_w, map_h) = map_px(mat);
    let w = map_w + 70;
    let h = map_h + 40 + legend_h;
    let ext = out
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    if ext != "png" && ext != "svg" {
        return Err(plot_err("the output must end in .png or .svg".into()));
    }
    // Atomic: draw to a temporary sibling, then rename into place.
    let name = out.file_name().and_then(|n| n.to_str()).unwrap_or("map");
    let tmp = out.with_file_name(format!(".{name}.tmp-{}.{ext}", std::process::id()));
    let res = if ext == "png" {
        let root = BitMapBackend::new(&tmp, (w, h)).into_drawing_area();
        draw(&root, pressure, mat, overlays, title, legend_h)
            .and_then(|_| root.present().map_err(DrawError::from))
    } else {
        let root = SVGBackend::new(&tmp, (w, h)).into_drawing_area();
        draw(&root, pressure, mat, overlays, title, legend_h)
            .and_then(|_| root.present().map_err(DrawError::from))
    };
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(plot_err(e.0));
    }
    std::fs::rename(&tmp, out).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        ReportError::Write {
            path: out.to_path_buf(),
            msg: e.to_string(),
        }
    })
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    pressure: ArrayView2<f32>,
    mat: &MatGeometry,
    overlays: &[Overlay],
    title: &str,
    legend_h: u32,
) -> Result<(), DrawError> {
    root.fill(&WHITE)?;
    let (w, h) = root.dim_in_pixel();
    let (main, legend) = root.split_vertically(h - legend_h);
    let (map, bar) = main.split_horizontally(w - 60);
    let pr = mat.padded_rows() as f64;
    let pc = mat.padded_cols() as f64;
    let sat = mat.saturation as f64;
    // Plot coordinates: x = padded column, y = −padded row (row 0 at the top).
    let mut chart = ChartBuilder::on(&map)
        .caption(title, (FONT, 15))
        .margin(4)
        .build_cartesian_2d(-2.0..pc + 1.0, -(pr + 1.0)..2.0)?;
    chart.plotting_area().fill(&CYAN)?;
    let pad = mat.pad as f64;
    let cells = (0..mat.padded_rows()).flat_map(|r| (0..mat.padded_cols()).map(move |c| (r, c)));
    chart.draw_series(cells.map(|(r, c)| {
        let (ur, uc) = (r as isize - mat.pad as isize, c as isize - mat.pad as isize);
        let v = if ur >= 0 && uc >= 0 && (ur as usize) < mat.rows && (uc as usize) < mat.cols {
            pressure[[ur as usize, uc as usize]] as f64
        } else {
            0.0
        };
        let col = bwr(v / sat);
        let (x, y) = (c as f64, r as f64);
        Rectangle::new([(x - 0.5, -(y - 0.5)), (x + 0.5, -(y + 0.5))], col.filled())
    }))?;
    // The mat's outline.
    let (x0, x1) = (pad - 0.5, pad + mat.cols as f64 - 0.5);
    let (y0, y1) = (pad - 0.5, pad + mat.rows as f64 - 0.5);
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(x0, -y0), (x1, -y0), (x1, -y1), (x0, -y1), (x0, -y0)],
        BLACK.mix(0.4).stroke_width(1),
    )))?;
    for o in overlays {
        let pts: Vec<(f64, f64)> = o
            .points_m
            .iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .map(|p| {
                let (c, r) = project(mat, *p);
                (c, -r)
            })
            .collect();
        match o.kind {
            OverlayKind::Cloud => {
                chart.draw_series(
                    pts.iter()
                        .map(|&p| Circle::new(p, 2, o.color.mix(0.35).filled())),
                )?;
            }
            OverlayKind::Skeleton => {
                if o.points_m.len() == crate::data::N_MARKERS {
                    for &(a, b) in &SKELETON_EDGES {
                        let (pa, pb) = (project(mat, o.points_m[a]), project(mat, o.points_m[b]));
                        chart.draw_series(std::iter::once(PathElement::new(
                            vec![(pa.0, -pa.1), (pb.0, -pb.1)],
                            o.color.stroke_width(2),
                        )))?;
                    }
                }
                chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, o.color.filled())))?;
            }
            OverlayKind::Markers => {
                chart.draw_series(pts.iter().map(|&p| Circle::new(p, 5, o.color.filled())))?;
                chart.draw_series(
                    pts.iter()
                        .map(|&p| Circle::new(p, 5, BLACK.stroke_width(1))),
                )?;
            }
        }
    }
    // Colour bar.
    let bh = bar.dim_in_pixel().1 as i32;
    let (top, bottom) = (30i32, bh - 30);
    let steps = 100;
    for k in 0..steps {
        let t = 1.0 - k as f64 / steps as f64;
        let ya = top + (bottom - top) * k / steps;
        let yb = top + (bottom - top) * (k + 1) / steps;
        bar.draw(&Rectangle::new(
            [(8, ya), (24, yb.max(ya + 1))],
            bwr(t).filled(),
        ))?;
    }
    bar.draw(&Rectangle::new(
        [(8, top), (24, bottom)],
        BLACK.stroke_width(1),
    ))?;
    let style = TextStyle::from((FONT, 11).into_font()).color(&BLACK);
    bar.draw(&Text::new(
        format!("{sat:.0}"),
        (27, top - 5),
        style.clone(),
    ))?;
    bar.draw(&Text::new("0".to_string(), (27, bottom - 5), style.clone()))?;
    // Legend.
    let mut y = 4;
    for o in overlays.iter().filter(|o| o.label.is_some()) {
        legend.draw(&Circle::new((20, y + 8), 5, o.color.filled()))?;
        legend.draw(&Text::new(
            o.label.clone().unwrap_or_default(),
            (32, y + 1),
            style.clone(),
        ))?;
        y += 22;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_map_keeps_9_pixels_per_taxel_until_its_side_bound() {
        let g = MatGeometry::paper();
        // 47 × 84 padded taxels, 2 of margin on each side.
        assert_eq!(map_px(&g), (51 * 9, 88 * 9));
        let long = MatGeometry {
            rows: 1,
            cols: 190_000,
            ..MatGeometry::paper()
        };
        let (w, h) = map_px(&long);
        assert!(w <= MAX_MAP_SIDE_PX as u32 && h >= 1, "{w}×{h}");
        // A geometry out of its bounds is refused before anything is allocated.
        let huge = MatGeometry {
            rows: 1,
            cols: 500_000,
            ..MatGeometry::paper()
        };
        let d = tempfile::tempdir().unwrap();
        let img = ndarray::Array2::<f32>::zeros((1, 500_000));
        let e = draw_pressure_map(&d.path().join("m.png"), img.view(), &huge, &[], "t")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("m.png") && e.contains("MAX_PADDED_TAXELS"),
            "{e}"
        );
    }

    #[test]
    fn bwr_endpoints() {
        assert_eq!(bwr(0.0), RGBColor(0, 0, 255));
        assert_eq!(bwr(0.5), RGBColor(255, 255, 255));
        assert_eq!(bwr(1.0), RGBColor(255, 0, 0));
        assert_eq!(bwr(f64::NAN), RGBColor(0, 0, 255));
    }

    #[test]
    fn projection_matches_the_mat_frame() {
        let g = MatGeometry::paper();
        // Centre of unpadded taxel (r, c) = (5, 3) → padded (15, 13).
        let p = [g.col_to_x(3.0) as f32, g.row_to_y(5.0) as f32, 0.2];
        let (c, r) = project(&g, p);
        assert!(
            (c - 13.0).abs() < 1e-4 && (r - 15.0).abs() < 1e-4,
            "{c} {r}"
        );
    }

    #[test]
    fn writes_png_and_svg_and_rejects_other_extensions() {
        let g = MatGeometry::paper();
        let mut img = ndarray::Array2::<f32>::zeros((g.rows, g.cols));
        img[[30, 13]] = 100.0;
        img[[31, 13]] = 50.0;
        let pts: Vec<[f32; 3]> = (0..10)
            .map(|i| {
                [
                    g.col_to_x(13.0) as f32,
                    g.row_to_y(5.0 + 5.0 * i as f64) as f32,
                    0.0,
                ]
            })
            .collect();
        let ov = [
            Overlay {
                points_m: pts.clone(),
                color: RGBColor(0, 200, 0),
                kind: OverlayKind::Markers,
                label: Some("truth".into()),
            },
            Overlay {
                points_m: pts.clone(),
                color: RGBColor(255, 255, 0),
                kind: OverlayKind::Skeleton,
                label: None,
            },
            Overlay {
                points_m: pts,
                color: RGBColor(0, 0, 0),
                kind: OverlayKind::Cloud,
                label: None,
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("a.png");
        draw_pressure_map(&png, img.view(), &g, &ov, "frame 3").unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let svg = dir.path().join("a.svg");
        draw_pressure_map(&svg, img.view(), &g, &ov, "frame 3").unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains("<svg") && text.contains("frame 3"));
        assert!(draw_pressure_map(&dir.path().join("a.jpg"), img.view(), &g, &ov, "x").is_err());
        assert!(draw_pressure_map(
            &png,
            ndarray::Array2::<f32>::zeros((3, 3)).view(),
            &g,
            &[],
            "x"
        )
        .is_err());
    }
}
