//! `bedpose report`: the whole output folder from loaded fold results. Two kinds of report:
//! - the paper's (inputs without a sweep; `report::paper`): Table I, the per-joint figures, the
//!   t-tests, the uncertainty test, the discard and error-threshold curves, a pressure map per
//!   posture with the estimate and its MC samples (paper §V, Table I, Figs. 6–8);
//! - an ablation (any input with a sweep; `report::ablation`): one row per (spec, sweep point), Δ
//!   against a baseline row, the spread and a paired t-test over shared folds, and bar figures.
//!
//! Both write a README.md, assembled here, that embeds everything and states the data, profile,
//! epochs, folds and code revision the numbers come from. This file owns the output folder
//! (`Out`), the provenance and the README; the sections are written by `paper` and `ablation`.
//! Units: mm.

use super::input::{Collected, Row};
use super::tables::Table;
use super::ReportError;
use crate::core::write_atomic;
use crate::results::PredictionTable;
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::PathBuf;

/// What to report and where.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// The spec files or results folders the rows came from (named in the README).
    pub inputs: Vec<PathBuf>,
    pub out: PathBuf,
    /// Ablation baseline: a row label (sweep point label or spec name); default the first row.
    pub baseline: Option<String>,
    /// Also write `index.html`, the browsable page (paper's report only; `report::html`).
    pub html: bool,
    /// The results cache the units were read from (the page links each unit's folder there).
    pub results: Option<PathBuf>,
    /// The realism diagnostics of the dataset the units ran on (paper's report only): written as
    /// `dataset_realism.md|json` and shown in the README, so that a reader can judge how hard the
    /// data was.
    pub realism: Option<crate::eval::realism::Realism>,
}

/// What `build` wrote.
#[derive(Clone, Debug, Default)]
pub struct ReportSummary {
    pub files: Vec<PathBuf>,
    /// Units that were missing, stale or unreadable (also listed in the README).
    pub missing: Vec<String>,
    pub n_folds: usize,
    pub ablation: bool,
    /// The HTML page, when one was written.
    pub html: Option<PathBuf>,
}

/// Where the numbers came from: shown on every table, figure and in the README.
#[derive(Clone, Debug, Default)]
pub struct Provenance {
    pub data: Vec<String>,
    pub profiles: Vec<String>,
    pub epochs: Vec<String>,
    /// The code versions (crate version + results epoch) of the units.
    pub revisions: Vec<String>,
    pub cut_down: bool,
    /// The evaluation protocols of the units (`protocol` of their stored specs, docs/slp.md);
    /// empty for the simulated and the paper's studies. A report never mixes two.
    pub protocols: Vec<String>,
    /// The short note for titles and captions.
    pub note: String,
}

/// The protocol label of a stored spec (`slp-80-22 v1 (2D errors, slp-lsp14-2d/v1)`, as
/// `spec::protocol::Protocol::label` writes it), `None` without one.
pub fn protocol_of(spec: &serde_json::Value) -> Option<String> {
    let p = spec.get("protocol")?;
    Some(format!(
        "{} v{} ({}D errors, {})",
        p.get("name")?.as_str()?,
        p.get("version")?.as_u64()?,
        p.get("dims")?.as_u64()?,
        p.get("joint_map")?.as_str()?
    ))
}

pub fn provenance(c: &Collected) -> Provenance {
    let mut data = BTreeSet::new();
    let mut profiles = BTreeSet::new();
    let mut epochs = BTreeSet::new();
    let mut revisions = BTreeSet::new();
    let mut protocols = BTreeSet::new();
    for f in c.all_folds() {
        let r = &f.record;
        protocols.insert(protocol_of(&r.spec).unwrap_or_else(|| "none".to_string()));
        let kind = if r.dataset_kind.is_empty() {
            "unknown data".to_string()
        } else {
            r.dataset_kind.clone()
        };
        data.insert(if r.dataset_source.is_empty() {
            kind
        } else {
            format!("{kind} ({})", r.dataset_source)
        });
        profiles.insert(if r.profile.is_empty() {
            "unnamed".to_string()
        } else {
            r.profile.clone()
        });
        if let Some(e) = r.epochs {
            epochs.insert(e);
        }
        // The code version (crate version + results epoch) decides the numbers; the git
        // revision each unit ran at stays in its record, so that a rerun of the same revision
        // writes this page byte for byte.
        revisions.insert(if r.code_version.is_empty() {
            "unknown".to_string()
        } else {
            r.code_version.clone()
        });
    }
    let cut_down = profiles.iter().any(|p| p != "paper");
    let profiles: Vec<String> = profiles.into_iter().collect();
    let epochs: Vec<String> = epochs.into_iter().map(|e| e.to_string()).collect();
    let data: Vec<String> = data.into_iter().collect();
    let simulated = data.iter().any(|d| d.starts_with("simulated"));
    let mut note = format!(
        "[{}, profile {}",
        if simulated { "simulated" } else { "recorded" },
        profiles.join("/")
    );
    if cut_down {
        note.push_str(" (cut-down)");
    }
    if !epochs.is_empty() {
        let _ = write!(note, ", epochs {}", epochs.join("/"));
    }
    let protocols: Vec<String> = protocols.into_iter().filter(|p| p != "none").collect();
    if !protocols.is_empty() {
        let _ = write!(note, ", protocol {}", protocols.join(" + "));
    }
    note.push(']');
    Provenance {
        data,
        profiles,
        epochs,
        revisions: revisions.into_iter().collect(),
        cut_down,
        protocols,
        note,
    }
}

/// The output folder and the files written to it, in the order they were written.
pub(super) struct Out {
    dir: PathBuf,
    files: Vec<PathBuf>,
}

impl Out {
    /// Write `name` in the folder, atomically.
    pub(super) fn write(&mut self, name: &str, text: &str) -> Result<(), ReportError> {
        let p = self.dir.join(name);
        write_atomic(&p, text.as_bytes()).map_err(|e| ReportError::Write {
            path: p.clone(),
            msg: e.to_string(),
        })?;
        self.files.push(p);
        Ok(())
    }
    /// `<stem>.md`, `.tex`, `.csv`.
    pub(super) fn table(&mut self, stem: &str, t: &Table) -> Result<(), ReportError> {
        self.write(&format!("{stem}.md"), &t.to_markdown())?;
        self.write(&format!("{stem}.tex"), &t.to_latex(&format!("tab:{stem}")))?;
        self.write(&format!("{stem}.csv"), &t.to_csv())
    }
    /// Record the files a figure function wrote.
    pub(super) fn figure(&mut self, files: Vec<PathBuf>) {
        self.files.extend(files);
    }
    /// The path of `name` in the folder, without an extension (for the figure functions).
    pub(super) fn stem(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
    /// The path of `name` in the folder if this report wrote it.
    pub(super) fn wrote(&self, name: &str) -> Option<PathBuf> {
        let p = self.dir.join(name);
        self.files.contains(&p).then_some(p)
    }
}

/// A sweep point's label without its `seed` axis (`model.k=5,seed=2019` → `model.k=5`).
fn without_seed(point: &str) -> String {
    point
        .split(',')
        .filter(|p| !p.starts_with("seed="))
        .collect::<Vec<_>>()
        .join(",")
}

/// Rows that differ only in the seed (sweep points `seed=…`, e.g. `[sweep] "seed" = [2018,
/// 2019, 2020]`) are replicates of one method: merged into one row holding every seed's folds
/// (several folds with one fold id), which the findings average within the fold. A sweep over
/// the seed alone so makes the paper's report, not an ablation.
pub fn merge_seed_replicates(c: &Collected) -> Collected {
    let mut rows: Vec<Row> = Vec::new();
    for r in &c.rows {
        let point = without_seed(&r.point);
        match rows
            .iter_mut()
            .find(|x| x.spec_name == r.spec_name && x.point == point)
        {
            Some(x) => {
                x.folds.extend(r.folds.iter().cloned());
                if x.method.is_none() {
                    x.method = r.method;
                }
            }
            None => rows.push(Row { point, ..r.clone() }),
        }
    }
    for r in &mut rows {
        r.folds.sort_by(|a, b| {
            a.record
                .fold_id
                .cmp(&b.record.fold_id)
                .then(a.record.seed.cmp(&b.record.seed))
        });
    }
    Collected {
        has_sweep: c.has_sweep && rows.iter().any(|r| !r.point.is_empty()),
        rows,
        missing: c.missing.clone(),
    }
}

/// Build the report folder.
pub fn build(c: &Collected, opts: &ReportOptions) -> Result<ReportSummary, ReportError> {
    let seeded = c
        .rows
        .iter()
        .any(|r| r.point.split(',').any(|p| p.starts_with("seed=")));
    let merged;
    let c = if seeded {
        merged = merge_seed_replicates(c);
        &merged
    } else {
        c
    };
    if c.n_folds() == 0 {
        let mut msg =
            String::from("no stored fold results to report (run `bedpose run <spec>` first)");
        for m in c.missing.iter().take(10) {
            let _ = write!(msg, "\n  {m}");
        }
        let path = PathBuf::from(
            opts.inputs
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(" "),
        );
        return Err(ReportError::Input { path, msg });
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| ReportError::Write {
        path: opts.out.clone(),
        msg: e.to_string(),
    })?;
    let prov = provenance(c);
    // Numbers of two protocols (or of a protocol and of the simulated study) on one page would
    // invite the comparison the protocols exist to prevent.
    let with_protocol = c
        .all_folds()
        .filter(|f| protocol_of(&f.record.spec).is_some())
        .count();
    if prov.protocols.len() > 1 || (with_protocol > 0 && with_protocol < c.n_folds()) {
        let path = PathBuf::from(
            opts.inputs
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(" "),
        );
        return Err(ReportError::Input {
            path,
            msg: format!(
                "these results were evaluated under different protocols ({}{}): report each protocol's results separately",
                prov.protocols.join(", "),
                if with_protocol < c.n_folds() { ", and none" } else { "" }
            ),
        });
    }
    let mut out = Out {
        dir: opts.out.clone(),
        files: Vec::new(),
    };
    let body = if c.has_sweep {
        super::ablation::ablation_report(c, &prov.note, opts, &mut out)?
    } else {
        super::paper::paper_report(c, &prov.note, &mut out)?
    };
    let mut body = body;
    if let (Some(r), false) = (&opts.realism, c.has_sweep) {
        let md = r.to_markdown();
        out.write(
            "dataset_realism.md",
            &format!("# Realism diagnostics of the dataset\n\n{md}"),
        )?;
        let json = serde_json::to_string_pretty(r).map_err(|e| ReportError::Write {
            path: opts.out.join("dataset_realism.json"),
            msg: e.to_string(),
        })?;
        out.write("dataset_realism.json", &json)?;
        body = format!("## How hard the data was (realism diagnostics)\n\nHow much like a real mat and real people the dataset is, and how close the nearest pose of another participant lies (docs/simulator.md \"Realism diagnostics\"; also [dataset_realism.md](dataset_realism.md), [JSON](dataset_realism.json)).\n\n{md}\n{body}");
    }
    let readme = readme(c, &prov, &body, opts);
    out.write("README.md", &readme)?;
    let html = if opts.html && !c.has_sweep {
        super::html::write_page(c, &prov, opts, &mut out)?;
        Some(opts.out.join("index.html"))
    } else {
        None
    };
    Ok(ReportSummary {
        files: out.files,
        missing: c.missing.clone(),
        n_folds: c.n_folds(),
        ablation: c.has_sweep,
        html,
    })
}

/// The README: title, how it was generated, the provenance, the units reported and missing, then
/// `body` (the report's sections).
fn readme(c: &Collected, prov: &Provenance, body: &str, opts: &ReportOptions) -> String {
    let mut s = String::new();
    let title = if c.has_sweep {
        "Ablation report"
    } else {
        "Clever et al. (IROS 2018), regenerated"
    };
    let _ = writeln!(s, "# {title}\n");
    let _ = writeln!(
        s,
        "Generated by `bedpose report {}` from stored fold results only (nothing was trained to make this page).\n",
        opts.inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" ")
    );
    if prov.cut_down {
        let _ = writeln!(
            s,
            "> **Cut-down profile ({}):** these numbers are NOT the paper's setting; compare trends, not values.\n",
            prov.profiles.join(", ")
        );
    }
    let _ = writeln!(s, "| | |\n|---|---|");
    let _ = writeln!(s, "| Data | {} |", prov.data.join("; "));
    let _ = writeln!(s, "| Profile | {} |", prov.profiles.join(", "));
    if !prov.protocols.is_empty() {
        let _ = writeln!(
            s,
            "| Protocol | {} (docs/slp.md \"Protocols\"; the paper's and the published peers' numbers are not shown beside these: none was made under this protocol) |",
            prov.protocols.join(", ")
        );
    }
    let _ = writeln!(
        s,
        "| Epochs | {} |",
        if prov.epochs.is_empty() {
            "— (no trained model)".to_string()
        } else {
            prov.epochs.join(", ")
        }
    );
    let _ = writeln!(s, "| Folds run | {} in all |", c.n_folds());
    let _ = writeln!(
        s,
        "| Code version | {} (crate version + results epoch; each unit's `fold-<id>.json` records the git revision it ran at) |\n",
        prov.revisions.join(", ")
    );
    let _ = writeln!(
        s,
        "## Units reported\n\n| Row | Spec | Folds run | Fold ids |\n|---|---|---:|---|"
    );
    for r in &c.rows {
        let ids = r.fold_ids();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            r.method
                .map(|m| m.label().to_string())
                .unwrap_or_else(|| r.label()),
            r.spec_name,
            r.folds.len(),
            if ids.is_empty() {
                "not run".to_string()
            } else {
                ids.join(", ")
            }
        );
    }
    s.push('\n');
    if !c.missing.is_empty() {
        let _ = writeln!(s, "## Missing units\n");
        for m in &c.missing {
            let _ = writeln!(s, "- {m}");
        }
        s.push('\n');
    }
    s.push_str(body);
    s
}

/// A table's README section: its Markdown, with links to the LaTeX and CSV files.
pub(super) fn table_section(s: &mut String, heading: &str, stem: &str, t: &Table) {
    let _ = writeln!(
        s,
        "## {heading}\n\n{}\n(also as [{stem}.tex]({stem}.tex) and [{stem}.csv]({stem}.csv))\n",
        t.to_markdown()
    );
}

/// A figure's README section: the PNG with its caption and a link to the SVG.
pub(super) fn figure_section(s: &mut String, heading: &str, stem: &str, caption: &str) {
    let _ = writeln!(
        s,
        "### {heading}\n\n![{caption}]({stem}.png)\n\n{caption} ([SVG]({stem}.svg))\n"
    );
}

/// The prediction tables of a row's folds.
pub(super) fn tables_of(r: &Row) -> Vec<&PredictionTable> {
    r.folds.iter().map(|f| &f.table).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn seed_points_are_replicates_of_one_row() {
        use super::super::input::{Collected, Row};
        use crate::eval::tests::{record, table};
        use crate::results::FoldResult;
        let row = |point: &str, seed: u64| Row {
            spec_name: "knn".into(),
            point: point.into(),
            spec_path: None,
            method: Some(crate::eval::Method::Knn),
            folds: ["a", "b"]
                .iter()
                .map(|f| {
                    let mut r = record(f);
                    r.seed = seed;
                    FoldResult {
                        record: r,
                        table: table(0.0, 1, &["supine"]),
                    }
                })
                .collect(),
        };
        let c = Collected {
            rows: vec![row("seed=2018", 2018), row("seed=2019", 2019)],
            missing: vec![],
            has_sweep: true,
        };
        let m = super::merge_seed_replicates(&c);
        assert!(!m.has_sweep);
        assert_eq!(m.rows.len(), 1);
        assert_eq!(m.rows[0].folds.len(), 4);
        assert_eq!(m.rows[0].fold_ids(), ["a", "a", "b", "b"]);
        // Another axis stays a sweep; its seeds merge within each point.
        let c = Collected {
            rows: vec![
                row("model.k=1,seed=1", 1),
                row("model.k=1,seed=2", 2),
                row("model.k=2,seed=1", 1),
            ],
            missing: vec![],
            has_sweep: true,
        };
        let m = super::merge_seed_replicates(&c);
        assert!(m.has_sweep);
        let points: Vec<&str> = m.rows.iter().map(|r| r.point.as_str()).collect();
        assert_eq!(points, ["model.k=1", "model.k=2"]);
        assert_eq!(m.rows[0].folds.len(), 4);
    }

    #[test]
    fn the_protocol_label_is_the_protocols_own() {
        for p in crate::spec::protocol::presets() {
            let spec = serde_json::json!({ "protocol": p });
            assert_eq!(super::protocol_of(&spec), Some(p.label()));
        }
        assert_eq!(super::protocol_of(&serde_json::json!({})), None);
    }

    use super::*;
    use crate::eval::tests::{record, table};

    #[test]
    fn paper_report_on_fake_results() {
        let tmp = tempfile::tempdir().unwrap();
        let res = tmp.path().join("results");
        for (name, kind, base) in [("knn", "knn", 50.0), ("ridge", "ridge", 70.0)] {
            let d = res.join(name).join("h");
            std::fs::create_dir_all(&d).unwrap();
            let mut r = record("p09");
            r.spec_name = name.into();
            r.model_kind = kind.into();
            r.spec = serde_json::json!({"model": {"kind": kind}});
            table(base, 3, &["supine", "seated"])
                .write_parquet(&d.join("fold-p09.parquet"))
                .unwrap();
            r.write(&d.join("fold-p09.json")).unwrap();
        }
        let out = tmp.path().join("out");
        let opts = ReportOptions {
            realism: None,
            inputs: vec![res.clone()],
            out: out.clone(),
            baseline: None,
            html: true,
            results: Some(res.clone()),
        };
        let c = crate::report::input::tests::collected_from(&res);
        let sum = build(&c, &opts).unwrap();
        assert!(!sum.ablation);
        assert_eq!(sum.n_folds, 2);
        for f in [
            "table1.md",
            "table1.tex",
            "table1.csv",
            "per_joint_supine.png",
            "per_joint_seated.svg",
            "error_threshold.png",
            "README.md",
            "index.html",
        ] {
            assert!(out.join(f).is_file(), "{f}");
        }
        let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
        assert!(
            readme.contains("cut-down") && readme.contains("simulated"),
            "{readme}"
        );
        assert!(readme.contains("![") && readme.contains("per_joint_supine.png"));
    }
}
