//! The browsable page (`bedpose report --html`, `index.html`) in a real headless browser: fake
//! fold results of three methods (a baseline without MC dropout, the direct ConvNet and the
//! kinematic ConvNet with MC samples and unlabelled FK joints in their showcase frames) are
//! reported, the page is opened from `file://` in Chromium with `?selftest=1`, and the result
//! the page's own script writes into `#selftest-result` is read from the dumped DOM: Table I's
//! cells (compared here with `table1.csv`), a drawn canvas, a frame change that redraws the
//! skeleton, the MC cloud, and no network request. Screenshots of the table and of the viewer
//! are written under the test's temporary folder in `target/`.
//!
//! Without Chromium the test says `skipped: <test>: <reason>`; with
//! `BEDPOSE_REQUIRE_REFERENCES=1` (CI) it fails instead.

use crate::util::{bedpose, KillOnDrop};
use bedpose::core::reference::REQUIRE_ENV;
use bedpose::data::{Posture, Subset, MARKER_NAMES};
use bedpose::results::{McSamples, PredictionTable, Provenance, Showcase, UnitRecord};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const FK_NAMES: [&str; 8] = [
    "neck",
    "r_shoulder",
    "l_shoulder",
    "upper_spine",
    "lower_spine",
    "pelvis",
    "r_hip",
    "l_hip",
];

/// A plausible body in the mat frame (mm) for frame `f` of `posture`: the wrists sweep with f.
fn truth(posture: Posture, f: u32) -> Vec<[f64; 3]> {
    let s = f as f64 * 12.0;
    let mut m = vec![
        [650.0, 1950.0, 150.0],
        [650.0, 1700.0, 140.0],
        [400.0, 1500.0, 80.0],
        [900.0, 1500.0, 80.0],
        [350.0 - s, 1250.0, 90.0],
        [1000.0 + s, 1250.0, 90.0],
        [480.0, 850.0, 120.0],
        [840.0, 850.0, 120.0],
        [420.0, 420.0, 70.0],
        [920.0, 420.0, 70.0],
    ];
    if posture == Posture::Seated {
        // Upper body on the raised head rest (hinge near y = 1390 mm).
        for p in m.iter_mut().take(6) {
            let d = p[1] - 1390.0;
            p[2] += d * 0.85;
            p[1] = 1390.0 + d * 0.5;
        }
    }
    m
}

fn posture_of(f: u32) -> Posture {
    if f < 12 {
        Posture::Supine
    } else {
        Posture::Seated
    }
}

/// Error offset of (method base, frame, joint) along x, mm.
fn offset(base: f64, f: u32, j: usize) -> f64 {
    base + (f as f64 * 3.0) % 40.0 + j as f64 * 2.0
}

fn table(participant: u32, base: f64, std: bool) -> PredictionTable {
    let mut t = PredictionTable::default();
    for f in 0..24u32 {
        let posture = posture_of(f);
        let gt = truth(posture, f);
        for (j, g) in gt.iter().enumerate() {
            let e = offset(base, f, j);
            t.participant.push(participant);
            t.frame.push(f * 10);
            t.posture.push(posture);
            t.subset.push(Subset::Main);
            t.motion.push(
                if posture == Posture::Supine {
                    "arm_sweep"
                } else {
                    "seated_reach"
                }
                .into(),
            );
            t.joint.push(MARKER_NAMES[j].into());
            t.joint_index.push(j as u32);
            t.gt_mm.push(*g);
            t.pred_mm.push([g[0] + e, g[1], g[2]]);
            t.std_mm.push(std.then_some(5.0 + j as f64));
            t.error_mm.push(e);
        }
    }
    t
}

fn showcase(participant: u32, f: u32, base: f64, mc: bool, fk: bool) -> Showcase {
    let posture = posture_of(f);
    let gt = truth(posture, f);
    let pred: Vec<[f32; 3]> = gt
        .iter()
        .enumerate()
        .map(|(j, g)| [(g[0] + offset(base, f, j)) as f32, g[1] as f32, g[2] as f32])
        .collect();
    let extra: Vec<[f32; 3]> = if fk {
        vec![
            [650.0, 1850.0, 140.0],
            [480.0, 1750.0, 110.0],
            [820.0, 1750.0, 110.0],
            [650.0, 1600.0, 120.0],
            [650.0, 1350.0, 110.0],
            [650.0, 1150.0, 110.0],
            [560.0, 1100.0, 110.0],
            [740.0, 1100.0, 110.0],
        ]
    } else {
        vec![]
    };
    let mut names: Vec<String> = MARKER_NAMES.iter().map(|s| s.to_string()).collect();
    let mut joints = pred.clone();
    if fk {
        names.extend(FK_NAMES.iter().map(|s| s.to_string()));
        joints.extend(extra.iter().copied());
    }
    Showcase {
        participant,
        frame: f * 10,
        posture: posture.name().into(),
        motion: "m".into(),
        pressure: (0..64 * 27)
            .map(|k| ((k / 27) as f32 * 1.7 + (k % 27) as f32) % 100.0)
            .collect(),
        rows: 64,
        cols: 27,
        gt_mm: gt
            .iter()
            .map(|g| [g[0] as f32, g[1] as f32, g[2] as f32])
            .collect(),
        pred_mm: pred,
        extra_joint_names: if fk {
            FK_NAMES.iter().map(|s| s.to_string()).collect()
        } else {
            vec![]
        },
        extra_pred_mm: extra,
        mc: mc.then(|| McSamples {
            test_index: f as usize,
            joint_names: names,
            samples_mm: (0..6)
                .map(|v| {
                    joints
                        .iter()
                        .map(|p| [p[0] + 9.0 * v as f32 - 25.0, p[1] + 5.0 * v as f32, p[2]])
                        .collect()
                })
                .collect(),
        }),
    }
}

fn write_results(root: &Path) {
    let methods = [
        (
            "knn",
            serde_json::json!({"kind": "knn"}),
            60.0,
            false,
            false,
        ),
        (
            "direct",
            serde_json::json!({"kind": "direct"}),
            45.0,
            true,
            false,
        ),
        (
            "kin_regr",
            serde_json::json!({"kind": "kinematic", "lengths": "regressed"}),
            40.0,
            true,
            true,
        ),
    ];
    for (spec, model, base, mc, fk) in methods {
        for participant in [9u32, 10] {
            let fold = format!("p{participant}");
            let hash = format!("{spec}{participant}0123456789");
            let dir = root.join(spec).join(&hash);
            std::fs::create_dir_all(&dir).unwrap();
            table(participant, base, mc)
                .write_parquet(&dir.join(format!("fold-{fold}.parquet")))
                .unwrap();
            let record = UnitRecord {
                hash,
                spec_name: spec.into(),
                point: String::new(),
                fold_id: fold.clone(),
                model_kind: model["kind"].as_str().unwrap().into(),
                profile: "quick".into(),
                description: String::new(),
                train_participants: vec![11, 12],
                test_participants: vec![participant],
                n_train_frames: 100,
                n_test_frames: 24,
                epochs: Some(2),
                seed: 1,
                dataset_hash: "d0d1d2d3d4d5d6d7d8d9".into(),
                dataset_kind: "simulated".into(),
                dataset_source: "preset tiny".into(),
                code_version: "0.1.0+test".into(),
                spec: serde_json::json!({ "model": model }),
                provenance: Provenance {
                    git_revision: "abc1234".into(),
                    ..Default::default()
                },
                loss_curve: vec![],
                timings: Default::default(),
                info: Default::default(),
                showcase: vec![
                    showcase(participant, 3, base, mc, fk),
                    showcase(participant, 15, base, mc, fk),
                ],
            };
            record
                .write(&dir.join(format!("fold-{fold}.json")))
                .unwrap();
        }
    }
}

/// Chromium's executable, or why there is none.
fn chromium() -> Result<PathBuf, String> {
    let candidates = ["chromium", "chromium-browser", "google-chrome"];
    for c in candidates {
        if let Ok(o) = Command::new(c).arg("--version").output() {
            if o.status.success() {
                return Ok(PathBuf::from(c));
            }
        }
    }
    Err(format!(
        "no headless browser found ({}; `apt-get install chromium`)",
        candidates.join(", ")
    ))
}

/// Run Chromium headless on `url` with everything that could reach the network switched off;
/// returns its stdout. `extra` adds flags (`--dump-dom`, `--screenshot=…`).
fn run_chromium(exe: &Path, profile: &Path, url: &str, extra: &[String]) -> String {
    let mut cmd = Command::new(exe);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        "--host-resolver-rules=MAP * ~NOTFOUND",
        "--virtual-time-budget=8000",
    ])
    .arg(format!("--user-data-dir={}", profile.display()))
    .args(extra)
    .arg(url)
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    let child = cmd.spawn().expect("start chromium");
    let mut child = KillOnDrop(child);
    let drain = |r: Option<Box<dyn std::io::Read + Send>>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            if let Some(mut r) = r {
                r.read_to_string(&mut s).ok();
            }
            s
        })
    };
    let out = drain(child.0.stdout.take().map(|r| Box::new(r) as _));
    let err = drain(child.0.stderr.take().map(|r| Box::new(r) as _));
    let status = crate::util::wait_timeout(&mut child.0, 120);
    let (out, err) = (out.join().unwrap(), err.join().unwrap());
    assert!(status.success(), "chromium failed ({status}):\n{err}");
    out
}

/// The text of `<pre id="selftest-result">…</pre>` in a dumped DOM, entities decoded.
fn selftest_json(dom: &str) -> serde_json::Value {
    let start = dom.find("<pre id=\"selftest-result\">").unwrap_or_else(|| {
        panic!(
            "no visible #selftest-result in the dumped DOM:\n{}",
            &dom[..dom.len().min(2000)]
        )
    });
    let body = &dom[start + "<pre id=\"selftest-result\">".len()..];
    let body = &body[..body.find("</pre>").expect("</pre>")];
    let text = body
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&#39;", "'")
        .replace("&nbsp;", "\u{a0}")
        .replace("&amp;", "&");
    serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("selftest result is not JSON ({e}): {text}"))
}

fn csv(path: &Path) -> Vec<Vec<String>> {
    let split = |l: &str| {
        let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
        let mut chars = l.chars().peekable();
        while let Some(c) = chars.next() {
            match c {
                '"' if quoted && chars.peek() == Some(&'"') => {
                    cur.push('"');
                    chars.next();
                }
                '"' => quoted = !quoted,
                ',' if !quoted => out.push(std::mem::take(&mut cur)),
                c => cur.push(c),
            }
        }
        out.push(cur);
        out
    };
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(split)
        .collect()
}

fn report_html(res: &Path, out: &Path) {
    let o = bedpose()
        .arg("report")
        .arg(res)
        .arg("--results")
        .arg(res)
        .arg("--out")
        .arg(out)
        .arg("--html")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("browsable page:"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}

/// The page is self-contained and deterministic: no external reference, the same bytes twice.
#[test]
fn html_page_is_self_contained_and_deterministic() {
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("res");
    write_results(&res);
    report_html(&res, &tmp.path().join("a"));
    report_html(&res, &tmp.path().join("b"));
    let a = std::fs::read(tmp.path().join("a/index.html")).unwrap();
    let b = std::fs::read(tmp.path().join("b/index.html")).unwrap();
    assert!(a == b, "two reports of the same results differ");
    let page = String::from_utf8(a).unwrap();
    for bad in [
        "<script src",
        "<link",
        "@import",
        "url(http",
        "src=\"http",
        "href=\"http",
    ] {
        assert!(!page.contains(bad), "the page references `{bad}`");
    }
    // Every unit links to its folder, relative to the page.
    assert!(
        page.contains("href=\"../res/kin_regr/kin_regr100123456789/\""),
        "no unit link"
    );
    // The figures are inlined, the pressure maps are not (the browser shows them).
    assert!(page.contains("<figure id=\"fig-per_joint_supine\">"));
    assert!(!page.contains("fig-pressure_supine"));
    assert!(
        page.contains("Cut-down profile (quick)"),
        "no budget banner"
    );
    // The findings, tested per held-out participant, lead the tables: every cell is the one of
    // findings.csv (its first columns), and the paper's pooled tests come after, labelled.
    let want = csv(&tmp.path().join("a/findings.csv"));
    assert!(want.len() > 1, "no findings: {want:?}");
    let start = page
        .find("<table id=\"findings\"")
        .expect("a findings table");
    let end = start + page[start..].find("</table>").unwrap();
    let unesc = |x: &str| {
        x.replace("&quot;", "\"")
            .replace("&#39;", "'")
            .replace("&lt;", "<")
            .replace("&gt;", ">")
            .replace("&amp;", "&")
    };
    let rows: Vec<Vec<String>> = page[start..end]
        .split("<tr>")
        .skip(2)
        .map(|r| {
            r.split("data-raw=\"")
                .skip(1)
                .map(|c| unesc(&c[..c.find('"').unwrap()]))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), want.len() - 1);
    for (got, w) in rows.iter().zip(&want[1..]) {
        assert_eq!(got.len(), 14);
        assert_eq!(got[..], w[..14]);
    }
    let sig = page
        .find("The paper's significance tests")
        .expect("the paper's tests, labelled");
    assert!(start < sig && page[sig..].contains("independent"));
    // Without --html no page.
    let o = bedpose()
        .arg("report")
        .arg(&res)
        .arg("--out")
        .arg(tmp.path().join("c"))
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(!tmp.path().join("c/index.html").exists());
}

#[test]
fn html_page_in_a_headless_browser() {
    let test = "html::html_page_in_a_headless_browser";
    let exe = match chromium() {
        Ok(p) => p,
        Err(why) => {
            if std::env::var(REQUIRE_ENV).is_ok_and(|v| v == "1") {
                panic!("{test}: cannot run: {why} ({REQUIRE_ENV}=1 forbids skipping)");
            }
            let _ = writeln!(std::io::stderr().lock(), "skipped: {test}: {why}");
            return;
        }
    };
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("res");
    write_results(&res);
    let out = tmp.path().join("figs");
    report_html(&res, &out);
    let page = out.join("index.html").canonicalize().unwrap();
    let url = format!("file://{}", page.display());

    let dom = run_chromium(
        &exe,
        &tmp.path().join("profile-1"),
        &format!("{url}?selftest=1"),
        &["--dump-dom".into()],
    );
    let r = selftest_json(&dom);
    assert_eq!(r["errors"], serde_json::json!([]), "script errors: {r}");

    // Table I: every shown column's cells are table1.csv's, the text its rounding.
    let want = csv(&out.join("table1.csv"));
    let t = &r["table1"];
    let headers: Vec<&str> = t["headers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h.as_str().unwrap())
        .collect();
    assert!(headers.len() >= 13, "{headers:?}");
    assert_eq!(headers[..], want[0][..headers.len()], "Table I headers");
    let rows = t["rows"].as_array().unwrap();
    assert_eq!(rows.len(), want.len() - 1, "Table I rows");
    for (i, row) in rows.iter().enumerate() {
        let cells = row.as_array().unwrap();
        assert_eq!(cells.len(), headers.len());
        for (k, c) in cells.iter().enumerate() {
            let raw = c["raw"].as_str().unwrap();
            let text = c["text"].as_str().unwrap();
            assert_eq!(
                raw,
                want[i + 1][k],
                "Table I row {i} `{}`: page {raw} vs table1.csv",
                headers[k]
            );
            if let (Ok(x), Ok(shown)) = (raw.parse::<f64>(), text.parse::<f64>()) {
                assert!(
                    (x - shown).abs() <= 0.005 + 1e-9,
                    "row {i} `{}`: shows {text} for {raw}",
                    headers[k]
                );
            }
        }
    }
    assert_eq!(r["sorted"], true, "sorting by Overall: {r}");

    // The viewer draws, a frame change redraws the skeleton, the MC cloud is drawn.
    assert!(
        r["canvas"]["colors"].as_u64().unwrap() > 20,
        "the canvas looks blank: {}",
        r["canvas"]
    );
    assert!(r["hits"].as_u64().unwrap() >= 20, "{r}");
    assert_eq!(r["frame_changed"], true, "another frame drew the same: {r}");
    assert_ne!(r["frame"], r["frame_after"]);
    assert!(
        r["hover"].as_str().unwrap_or("").contains("error"),
        "hover: {}",
        r["hover"]
    );
    assert!(r["mc_points"].as_u64().unwrap() > 0, "no MC cloud: {r}");
    assert_eq!(r["fk_points"], 8, "the FK's unlabelled joints: {r}");
    assert_eq!(r["mc_frame"][0], "kin_regr", "{r}");
    assert_eq!(r["methods"], 3);
    assert_eq!(
        r["orbit"],
        serde_json::json!({"yaw": true, "zoom": true, "redrawn": true}),
        "dragging and the wheel: {r}"
    );
    let played = r["played"].as_u64().unwrap();
    assert!(
        (5..=9).contains(&played),
        "1 s of play at 7 Hz stepped {played} frames"
    );

    // No network: no resource was fetched and nothing was blocked.
    assert_eq!(r["resources"], serde_json::json!([]), "requests: {r}");
    assert_eq!(r["violations"], serde_json::json!([]), "blocked: {r}");

    // Screenshots, to look at: the table, and the viewer on a seated showcase frame with MC.
    let shots = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("html-report");
    std::fs::create_dir_all(&shots).unwrap();
    for (name, query) in [
        ("table.png", "?section=tables"),
        (
            "viewer-supine.png",
            "?section=browser&method=direct&p=10&f=30",
        ),
        (
            "viewer-seated.png",
            "?section=browser&method=kin_regr&p=9&f=150",
        ),
    ] {
        let png = shots.join(name);
        let _ = std::fs::remove_file(&png);
        run_chromium(
            &exe,
            &tmp.path().join(format!("profile-{name}")),
            &format!("{url}{query}"),
            &[
                format!("--screenshot={}", png.display()),
                "--window-size=1400,1000".into(),
                "--hide-scrollbars".into(),
            ],
        );
        let n = std::fs::metadata(&png).map(|m| m.len()).unwrap_or(0);
        assert!(n > 20_000, "{}: {n} bytes", png.display());
        let _ = writeln!(std::io::stderr().lock(), "screenshot: {}", png.display());
    }
}
