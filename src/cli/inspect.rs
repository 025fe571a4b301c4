//! `bedpose inspect <dataset>`: a summary of a dataset folder (participants, frames per posture,
//! subset and motion, pressure statistics, force balance), or with `--frame P:N --png out.png`
//! one frame drawn as a heat map with its 10 markers (docs/original-code.md §8.7), or with
//! `--diagnostics` how hard and how real the data is (`eval::realism`; docs/simulator.md
//! "Realism diagnostics"), the same measures for a simulated or a recorded dataset (plus, for a
//! simulated study with measured labels, the label noise against its exact landmarks).
//!
//! Force balance: the force an image represents is Σ value / units_per_mmhg · 133.322 Pa ·
//! pitch² (N); on a supine frame of an unsaturated mat it should equal body weight (docs/simulator.md
//! "Checks"). `units_per_mmhg` comes from the manifest's simulator parameters (1 otherwise).

use super::CliError;
use bedpose::data::{Dataset, Posture, Subset, MARKER_LABELS};
use bedpose::report::pressure_map::{draw_pressure_map, Overlay, OverlayKind};
use ndarray::Axis;
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder (with manifest.toml).
    pub dataset: PathBuf,
    /// Draw one frame: participant id and frame index, `P:N` (e.g. `9:120`).
    #[arg(long, value_name = "P:N")]
    pub frame: Option<String>,
    /// Output image for `--frame` (.png or .svg).
    #[arg(long, value_name = "FILE")]
    pub png: Option<PathBuf>,
    /// Print the realism diagnostics: pressure per body region, saturation, placement spread,
    /// contact area against weight, oracle nearest-neighbour and mean-pose errors, and where
    /// the dataset stores the exact markers the label noise (per marker, still and moving).
    #[arg(long)]
    pub diagnostics: bool,
    /// With `--diagnostics`: query every N-th frame for the pose measures (0 skips them).
    #[arg(long, default_value_t = 4, value_name = "N")]
    pub stride: usize,
    /// With `--diagnostics`: also write them as JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

fn parse_frame(s: &str) -> anyhow::Result<(u32, usize)> {
    let bad = || {
        CliError::arg(format!(
            "--frame `{s}`: expected PARTICIPANT:FRAME, e.g. 9:120"
        ))
    };
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    Ok((
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    ))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let frame = args.frame.as_deref().map(parse_frame).transpose()?;
    if args.png.is_some() && frame.is_none() {
        return Err(CliError::arg("--png needs --frame P:N").into());
    }
    if let Some(png) = &args.png {
        let ext = png
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        if ext != "png" && ext != "svg" {
            return Err(CliError::arg(format!(
                "--png {}: the file must end in .png or .svg",
                png.display()
            ))
            .into());
        }
    }
    if args.diagnostics && frame.is_some() {
        return Err(CliError::arg("--diagnostics and --frame: give one of them").into());
    }
    let ds = Dataset::load(&args.dataset)?;
    if args.diagnostics {
        let r = bedpose::eval::realism::diagnose(&ds, args.stride);
        emit(&r.to_markdown());
        if let Some(j) = &args.json {
            let text = serde_json::to_string_pretty(&r)?;
            bedpose::core::write_atomic(j, text.as_bytes())
                .map_err(|e| CliError::failed(j.display().to_string(), e))?;
        }
        return Ok(());
    }
    match frame {
        Some((pid, n)) => frame_view(&ds, pid, n, args.png.as_deref()),
        None => {
            emit(&summary(&ds));
            Ok(())
        }
    }
}

/// Write to stdout; a closed pipe (`| head`) is not an error.
fn emit(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|_| out.flush());
}

/// Sensor units per mmHg recorded by the simulator (1 when unknown).
pub fn units_per_mmhg(ds: &Dataset) -> f64 {
    ds.manifest
        .params
        .get("sensor")
        .and_then(|s| s.get("units_per_mmhg"))
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .filter(|v| v.is_finite() && *v > 0.0)
        .unwrap_or(1.0)
}

/// Force (N) that one image represents.
fn image_force_n(img: ndarray::ArrayView2<f32>, pitch_m: f64, upm: f64) -> f64 {
    img.iter().map(|v| *v as f64).sum::<f64>() / upm
        * bedpose::sim::sensor::PA_PER_MMHG
        * pitch_m
        * pitch_m
}

/// The text summary of a dataset.
pub fn summary(ds: &Dataset) -> String {
    use std::fmt::Write;
    let m = &ds.manifest;
    let mut s = String::new();
    let total: usize = ds.participants.iter().map(|p| p.n_frames()).sum();
    let _ = writeln!(s, "dataset {}", ds.root.display());
    let _ = writeln!(
        s,
        "  generator {}; source {}; seed {}",
        m.generator,
        m.source,
        m.seed.map(|v| v.to_string()).unwrap_or_else(|| "-".into())
    );
    let _ = writeln!(
        s,
        "  mat {}×{} taxels, pitch {} m, saturation {}",
        m.mat.rows, m.mat.cols, m.mat.pitch_m, m.mat.saturation
    );
    let _ = writeln!(
        s,
        "  {} participants, {total} frames\n",
        m.participants.len()
    );
    let _ = writeln!(s, "participants");
    let _ = writeln!(
        s,
        "  {:>4} {:<6} {:<3} {:>8} {:>9} {:>7} {:>7} {:>7} {:>7}",
        "id", "role", "sex", "height_m", "weight_kg", "frames", "main", "leg_air", "leg_mat"
    );
    for info in &m.participants {
        let Some(p) = ds.participant(info.id) else {
            continue;
        };
        let cnt = |sub: Subset| p.subset.iter().filter(|v| **v == sub as u8).count();
        let role = match info.role {
            bedpose::data::Role::Design => "design",
            bedpose::data::Role::Cv => "cv",
        };
        let _ = writeln!(
            s,
            "  {:>4} {:<6} {:<3} {:>8.3} {:>9.1} {:>7} {:>7} {:>7} {:>7}",
            info.id,
            role,
            info.sex,
            info.height_m,
            info.weight_kg,
            p.n_frames(),
            cnt(Subset::Main),
            cnt(Subset::LegAir),
            cnt(Subset::LegMat)
        );
    }
    // Frames per posture × subset, and per motion.
    let mut by_post: BTreeMap<(u8, u8), usize> = BTreeMap::new();
    let mut by_motion: BTreeMap<u8, usize> = BTreeMap::new();
    for p in &ds.participants {
        for f in 0..p.n_frames() {
            *by_post.entry((p.posture[f], p.subset[f])).or_default() += 1;
            *by_motion.entry(p.motion[f]).or_default() += 1;
        }
    }
    let _ = writeln!(s, "\nframes per posture and subset");
    for ((post, sub), n) in &by_post {
        let pn = Posture::from_code(*post).map(|p| p.name()).unwrap_or("?");
        let sn = Subset::from_code(*sub).map(|p| p.name()).unwrap_or("?");
        let _ = writeln!(s, "  {pn:<7} {sn:<8} {n:>7}");
    }
    let _ = writeln!(s, "\nframes per motion");
    for (id, n) in &by_motion {
        let _ = writeln!(s, "  {id:>3} {:<32} {n:>7}", m.motion_name(*id));
    }
    // Pressure statistics and force balance.
    let upm = units_per_mmhg(ds);
    let sat = m.mat.saturation;
    let _ = writeln!(
        s,
        "\npressure (sensor units) and force balance (image force / body weight, mean over frames)"
    );
    let _ = writeln!(
        s,
        "  {:>4} {:>7} {:>7} {:>9} {:>9} {:>11} {:>11}",
        "id", "mean", "max", "nonzero%", "at_sat%", "supine F/W", "seated F/W"
    );
    let mut all_sum = 0.0f64;
    let mut all_n = 0usize;
    let mut all_max = 0.0f32;
    let mut all_nz = 0usize;
    let mut all_sat = 0usize;
    for info in &m.participants {
        let Some(p) = ds.participant(info.id) else {
            continue;
        };
        let vals = p.pressure.iter();
        let (mut sum, mut mx, mut nz, mut at) = (0.0f64, 0.0f32, 0usize, 0usize);
        for v in vals {
            sum += *v as f64;
            mx = mx.max(*v);
            nz += (*v > 0.0) as usize;
            at += (*v >= sat) as usize;
        }
        let n = p.pressure.len().max(1);
        let w = info.weight_kg * 9.81;
        let mut ratio = [(0.0f64, 0usize); 2];
        for (f, img) in p.pressure.axis_iter(Axis(0)).enumerate() {
            if p.subset[f] != Subset::Main as u8 {
                continue;
            }
            let k = (p.posture[f] == Posture::Seated as u8) as usize;
            ratio[k].0 += image_force_n(img, m.mat.pitch_m, upm) / w;
            ratio[k].1 += 1;
        }
        let fmt = |r: (f64, usize)| {
            if r.1 == 0 {
                "-".to_string()
            } else {
                format!("{:.3}", r.0 / r.1 as f64)
            }
        };
        let _ = writeln!(
            s,
            "  {:>4} {:>7.2} {:>7.1} {:>9.2} {:>9.3} {:>11} {:>11}",
            info.id,
            sum / n as f64,
            mx,
            100.0 * nz as f64 / n as f64,
            100.0 * at as f64 / n as f64,
            fmt(ratio[0]),
            fmt(ratio[1])
        );
        all_sum += sum;
        all_n += p.pressure.len();
        all_max = all_max.max(mx);
        all_nz += nz;
        all_sat += at;
    }
    let n = all_n.max(1) as f64;
    let _ = writeln!(
        s,
        "  {:>4} {:>7.2} {:>7.1} {:>9.2} {:>9.3}",
        "all",
        all_sum / n,
        all_max,
        100.0 * all_nz as f64 / n,
        100.0 * all_sat as f64 / n
    );
    s
}

fn frame_view(
    ds: &Dataset,
    pid: u32,
    n: usize,
    png: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let ids: Vec<String> = ds.participants.iter().map(|p| p.id.to_string()).collect();
    let p = ds.participant(pid).ok_or_else(|| {
        CliError::arg(format!(
            "--frame {pid}:{n}: participant {pid} is not in the dataset (ids {})",
            ids.join(", ")
        ))
    })?;
    if n >= p.n_frames() {
        return Err(CliError::arg(format!(
            "--frame {pid}:{n}: participant {pid} has {} frames (0–{})",
            p.n_frames(),
            p.n_frames().saturating_sub(1)
        ))
        .into());
    }
    let m = &ds.manifest;
    let img = p.pressure.index_axis(Axis(0), n);
    let post = Posture::from_code(p.posture[n])
        .map(|x| x.name())
        .unwrap_or("?");
    let sub = Subset::from_code(p.subset[n])
        .map(|x| x.name())
        .unwrap_or("?");
    let motion = m.motion_name(p.motion[n]);
    let weight = m.participant(pid).map(|i| i.weight_kg).unwrap_or(f64::NAN);
    let force = image_force_n(img, m.mat.pitch_m, units_per_mmhg(ds));
    use std::fmt::Write;
    let mut text = String::new();
    let _ = writeln!(
        text,
        "participant {pid} frame {n}: {post}, bed {:.1}°, {motion}, subset {sub}",
        p.bed_angle_deg[n]
    );
    let _ = writeln!(
        text,
        "  pressure sum {:.1}, max {:.1}, {} taxels > 0; force {force:.1} N = {:.3} × body weight",
        img.sum(),
        img.iter().cloned().fold(0.0f32, f32::max),
        img.iter().filter(|v| **v > 0.0).count(),
        force / (weight * 9.81)
    );
    for (k, name) in MARKER_LABELS.iter().enumerate() {
        let _ = writeln!(
            text,
            "  {name:<12} x {:>7.4}  y {:>7.4}  z {:>7.4}",
            p.markers[[n, k, 0]],
            p.markers[[n, k, 1]],
            p.markers[[n, k, 2]]
        );
    }
    if let Some(out) = png {
        let pts: Vec<[f32; 3]> = (0..bedpose::data::N_MARKERS)
            .map(|k| {
                [
                    p.markers[[n, k, 0]],
                    p.markers[[n, k, 1]],
                    p.markers[[n, k, 2]],
                ]
            })
            .collect();
        let overlays = [Overlay {
            points_m: pts,
            color: plotters::style::RGBColor(0, 200, 0),
            kind: OverlayKind::Markers,
            label: Some("markers".into()),
        }];
        let title = format!("p{pid} frame {n}: {post}, {motion}");
        draw_pressure_map(out, img, &m.mat, &overlays, &title)
            .map_err(|e| CliError::failed("drawing", e))?;
        let _ = writeln!(text, "wrote {}", out.display());
    }
    emit(&text);
    Ok(())
}
