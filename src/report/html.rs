//! `index.html`: the paper's report as one self-contained page that opens from `file://` with no
//! network: Table I, the findings tested per held-out participant, the paper's significance and
//! uncertainty tables (sortable, the same cells as their CSV files), the per-joint, discard and
//! threshold figures (their SVG inlined), a case browser (`browser`: the data; `viewer.js`: the
//! project's own small script drawing the mat, the bed and the skeletons in 3D on a canvas), the
//! dataset diagnostics and the provenance of every
//! unit. Data and script are inlined; the page is a function of the stored results only (no
//! timestamps, sorted maps), so the same results give the same bytes.
//!
//! With `?selftest=1` the page checks itself (Table I's cells, a drawn canvas, a frame change,
//! no network request) and writes the result as JSON into `#selftest-result`; the browser test
//! reads it from the rendered DOM.

pub mod browser;

use super::build::{Out, Provenance, ReportOptions};
use super::input::Collected;
use super::tables::{self, method_rows, Table, Table1Line};
use super::ReportError;
use crate::data::Subset;
use crate::eval::uncertainty::uncertainty_test;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

const VIEWER_JS: &str = include_str!("html/viewer.js");
const STYLE_CSS: &str = include_str!("html/style.css");

/// The figures inlined (stem, heading, caption); those not written are left out.
const FIGURES: [(&str, &str, &str); 7] = [
    (
        "learning_curve",
        "Learning curves of the ConvNets",
        "Held-out MPJPE after every epoch (mean over folds, dropout off; for reporting only, never for choosing a model), the baselines' Table I MPJPE dashed.",
    ),
    (
        "per_joint_supine",
        "Per-joint error, supine",
        "Mean and std of the per-joint error, supine test images, every method that was run.",
    ),
    (
        "per_joint_seated",
        "Per-joint error, seated",
        "Mean and std of the per-joint error, seated test images, every method that was run.",
    ),
    (
        "discard_curve",
        "Joints remaining against the MC-dropout std threshold",
        "Fraction and MPJPE of the joints kept when those with an MC-dropout std above τ are discarded.",
    ),
    (
        "discard_complement",
        "Joints discarded against the MC-dropout std threshold",
        "Fraction and MPJPE of the joints discarded at each std threshold τ.",
    ),
    (
        "error_threshold",
        "Error ≤ threshold",
        "Fraction of joints with an error within the threshold, main test set, both postures.",
    ),
    (
        "error_threshold_above",
        "Error > threshold",
        "Fraction of joints with an error above the threshold, main test set, both postures.",
    ),
];

/// Escape text for HTML content and double-quoted attributes.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// A table as sortable HTML: each cell shows its rounded text and carries its CSV value in
/// `data-raw`; the columns holding the paper's numbers are marked `paper`.
pub fn table_html(t: &Table, id: &str) -> String {
    let mut s = format!(
        "<table id=\"{}\" class=\"sortable\">\n<caption>{}</caption>\n<thead><tr>",
        esc(id),
        esc(&t.caption)
    );
    let paper: Vec<bool> = t
        .headers
        .iter()
        .map(|h| h.to_lowercase().contains("paper"))
        .collect();
    for (i, h) in t.headers.iter().enumerate() {
        let _ = write!(
            s,
            "<th data-col=\"{i}\"{} title=\"click to sort\">{}</th>",
            if paper[i] { " class=\"paper\"" } else { "" },
            esc(h)
        );
    }
    s.push_str("</tr></thead>\n<tbody>\n");
    for r in &t.rows {
        s.push_str("<tr>");
        for (i, c) in r.iter().enumerate() {
            let _ = write!(
                s,
                "<td data-raw=\"{}\"{}>{}</td>",
                esc(&c.raw),
                if paper.get(i).copied().unwrap_or(false) {
                    " class=\"paper\""
                } else {
                    ""
                },
                esc(&c.text)
            );
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</tbody>\n</table>\n");
    s
}

/// `path` relative to the folder `base` (both made absolute against the working directory,
/// without resolving links); None when that cannot be said (another drive, say).
fn relative(path: &Path, base: &Path) -> Option<PathBuf> {
    let norm = |p: &Path| -> Option<Vec<String>> {
        let abs = std::path::absolute(p).ok()?;
        let mut v: Vec<String> = Vec::new();
        for c in abs.components() {
            match c {
                Component::ParentDir => {
                    v.pop();
                }
                Component::CurDir => {}
                Component::Normal(x) => v.push(x.to_string_lossy().into_owned()),
                Component::RootDir => v.clear(),
                Component::Prefix(_) => return None,
            }
        }
        Some(v)
    };
    let (p, b) = (norm(path)?, norm(base)?);
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for x in &p[common..] {
        out.push(x);
    }
    Some(out)
}

/// Write `index.html` for the paper's report into the report folder.
pub(super) fn write_page(
    c: &Collected,
    prov: &Provenance,
    opts: &ReportOptions,
    out: &mut Out,
) -> Result<(), ReportError> {
    let page = page(c, prov, opts, out);
    out.write("index.html", &page)
}

fn page(c: &Collected, prov: &Provenance, opts: &ReportOptions, out: &Out) -> String {
    let note = &prov.note;
    let lines = method_rows(&c.rows);
    let mut s = String::new();
    s.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    s.push_str("<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:\">\n");
    s.push_str("<title>bedpose report: Clever et al. (IROS 2018), regenerated</title>\n");
    let _ = writeln!(s, "<style>\n{STYLE_CSS}</style>\n</head>\n<body>");
    let _ = writeln!(
        s,
        "<header>\n<h1>Clever et al. (IROS 2018), regenerated</h1>\n<p>Generated by <code>bedpose report {}</code> from stored fold results only (nothing was trained to make this page). {}</p>",
        esc(&opts
            .inputs
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(" ")),
        esc(note)
    );
    if prov.cut_down {
        let _ = writeln!(
            s,
            "<p class=\"banner\"><strong>Cut-down profile ({}):</strong> these numbers are NOT the paper's setting; compare trends, not values.</p>",
            esc(&prov.profiles.join(", "))
        );
    }
    s.push_str("<nav><a href=\"#tables\">Tables</a> · <a href=\"#figures\">Figures</a> · <a href=\"#browser\">Case browser</a> · <a href=\"#dataset\">Dataset</a> · <a href=\"#provenance\">Provenance</a></nav>\n</header>\n");
    tables_section(&lines, note, &mut s);
    figures_section(out, note, &mut s);
    browser_section(&lines, note, &mut s);
    dataset_section(c, &lines, &mut s);
    if let Some(r) = &opts.realism {
        realism_section(r, &mut s);
    }
    provenance_section(c, prov, opts, &mut s);
    s.push_str("<pre id=\"selftest-result\" hidden></pre>\n");
    let _ = writeln!(s, "<script>\n{VIEWER_JS}</script>\n</body>\n</html>");
    s
}

fn tables_section(lines: &[Table1Line], note: &str, s: &mut String) {
    s.push_str("<section id=\"tables\">\n<h2>Table I: MPJPE</h2>\n");
    s.push_str("<p class=\"hint\">Click a column's header to sort. The paper's numbers are the grey “paper” columns beside each of ours, with the difference (Δ) after them. The cells are those of <a href=\"table1.csv\">table1.csv</a> (rounded here; hover shows the full value).</p>\n");
    s.push_str(&table_html(&tables::table1(lines, note), "table1"));
    s.push_str(
        "<h2 id=\"findings-heading\">Findings of the paper, tested per held-out participant</h2>\n",
    );
    let found = tables::findings::findings(
        lines,
        super::paper::uncertainty_row(lines),
        tables::findings::BOOTSTRAP,
    );
    if found.is_empty() {
        s.push_str("<p>Not tested: no pair of the paper's methods was run on shared folds.</p>\n");
    } else {
        s.push_str("<p class=\"hint\">The unit of inference is the held-out participant: the per-fold difference a − b, its 95 % t interval over folds, the paired t and the minimum detectable difference; the verdict is decided on the interval. The cells of <a href=\"findings.csv\">findings.csv</a>, which also holds the participant-bootstrap intervals and the frame-paired differences clustered by participant.</p>\n");
        s.push_str(&table_html(
            &tables::findings::findings_table(&found, note),
            "findings",
        ));
    }
    let tests = tables::significance(lines);
    s.push_str("<h2>The paper's significance tests (unpaired, over pooled errors)</h2>\n");
    if tests.is_empty() {
        s.push_str("<p>Not computed: fewer than two methods were run.</p>\n");
    } else {
        s.push_str("<p class=\"hint\">These tests assume every (image, joint) error independent of every other; the errors of one participant are not, so their p-values are far too small. The participant-level answer is the findings table above. The paper publishes no per-test numbers to set beside these (<a href=\"significance.csv\">significance.csv</a>).</p>\n");
        s.push_str(&table_html(
            &tables::significance_table(&tests, note),
            "significance",
        ));
    }
    s.push_str("<h2>Uncertainty test</h2>\n");
    match super::paper::uncertainty_row(lines) {
        Some((m, row)) => {
            let urows = uncertainty_test(&super::build::tables_of(row));
            if urows.iter().any(|r| r.air.is_some() || r.mat.is_some()) {
                s.push_str("<p class=\"hint\">(<a href=\"uncertainty_test.csv\">uncertainty_test.csv</a>)</p>\n");
                s.push_str(&table_html(
                    &tables::uncertainty_table(&urows, m, note),
                    "uncertainty",
                ));
            } else {
                let _ = writeln!(s, "<p>Not computed: the {} results have no leg-in-the-air / leg-on-the-mat test frames.</p>", esc(m.label()));
            }
        }
        None => {
            s.push_str("<p>Not computed: no ConvNet results with MC-dropout stds were found.</p>\n")
        }
    }
    s.push_str("</section>\n");
}

/// The figures' SVG, read back from the report folder and inlined.
fn figures_section(out: &Out, note: &str, s: &mut String) {
    s.push_str("<section id=\"figures\">\n<h2>Figures</h2>\n");
    let mut any = false;
    for (stem, heading, caption) in FIGURES {
        let Some(path) = out.wrote(&format!("{stem}.svg")) else {
            continue;
        };
        let Ok(svg) = std::fs::read_to_string(&path) else {
            continue;
        };
        let svg = match svg.find("<svg") {
            Some(i) => &svg[i..],
            None => continue,
        };
        any = true;
        let _ = writeln!(
            s,
            "<figure id=\"fig-{stem}\">\n<h3>{}</h3>\n<div class=\"svg\">{svg}</div>\n<figcaption>{} {} (<a href=\"{stem}.svg\">SVG</a>, <a href=\"{stem}.png\">PNG</a>)</figcaption>\n</figure>",
            esc(heading),
            esc(caption),
            esc(note)
        );
    }
    if !any {
        s.push_str("<p>No figures were drawn.</p>\n");
    }
    s.push_str("</section>\n");
}

fn browser_section(lines: &[Table1Line], note: &str, s: &mut String) {
    let data = browser::browser_data(lines);
    s.push_str("<section id=\"browser\">\n<h2>Case browser</h2>\n");
    if data.methods.is_empty() {
        s.push_str("<p>No method was run: nothing to browse.</p>\n</section>\n");
        return;
    }
    s.push_str("<p class=\"hint\">What the page holds: for each method, every n-th of its stored test frames (n below), its ");
    let _ = write!(
        s,
        "{} worst frames by frame MPJPE (mean of the 10 joint errors) and the frames its folds stored as showcases; numbers rounded to 0.1 mm. ",
        browser::N_WORST
    );
    s.push_str("The full predictions stay in each unit's Parquet file (see Provenance). The pressure image, the kinematic nets' unlabelled FK joints and the MC-dropout samples are stored only for the showcase frames (marked ★); the other frames show the 10 markers over the bare mat. ");
    let _ = writeln!(
        s,
        "The stored results do not record the bed angle: a seated frame's head rest is drawn at the paper's {}° incline, a supine frame's flat. Mat geometry: the paper's ({}×{} taxels, pitch {} mm, head rest {} rows). {}</p>",
        data.mat.seated_angle_deg,
        data.mat.rows,
        data.mat.cols,
        data.mat.pitch_mm,
        data.mat.head_rest_rows,
        esc(note)
    );
    s.push_str("<table id=\"held\"><thead><tr><th>Method</th><th>Test frames stored</th><th>Every n-th held</th><th>Frames held</th><th>Showcase frames</th></tr></thead><tbody>\n");
    for m in &data.methods {
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(m.name),
            m.n_frames,
            m.every,
            m.frames.len(),
            m.frames.iter().filter(|f| f.showcase.is_some()).count()
        );
    }
    s.push_str("</tbody></table>\n");
    s.push_str(concat!(
        "<div id=\"viewer\">\n<div class=\"controls\">\n",
        "<label>Method <select id=\"sel-method\"></select></label>\n",
        "<label>Participant <select id=\"sel-participant\"></select></label>\n",
        "<label>Posture <select id=\"sel-posture\"></select></label>\n",
        "<label>Motion <select id=\"sel-motion\"></select></label>\n",
        "<label>Frame <input id=\"sel-frame\" type=\"range\" min=\"0\" max=\"0\" value=\"0\"></label>\n",
        "<button id=\"btn-prev\" type=\"button\">◀</button><button id=\"btn-play\" type=\"button\">play 7 Hz</button><button id=\"btn-next\" type=\"button\">▶</button>\n",
        "<label><input id=\"chk-mc\" type=\"checkbox\" checked> MC cloud</label>\n",
        "<label><input id=\"chk-gt\" type=\"checkbox\" checked> truth</label>\n",
        "<button id=\"btn-reset\" type=\"button\">reset view</button>\n",
        "</div>\n",
        "<div class=\"viewer-body\">\n<div class=\"canvas-wrap\"><canvas id=\"view3d\" width=\"900\" height=\"640\"></canvas><div id=\"tooltip\" hidden></div>\n",
        "<p class=\"hint\">Drag to orbit, wheel to zoom, hover a joint for its error and MC-dropout std. Green: truth; yellow: estimate (the FK's unlabelled joints hollow); orange: MC-dropout samples; bed planes grey; pressure bwr 0 to saturation.</p></div>\n",
        "<div class=\"side\">\n<div id=\"frame-info\"></div>\n<table id=\"joint-table\"><thead><tr><th>Joint</th><th>error (mm)</th><th>MC std (mm)</th></tr></thead><tbody></tbody></table>\n",
        "<h3>Worst frames</h3>\n<ol id=\"worst\"></ol>\n</div>\n</div>\n</div>\n"
    ));
    // JSON in a script element: `<` is escaped so that no `</script>` can end it early.
    let json = serde_json::to_string(&data)
        .unwrap_or_else(|_| "{}".into())
        .replace('<', "\\u003c");
    let _ = writeln!(
        s,
        "<script type=\"application/json\" id=\"bedpose-data\">{json}</script>\n</section>"
    );
}

/// Test frames per method by posture and subset, frames per motion, and what the dataset is.
fn dataset_section(c: &Collected, lines: &[Table1Line], s: &mut String) {
    s.push_str("<section id=\"dataset\">\n<h2>Dataset diagnostics</h2>\n");
    let mut data: BTreeSet<(String, String, String)> = BTreeSet::new();
    for f in c.all_folds() {
        let r = &f.record;
        data.insert((
            r.dataset_kind.clone(),
            r.dataset_source.clone(),
            r.dataset_hash.clone(),
        ));
    }
    s.push_str("<table><thead><tr><th>Kind</th><th>Source</th><th>Dataset hash (sha256)</th></tr></thead><tbody>\n");
    for (k, src, h) in &data {
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td>{}</td><td><code>{}</code></td></tr>",
            esc(k),
            esc(src),
            esc(h)
        );
    }
    s.push_str("</tbody></table>\n");
    s.push_str("<p class=\"hint\">Counted from the stored prediction tables: a test frame is one (participant, frame, subset) of a fold.</p>\n");
    let mut t = Table::new(
        "Test frames per method",
        &[
            "Method",
            "Folds",
            "Train frames (all folds)",
            "Test frames",
            "supine",
            "seated",
            "main",
            "leg_air",
            "leg_mat",
            "Test participants",
        ],
    );
    let mut motions: BTreeMap<String, BTreeMap<&'static str, usize>> = BTreeMap::new();
    for l in lines {
        let Some(row) = l.row.filter(|r| !r.folds.is_empty()) else {
            continue;
        };
        let mut frames: BTreeSet<(u32, u32, u8)> = BTreeSet::new();
        let (mut sup, mut sea) = (0, 0);
        let mut subsets = [0usize; 3];
        let mut parts = BTreeSet::new();
        for f in &row.folds {
            let tb = &f.table;
            for i in 0..tb.len() {
                if frames.insert((tb.participant[i], tb.frame[i], tb.subset[i] as u8)) {
                    match tb.posture[i] {
                        crate::data::Posture::Supine => sup += 1,
                        crate::data::Posture::Seated => sea += 1,
                    }
                    subsets[match tb.subset[i] {
                        Subset::Main => 0,
                        Subset::LegAir => 1,
                        Subset::LegMat => 2,
                    }] += 1;
                    parts.insert(tb.participant[i]);
                    *motions
                        .entry(tb.motion[i].clone())
                        .or_default()
                        .entry(l.method.label())
                        .or_default() += 1;
                }
            }
        }
        let train: usize = row.folds.iter().map(|f| f.record.n_train_frames).sum();
        t.rows.push(
            [
                l.method.table_label().to_string(),
                row.folds.len().to_string(),
                train.to_string(),
                frames.len().to_string(),
                sup.to_string(),
                sea.to_string(),
                subsets[0].to_string(),
                subsets[1].to_string(),
                subsets[2].to_string(),
                parts
                    .iter()
                    .map(|p| p.to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
            ]
            .into_iter()
            .map(tables::Cell::text)
            .collect(),
        );
    }
    s.push_str(&table_html(&t, "dataset-frames"));
    let run: Vec<&'static str> = lines
        .iter()
        .filter(|l| l.row.is_some_and(|r| !r.folds.is_empty()))
        .map(|l| l.method.label())
        .collect();
    let mut headers = vec!["Motion"];
    headers.extend(run.iter().copied());
    let mut mt = Table::new("Test frames per motion and method", &headers);
    for (motion, by) in &motions {
        let mut r = vec![tables::Cell::text(motion.clone())];
        r.extend(
            run.iter()
                .map(|m| tables::Cell::text(by.get(m).copied().unwrap_or(0).to_string())),
        );
        mt.rows.push(r);
    }
    s.push_str(&table_html(&mt, "dataset-motions"));
    s.push_str("</section>\n");
}

/// The realism diagnostics of the dataset (`eval::realism`), as the README shows them.
fn realism_section(r: &crate::eval::realism::Realism, s: &mut String) {
    s.push_str("<section id=\"realism\">\n<h2>How hard the data was</h2>\n");
    let _ = writeln!(
        s,
        "<p class=\"hint\">Computed from the dataset itself ({}; main set, {} supine frames, ceiling {}). See also <a href=\"dataset_realism.md\">dataset_realism.md</a>.</p>",
        esc(&r.source),
        r.supine_frames,
        r.saturation
    );
    let opt = |v: Option<f64>, d: usize| v.map(|x| format!("{x:.d$}")).unwrap_or("–".into());
    let mut t = Table::new("Realism diagnostics", &["Measure", "Value"]);
    for (k, v) in [
        (
            "Supine frames with a ceiling taxel (%)",
            format!("{:.1}", 100.0 * r.saturated_frame_share),
        ),
        (
            "Frame peak, mean / max",
            format!("{:.1} / {:.1}", r.mean_frame_peak, r.max_frame_peak),
        ),
        (
            "Placement across participants, lateral sd / longitudinal sd (mm)",
            format!("{:.1} / {:.1}", r.lateral_sd_mm, r.longitudinal_sd_mm),
        ),
        (
            "Contact area per 10 kg of weight (m²)",
            opt(r.area_per_10kg_m2, 4),
        ),
        (
            "Oracle nearest other-participant pose (mm)",
            opt(r.oracle_nn_mm, 1),
        ),
        (
            "Mean pose of the other participants (mm)",
            opt(r.mean_pose_mm, 1),
        ),
    ] {
        t.rows.push(vec![
            tables::Cell::text(k.to_string()),
            tables::Cell::text(v),
        ]);
    }
    s.push_str(&table_html(&t, "realism"));
    if !r.regions.is_empty() {
        let mut t = Table::new(
            "Pressure per body region (supine, sensor units)",
            &[
                "Region",
                "Mean peak",
                "Max",
                "Mean loaded taxel",
                "Share of ceiling taxels (%)",
            ],
        );
        for g in &r.regions {
            t.rows.push(
                [
                    g.name.clone(),
                    format!("{:.1}", g.mean_peak),
                    format!("{:.0}", g.max_peak),
                    format!("{:.1}", g.mean_loaded),
                    format!("{:.1}", 100.0 * g.ceiling_share),
                ]
                .into_iter()
                .map(tables::Cell::text)
                .collect(),
            );
        }
        s.push_str(&table_html(&t, "realism-regions"));
    }
    s.push_str("</section>\n");
}

/// Code version, dataset hashes, and every unit with a link to its folder. The git revisions
/// the units ran at stay in their records, not on the page: the page is committed beside the
/// code, and naming the revision that wrote it would make every rerun of a revision differ.
fn provenance_section(c: &Collected, prov: &Provenance, opts: &ReportOptions, s: &mut String) {
    s.push_str("<section id=\"provenance\">\n<h2>Provenance</h2>\n<table class=\"kv\"><tbody>\n");
    let mut datasets = BTreeSet::new();
    for f in c.all_folds() {
        datasets.insert(f.record.dataset_hash.clone());
    }
    let kv = |s: &mut String, k: &str, v: &str| {
        let _ = writeln!(s, "<tr><th>{}</th><td>{v}</td></tr>", esc(k));
    };
    kv(s, "Data", &esc(&prov.data.join("; ")));
    kv(s, "Profile", &esc(&prov.profiles.join(", ")));
    kv(
        s,
        "Epochs",
        &esc(&if prov.epochs.is_empty() {
            "— (no trained model)".to_string()
        } else {
            prov.epochs.join(", ")
        }),
    );
    kv(s, "Folds run", &format!("{} in all", c.n_folds()));
    kv(
        s,
        "Code version",
        &format!(
            "{} (crate version + results epoch)",
            esc(&prov.revisions.join(", "))
        ),
    );
    kv(
        s,
        "Code revision",
        "each unit's git revision is in its record (<code>fold-&lt;id&gt;.json</code>, <code>provenance.git_revision</code>)",
    );
    kv(
        s,
        "Dataset hash",
        &datasets
            .iter()
            .map(|h| format!("<code>{}</code>", esc(h)))
            .collect::<Vec<_>>()
            .join(", "),
    );
    s.push_str("</tbody></table>\n");
    let base = std::path::absolute(&opts.out).unwrap_or_else(|_| opts.out.clone());
    s.push_str("<table id=\"units\" class=\"sortable\"><caption>Units reported (each links to its folder in the results cache, when it is there)</caption><thead><tr><th data-col=\"0\">Method</th><th data-col=\"1\">Spec</th><th data-col=\"2\">Fold</th><th data-col=\"3\">Unit hash</th><th data-col=\"4\">Code version</th><th data-col=\"5\">Dataset</th><th data-col=\"6\">Train frames</th><th data-col=\"7\">Test frames</th></tr></thead><tbody>\n");
    for row in &c.rows {
        for f in &row.folds {
            let r = &f.record;
            let unit = opts
                .results
                .as_ref()
                .map(|root| root.join(&r.spec_name).join(&r.hash))
                .filter(|d| d.join(format!("fold-{}.json", r.fold_id)).is_file());
            let hash = match unit.and_then(|d| relative(&d, &base)) {
                Some(rel) => format!(
                    "<a href=\"{}/\"><code>{}</code></a>",
                    esc(&rel.display().to_string().replace('\\', "/")),
                    esc(&r.hash)
                ),
                None => format!("<code>{}</code>", esc(&r.hash)),
            };
            let _ = writeln!(
                s,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td data-raw=\"{}\">{hash}</td><td>{}</td><td><code>{}</code></td><td>{}</td><td>{}</td></tr>",
                esc(row.method.map(|m| m.label()).unwrap_or("—")),
                esc(&row.label()),
                esc(&r.fold_id),
                esc(&r.hash),
                esc(&r.code_version),
                esc(r.dataset_hash.get(..12).unwrap_or(&r.dataset_hash)),
                r.n_train_frames,
                r.n_test_frames
            );
        }
    }
    s.push_str("</tbody></table>\n");
    if !c.missing.is_empty() {
        s.push_str("<h3>Missing units</h3>\n<ul>\n");
        for m in &c.missing {
            let _ = writeln!(s, "<li>{}</li>", esc(m));
        }
        s.push_str("</ul>\n");
    }
    s.push_str("</section>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_relative_paths() {
        assert_eq!(esc("a<b>&\"'"), "a&lt;b&gt;&amp;&quot;&#39;");
        assert_eq!(
            relative(Path::new("/r/res/quick/knn/h"), Path::new("/r/figs")).unwrap(),
            PathBuf::from("../res/quick/knn/h")
        );
        assert_eq!(
            relative(Path::new("results/x"), Path::new("paper-figures")).unwrap(),
            PathBuf::from("../results/x")
        );
    }

    #[test]
    fn table_cells_carry_their_csv_values() {
        let mut t = Table::new("cap <1>", &["Method", "Supine", "Supine paper"]);
        t.rows.push(vec![
            tables::Cell::text("K"),
            tables::Cell::num(1.23456, 2),
            tables::Cell::num(2.0, 2),
        ]);
        let h = table_html(&t, "t");
        assert!(h.contains("<caption>cap &lt;1&gt;</caption>"), "{h}");
        assert!(h.contains("<td data-raw=\"1.23456\">1.23</td>"), "{h}");
        assert!(
            h.contains("<td data-raw=\"2\" class=\"paper\">2.00</td>"),
            "{h}"
        );
    }
}
