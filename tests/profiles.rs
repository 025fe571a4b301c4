//! The shipped profiles: in `experiments/quick/` every method sees the same study, the same folds
//! and the same training and test frames (one shared base), so that a difference between two rows
//! of its Table I is a difference between methods, not between budgets.

use std::path::Path;

#[test]
fn the_six_quick_specs_resolve_to_the_same_folds_and_frames() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/quick");
    let mut specs: Vec<_> = std::fs::read_dir(&dir)
        .expect("experiments/quick")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    specs.sort();
    assert_eq!(specs.len(), 6, "{specs:?}");
    let mut seen: Option<(String, serde_json::Value)> = None;
    for p in &specs {
        let f = bedpose::spec::load(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert_eq!(
            f.points.len(),
            1,
            "{}: a quick spec is one experiment",
            p.display()
        );
        let s = &f.points[0].spec;
        let j = s.to_json();
        let key = serde_json::json!({ "data": j["data"], "folds": j["folds"], "seed": j["seed"] });
        match &seen {
            None => seen = Some((p.display().to_string(), key)),
            Some((first, k)) => assert_eq!(
                k,
                &key,
                "{} and {first} differ in their data, folds or seed",
                p.display()
            ),
        }
    }
}
