//! The shipped profiles: in `experiments/quick/` every method sees the same study, the same folds
//! and the same training and test frames (one shared base), so that a difference between two rows
//! of its Table I is a difference between methods, not between budgets.

use std::path::Path;

/// The resolved JSON of each spec directly in `experiments/<dir>/`, sorted by file name.
fn resolved(dir: &str) -> Vec<(String, serde_json::Value)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("experiments")
        .join(dir);
    let mut specs: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    specs.sort();
    specs
        .iter()
        .map(|p| {
            let f = bedpose::spec::load(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert_eq!(f.points.len(), 1, "{}", p.display());
            (p.display().to_string(), f.points[0].spec.to_json())
        })
        .collect()
}

/// The quick profile runs the paper's whole protocol: all ten leave-one-participant-out folds and
/// every main-set training frame, for every method.
#[test]
fn the_quick_profile_holds_out_all_ten_participants_and_trains_on_every_frame() {
    let specs = resolved("quick");
    assert_eq!(specs.len(), 6);
    for (p, j) in &specs {
        let holdout: Vec<u64> = j["folds"]["holdout"]
            .as_array()
            .unwrap_or_else(|| panic!("{p}: folds.holdout"))
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(holdout, (9..=18).collect::<Vec<u64>>(), "{p}");
        assert_eq!(j["data"]["train_stride"], 1, "{p}");
    }
}

/// Every training frame is drawn at least once over each quick ConvNet's run: the epochs cover
/// the spec's `epoch_subsets`, and the batching code's per-epoch draw, on a fold of the tiny
/// study, leaves no frame out and keeps each epoch balanced per participant.
#[test]
fn every_training_frame_is_drawn_over_a_quick_convnet_run() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let ds = bedpose::data::Dataset::load(&crate::util::tiny(tmp.path())).expect("load tiny");
    // The training set of the first cross-validation fold: everyone but the first participant.
    let participant: Vec<u32> = ds
        .participants
        .iter()
        .skip(1)
        .flat_map(|p| std::iter::repeat_n(p.id, p.n_frames()))
        .collect();
    let mut convnets = 0;
    for (p, j) in resolved("quick") {
        if !matches!(j["model"]["kind"].as_str(), Some("direct" | "kinematic")) {
            continue;
        }
        convnets += 1;
        let epochs = j["train"]["epochs"].as_u64().unwrap() as usize;
        let k = j["train"]["epoch_subsets"].as_u64().unwrap_or(1) as usize;
        assert!(k > 1, "{p}: the quick ConvNets cut the work per epoch");
        assert!(epochs >= k, "{p}: {epochs} epochs cannot cover {k} subsets");
        let seed = j["seed"].as_u64().unwrap();
        let mut seen = vec![0usize; participant.len()];
        for e in 0..epochs {
            let f = bedpose::models::convnet::batching::epoch_frames(&participant, k, e, seed);
            for &i in &f {
                seen[i] += 1;
            }
            // Balanced: each participant gives ⌊n/k⌋ or ⌈n/k⌉ frames to every epoch.
            for q in ds.participants.iter().skip(1) {
                let got = f.iter().filter(|&&i| participant[i] == q.id).count();
                let n = q.n_frames();
                assert!(
                    got == n / k || got == n.div_ceil(k),
                    "{p}: epoch {e}, p{}: {got} of {n}",
                    q.id
                );
            }
        }
        assert!(seen.iter().all(|&c| c >= 1), "{p}: a frame was never drawn");
    }
    assert_eq!(convnets, 3);
}

/// `experiments/quick-v2/` keeps the quick budget the second version of the study was reported
/// with (three folds, every 8th frame, a constant rate, preset `paper-v2`), so that its units keep
/// their hashes and the ablations that build on it stay reproducible.
#[test]
fn the_quick_v2_profile_keeps_the_second_versions_budget() {
    let specs = resolved("quick-v2");
    assert_eq!(specs.len(), 6);
    for (p, j) in &specs {
        assert_eq!(j["data"]["simulate"]["preset"], "paper-v2", "{p}");
        assert_eq!(j["folds"]["holdout"], serde_json::json!([9, 13, 17]), "{p}");
        assert_eq!(
            (&j["data"]["train_stride"], &j["data"]["test_stride"]),
            (&8.into(), &8.into()),
            "{p}"
        );
        assert!(j["train"].get("epoch_subsets").is_none(), "{p}");
        assert!(j["train"].get("lr_schedule").is_none(), "{p}");
    }
}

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
        // The augmentation shared by all six (the baselines never scale, by design).
        let aug = &j["augment"];
        let shared_aug = serde_json::json!({
            "flip": aug["flip"], "shift": aug["shift"], "shift_sigma_taxels": aug["shift_sigma_taxels"],
            "shift_max_taxels": aug["shift_max_taxels"], "noise": aug["noise"],
            "noise_sigma": aug["noise_sigma"], "noise_max": aug["noise_max"],
            "seated_rule": aug["seated_rule"],
        });
        assert_eq!(
            (aug["shift_sigma_taxels"].as_f64(), aug["noise"].as_bool()),
            (Some(1.0), Some(true)),
            "{}: the paper's shift sigma (1 taxel) and noise for every method",
            p.display()
        );
        let key = serde_json::json!({ "data": j["data"], "folds": j["folds"], "seed": j["seed"], "augment": shared_aug });
        match &seen {
            None => seen = Some((p.display().to_string(), key)),
            Some((first, k)) => assert_eq!(
                k,
                &key,
                "{} and {first} differ in their data, folds, seed or augmentation",
                p.display()
            ),
        }
    }
}

/// `experiments/quick-v1/` is the quick profile on the first version of the study: each spec
/// resolves to its quick twin with only the study's preset changed. (`experiments/quick-v2/` is
/// not: it keeps the budget the second version was reported with; its test is below.)
#[test]
fn the_quick_v1_specs_differ_from_quick_only_in_the_study() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
    let mut n = 0;
    for e in std::fs::read_dir(root.join("quick-v1")).expect("experiments/quick-v1") {
        let p = e.expect("entry").path();
        if p.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        n += 1;
        let load = |p: &Path| {
            let f = bedpose::spec::load(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert_eq!(f.points.len(), 1);
            f.points[0].spec.to_json()
        };
        let mut v1 = load(&p);
        let mut quick = load(&root.join("quick").join(p.file_name().unwrap()));
        assert_eq!(
            v1["data"]["simulate"]["preset"],
            "paper-v1",
            "{}",
            p.display()
        );
        assert_eq!(quick["data"]["simulate"]["preset"], "paper");
        for j in [&mut v1, &mut quick] {
            j["data"]["simulate"]["preset"] = serde_json::Value::Null;
            j["name"] = serde_json::Value::Null;
        }
        assert_eq!(v1, quick, "{}", p.display());
    }
    assert_eq!(n, 6);
}
