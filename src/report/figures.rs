//! The report's figures, each written as PNG and SVG (plotters; font from `report::ensure_font`):
//! - grouped bars with std error bars: the per-joint error figure of docs/original-code.md §8.2
//!   (six bars per joint, width 0.13, colours c m y r g b, alpha 0.5, black error bars,
//!   y up to 1.2 × the largest mean) and the ablation bars;
//! - the uncertainty-discard curve and its complement (§7.6, §8.4: fraction green dashed on the
//!   left axis, MPJPE blue solid on the right, x up to 300 mm);
//! - the error-threshold curves (§8.3: styles c-, m--, y-, r--, g-, b--);
//! - a pressure map with ground truth (green, black edge), the estimate and its skeleton
//!   (yellow), and the MC-dropout samples (a cloud), colormap bwr 0–100 (§8.7; paper Fig. 7).
//!
//! Units: mm on the axes; pressure in sensor units.

use super::{ensure_font, DrawError, ReportError};
use crate::core::write_atomic;
use crate::data::MatGeometry;
use crate::eval::Method;
use crate::results::Showcase;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

type DrawResult = Result<(), DrawError>;

/// Render with `$draw(&root)` to `<stem>.png` and `<stem>.svg`, atomically; returns the paths.
macro_rules! render_both {
    ($stem:expr, $size:expr, |$root:ident| $draw:expr) => {{
        let stem: &Path = $stem;
        let size: (u32, u32) = $size;
        ensure_font();
        let png = stem.with_extension("png");
        let svg = stem.with_extension("svg");
        let plot_err = |path: &Path, msg: String| ReportError::Plot {
            path: path.to_path_buf(),
            msg,
        };
        let dir = stem.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).map_err(|e| ReportError::Write {
            path: dir.to_path_buf(),
            msg: e.to_string(),
        })?;
        // PNG: the encoder picks the format from the extension, so the temporary keeps `.png`.
        let tmp = dir.join(format!(
            ".{}.tmp-{}.png",
            stem.file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("figure"),
            std::process::id()
        ));
        {
            let $root = BitMapBackend::new(&tmp, size).into_drawing_area();
            let r: DrawResult = $draw;
            r.map_err(|e| plot_err(&png, e.0))?;
            $root.present().map_err(|e| plot_err(&png, e.to_string()))?;
        }
        std::fs::rename(&tmp, &png).map_err(|e| ReportError::Write {
            path: png.clone(),
            msg: e.to_string(),
        })?;
        let mut text = String::new();
        {
            let $root = SVGBackend::with_string(&mut text, size).into_drawing_area();
            let r: DrawResult = $draw;
            r.map_err(|e| plot_err(&svg, e.0))?;
            $root.present().map_err(|e| plot_err(&svg, e.to_string()))?;
        }
        write_atomic(&svg, text.as_bytes()).map_err(|e| ReportError::Write {
            path: svg.clone(),
            msg: e.to_string(),
        })?;
        Ok::<Vec<PathBuf>, ReportError>(vec![png, svg])
    }};
}

/// matplotlib's single-letter colours.
pub fn method_color(m: Method) -> RGBColor {
    match m {
        Method::Knn => RGBColor(0, 191, 191),
        Method::Lrr => RGBColor(191, 0, 191),
        Method::Krr => RGBColor(191, 191, 0),
        Method::Direct => RGBColor(255, 0, 0),
        Method::KinConst => RGBColor(0, 128, 0),
        Method::KinRegr => RGBColor(0, 0, 255),
        Method::MeanPose => RGBColor(128, 128, 128),
        // Outside methods: dark colours unused above, picked by the name (stable across runs).
        Method::Outside(name) => {
            const DARK: [RGBColor; 4] = [
                RGBColor(230, 120, 0),
                RGBColor(120, 60, 20),
                RGBColor(90, 0, 140),
                RGBColor(0, 90, 90),
            ];
            let h = name
                .bytes()
                .fold(0usize, |h, b| h.wrapping_mul(31).wrapping_add(b as usize));
            DARK[h % DARK.len()]
        }
    }
}

/// §8.3: dashed for LRR, Direct, Kin. regr.
pub fn method_dashed(m: Method) -> bool {
    matches!(m, Method::Lrr | Method::Direct | Method::KinRegr)
}

/// One series of grouped bars: a mean and std per group (NaN: no bar).
#[derive(Clone, Debug)]
pub struct BarSeries {
    pub label: String,
    pub color: RGBColor,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

fn text_style(size: f64) -> TextStyle<'static> {
    ("sans-serif", size).into_font().color(&BLACK)
}

/// Grouped bars in the layout of §8.2 (y up to 1.2 × the largest mean, as the original, or also
/// up to the highest error bar with `fit_error_bars`): bar k of group g spans [g + k·w, g + (k+1)·w],
/// w = 0.78 / (number of series) (0.13 for six), ticks at the group centres.
pub fn draw_grouped_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    y_desc: &str,
    groups: &[String],
    series: &[BarSeries],
    legend: bool,
    fit_error_bars: bool,
) -> DrawResult {
    root.fill(&WHITE)?;
    let n = series.len().max(1);
    let w = 0.78 / n as f64;
    let g = groups.len().max(1) as f64;
    // The paper's xlim (−w, 9 + 4w + 0.4) for six series is 9 + 6w + 0.14.
    let x_max = g - 1.0 + n as f64 * w + 0.14;
    let max_mean = series
        .iter()
        .flat_map(|s| s.mean.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let mut y_max = if max_mean > 0.0 { 1.2 * max_mean } else { 1.0 };
    if fit_error_bars {
        let top = series
            .iter()
            .flat_map(|s| {
                s.mean
                    .iter()
                    .zip(&s.std)
                    .map(|(m, d)| m + if d.is_finite() { *d } else { 0.0 })
            })
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max);
        y_max = y_max.max(1.05 * top);
    }
    let (w_px, _) = root.dim_in_pixel();
    let top = if legend { 70 } else { 40 };
    let mut chart = ChartBuilder::on(root)
        .caption(title, text_style(15.0))
        .margin_top(if legend { 40 } else { 10 })
        .margin_left(10)
        .margin_right(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(-w.min(0.2)..x_max, 0.0..y_max)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .y_desc(y_desc)
        .label_style(text_style(13.0))
        .axis_desc_style(text_style(13.0))
        .draw()?;
    for (k, s) in series.iter().enumerate() {
        let fill = s.color.mix(0.5).filled();
        chart.draw_series(
            s.mean
                .iter()
                .enumerate()
                .filter(|(_, m)| m.is_finite())
                .map(|(gi, &m)| {
                    let x0 = gi as f64 + k as f64 * w;
                    Rectangle::new([(x0, 0.0), (x0 + w, m.min(y_max))], fill)
                }),
        )?;
        // Error bars: a vertical line from mean − std to mean + std with caps.
        for (gi, (&m, &sd)) in s.mean.iter().zip(&s.std).enumerate() {
            if !(m.is_finite() && sd.is_finite()) {
                continue;
            }
            let xc = gi as f64 + (k as f64 + 0.5) * w;
            let (lo, hi) = ((m - sd).max(0.0), (m + sd).min(y_max));
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(xc, lo), (xc, hi)],
                BLACK.stroke_width(1),
            )))?;
            for y in [lo, hi] {
                if y < y_max {
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(xc - w * 0.25, y), (xc + w * 0.25, y)],
                        BLACK.stroke_width(1),
                    )))?;
                }
            }
        }
    }
    // Group labels at the group centres, under the axis.
    for (gi, name) in groups.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(gi as f64 + n as f64 * w / 2.0, 0.0));
        root.draw(&Text::new(
            name.clone(),
            (px, py + 8),
            text_style(12.0).pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            )),
        ))?;
    }
    if legend && !series.is_empty() {
        // One row of legend entries above the plot (the paper: loc 9, ncol 6).
        let slot = (w_px as i32 - 100) / n as i32;
        for (k, s) in series.iter().enumerate() {
            let x = 80 + k as i32 * slot;
            let y = top - 45;
            root.draw(&Rectangle::new(
                [(x, y), (x + 18, y + 12)],
                s.color.mix(0.5).filled(),
            ))?;
            root.draw(&Text::new(s.label.clone(), (x + 24, y), text_style(12.0)))?;
        }
    }
    Ok(())
}

/// Write a grouped-bar figure to `<stem>.png|svg`.
pub fn grouped_bars(
    stem: &Path,
    size: (u32, u32),
    title: &str,
    y_desc: &str,
    groups: &[String],
    series: &[BarSeries],
    legend: bool,
    fit_error_bars: bool,
) -> Result<Vec<PathBuf>, ReportError> {
    render_both!(stem, size, |root| draw_grouped_bars(
        &root,
        title,
        y_desc,
        groups,
        series,
        legend,
        fit_error_bars
    ))
}

/// One line of a line plot.
#[derive(Clone, Debug)]
pub struct Line {
    pub label: String,
    pub color: RGBColor,
    pub dashed: bool,
    pub width: u32,
    pub points: Vec<(f64, f64)>,
    /// Drawn against the right-hand axis.
    pub secondary: bool,
}

/// Axes of a line plot: x range, left and (optional) right y ranges and descriptions.
#[derive(Clone, Debug)]
pub struct Axes {
    pub title: String,
    pub x_desc: String,
    pub x: (f64, f64),
    pub y_desc: String,
    pub y: (f64, f64),
    pub y2: Option<(String, (f64, f64))>,
    /// Legend in the upper right instead of the lower right (where the lines end low).
    pub legend_upper: bool,
    /// Label the x axis with integers only (epochs).
    pub x_integers: bool,
}

/// Lines on one or two y axes, legend in the lower right (§7.6: loc 4).
/// A shaded band behind the lines: (x, low, high) per point, e.g. the spread over folds.
#[derive(Clone, Debug)]
pub struct Band {
    pub color: RGBColor,
    pub points: Vec<(f64, f64, f64)>,
}

pub fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    axes: &Axes,
    lines: &[Line],
    bands: &[Band],
) -> DrawResult {
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(root)
        .caption(&axes.title, text_style(15.0))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .right_y_label_area_size(if axes.y2.is_some() { 60 } else { 0 })
        .build_cartesian_2d(axes.x.0..axes.x.1, axes.y.0..axes.y.1)?
        .set_secondary_coord(
            axes.x.0..axes.x.1,
            axes.y2.as_ref().map(|y| y.1 .0..y.1 .1).unwrap_or(0.0..1.0),
        );
    let x_int = |x: &f64| format!("{x:.0}");
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(&axes.x_desc)
        .y_desc(&axes.y_desc)
        .label_style(text_style(13.0))
        .axis_desc_style(text_style(13.0));
    if axes.x_integers {
        // One label per whole epoch (at most ~15, so they stay legible).
        let span = (axes.x.1 - axes.x.0).max(1.0);
        mesh.x_labels(((span as usize) + 1).min(15))
            .x_label_formatter(&x_int);
    }
    mesh.draw()?;
    if let Some((desc, _)) = &axes.y2 {
        chart
            .configure_secondary_axes()
            .y_desc(desc)
            .label_style(text_style(13.0))
            .axis_desc_style(text_style(13.0))
            .draw()?;
    }
    for b in bands {
        let pts: Vec<(f64, f64, f64)> = b
            .points
            .iter()
            .copied()
            .filter(|(x, lo, hi)| x.is_finite() && lo.is_finite() && hi.is_finite())
            .collect();
        if pts.len() < 2 {
            continue;
        }
        // The upper edge left to right, then the lower edge back.
        let outline: Vec<(f64, f64)> = pts
            .iter()
            .map(|&(x, _, hi)| (x, hi))
            .chain(pts.iter().rev().map(|&(x, lo, _)| (x, lo)))
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(
            outline,
            b.color.mix(0.18).filled(),
        )))?;
    }
    for l in lines {
        let style = l.color.stroke_width(l.width);
        let pts: Vec<(f64, f64)> = l
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let color = l.color;
        let width = l.width;
        let legend = move |(x, y): (i32, i32)| {
            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(width))
        };
        match (l.secondary, l.dashed) {
            (false, false) => {
                chart
                    .draw_series(LineSeries::new(pts, style))?
                    .label(&l.label)
                    .legend(legend);
            }
            (false, true) => {
                chart
                    .draw_series(DashedLineSeries::new(pts, 8, 5, style))?
                    .label(&l.label)
                    .legend(legend);
            }
            (true, false) => {
                chart
                    .draw_secondary_series(LineSeries::new(pts, style))?
                    .label(&l.label)
                    .legend(legend);
            }
            (true, true) => {
                chart
                    .draw_secondary_series(DashedLineSeries::new(pts, 8, 5, style))?
                    .label(&l.label)
                    .legend(legend);
            }
        }
    }
    if !lines.is_empty() {
        chart
            .configure_series_labels()
            .position(if axes.legend_upper {
                SeriesLabelPosition::UpperRight
            } else {
                SeriesLabelPosition::LowerRight
            })
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(text_style(12.0))
            .draw()?;
    }
    Ok(())
}

pub fn lines(
    stem: &Path,
    size: (u32, u32),
    axes: &Axes,
    lines: &[Line],
) -> Result<Vec<PathBuf>, ReportError> {
    lines_with_bands(stem, size, axes, lines, &[])
}

/// [`lines`] with shaded bands drawn behind the lines.
pub fn lines_with_bands(
    stem: &Path,
    size: (u32, u32),
    axes: &Axes,
    lines: &[Line],
    bands: &[Band],
) -> Result<Vec<PathBuf>, ReportError> {
    render_both!(stem, size, |root| draw_lines(&root, axes, lines, bands))
}

/// The pressure map of a showcase frame (paper Fig. 7; §8.7) through
/// `report::pressure_map::draw_pressure_map`: MC-dropout samples (a cloud), the estimate with the
/// paper's skeleton (yellow), the model's extra joints (yellow dots), ground truth (green
/// markers). Writes `<stem>.png` and `<stem>.svg`.
pub fn showcase(stem: &Path, s: &Showcase, title: &str) -> Result<Vec<PathBuf>, ReportError> {
    use super::pressure_map::{draw_pressure_map, Overlay, OverlayKind};
    ensure_font();
    let mat = MatGeometry {
        rows: s.rows,
        cols: s.cols,
        ..MatGeometry::paper()
    };
    let img = ndarray::ArrayView2::from_shape((s.rows, s.cols), &s.pressure[..]).map_err(|e| {
        ReportError::Plot {
            path: stem.to_path_buf(),
            msg: format!("showcase image: {e}"),
        }
    })?;
    let m = |v: &[[f32; 3]]| {
        v.iter()
            .map(|p| [p[0] / 1000.0, p[1] / 1000.0, p[2] / 1000.0])
            .collect::<Vec<[f32; 3]>>()
    };
    let mut overlays = Vec::new();
    if let Some(mc) = &s.mc {
        let pts: Vec<[f32; 3]> = mc.samples_mm.iter().flat_map(|pass| m(pass)).collect();
        overlays.push(Overlay {
            points_m: pts,
            color: RGBColor(255, 140, 0),
            kind: OverlayKind::Cloud,
            label: Some(format!(
                "MC-dropout samples ({} passes)",
                mc.samples_mm.len()
            )),
        });
    }
    overlays.push(Overlay {
        points_m: m(&s.pred_mm),
        color: RGBColor(255, 255, 0),
        kind: OverlayKind::Skeleton,
        label: Some("estimate".into()),
    });
    if !s.extra_pred_mm.is_empty() {
        overlays.push(Overlay {
            points_m: m(&s.extra_pred_mm),
            color: RGBColor(255, 255, 0),
            kind: OverlayKind::Skeleton,
            label: None,
        });
    }
    overlays.push(Overlay {
        points_m: m(&s.gt_mm),
        color: RGBColor(0, 200, 0),
        kind: OverlayKind::Markers,
        label: Some("ground truth".into()),
    });
    let dir = stem.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| ReportError::Write {
        path: dir.to_path_buf(),
        msg: e.to_string(),
    })?;
    let mut out = Vec::new();
    for ext in ["png", "svg"] {
        let p = stem.with_extension(ext);
        draw_pressure_map(&p, img, &mat, &overlays, title)?;
        out.push(p);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_and_lines_write_png_and_svg() {
        let tmp = tempfile::tempdir().unwrap();
        let s = vec![BarSeries {
            label: "KNN".into(),
            color: method_color(Method::Knn),
            mean: vec![10.0, f64::NAN],
            std: vec![2.0, 1.0],
        }];
        let files = grouped_bars(
            &tmp.path().join("bars"),
            (500, 300),
            "t",
            "mm",
            &["a".into(), "b".into()],
            &s,
            true,
            false,
        )
        .unwrap();
        for f in &files {
            assert!(std::fs::metadata(f).unwrap().len() > 500, "{f:?}");
        }
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(svg.contains("<svg") && svg.contains("KNN"));
        let axes = Axes {
            title: "c".into(),
            x_desc: "x".into(),
            x: (0.0, 1.0),
            y_desc: "y".into(),
            y: (0.0, 1.0),
            y2: Some(("z".into(), (0.0, 10.0))),
            legend_upper: false,
            x_integers: false,
        };
        let l = vec![
            Line {
                label: "a".into(),
                color: BLUE,
                dashed: false,
                width: 2,
                points: vec![(0.0, 0.0), (1.0, 1.0)],
                secondary: false,
            },
            Line {
                label: "b".into(),
                color: GREEN,
                dashed: true,
                width: 2,
                points: vec![(0.0, 5.0), (1.0, 2.0)],
                secondary: true,
            },
        ];
        let files = lines(&tmp.path().join("lines"), (500, 300), &axes, &l).unwrap();
        assert!(files.iter().all(|f| f.is_file()));
        // No temporary left behind.
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 4);
    }
}
