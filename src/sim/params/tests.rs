//! Tests of the parameters: presets, merging, hashing and the size bounds.

use super::*;

#[test]
fn presets_validate_and_roundtrip() {
    for name in PRESETS {
        let p = SimParams::preset(name).unwrap();
        p.validate().unwrap();
        let t = p.to_table().unwrap();
        let back: SimParams = toml::Value::Table(t).try_into().unwrap();
        assert_eq!(back, p);
    }
}

#[test]
fn table_overrides_merge_and_unknown_keys_are_named() {
    let t: toml::Table =
        toml::from_str("preset = \"tiny\"\nseed = 5\n[sensor]\nnoise_sd = 0\n").unwrap();
    let p = SimParams::from_table(&t).unwrap();
    assert_eq!(p.seed, 5);
    assert_eq!(p.sensor.noise_sd, 0.0);
    assert_eq!(p.participants.n_cv, 3);
    assert_eq!(p.sensor.subsamples, SimParams::default().sensor.subsamples);

    let t: toml::Table = toml::from_str("[sensor]\nnoize_sd = 1.0\n").unwrap();
    let e = SimParams::from_table(&t).unwrap_err().to_string();
    assert!(
        e.contains("sensor.noize_sd") && e.contains("did you mean `noise_sd`"),
        "{e}"
    );

    let t: toml::Table = toml::from_str("[participants]\nweight_min_kg = -3.0\n").unwrap();
    let e = SimParams::from_table(&t).unwrap_err().to_string();
    assert!(
        e.contains("participants.weight_min_kg") && e.contains("positive"),
        "{e}"
    );

    let t: toml::Table = toml::from_str("[mat]\nrows = 0\n").unwrap();
    let e = SimParams::from_table(&t).unwrap_err().to_string();
    assert!(e.contains("mat.rows"), "{e}");

    let t: toml::Table = toml::from_str("preset = \"papr\"").unwrap();
    let e = SimParams::from_table(&t).unwrap_err().to_string();
    assert!(e.contains("did you mean `paper`"), "{e}");
}

/// The hashes of the presets that existed before the third version, pinned: results caches and
/// the golden snapshots are keyed by them, so a new parameter must stay out of their
/// serialisation while it is off.
#[test]
fn earlier_presets_keep_their_hashes() {
    for (name, want) in [
        (
            "paper-v2",
            "9f5fbf761c921a2af0ca70edda9cc495db2eb73f7434fe6c8d764242c8c7c290",
        ),
        (
            "paper-v1",
            "76cff719865e76d1117bf2fa7e6ae80b8a18a53d6ec8b6d8c1d66e6c31daebee",
        ),
        (
            "tiny",
            "6974ec5150b11153a273cabac2fda21613908c38d53ad06e7857c6c24fd651e4",
        ),
    ] {
        let p = SimParams::preset(name).unwrap();
        assert_eq!(p.hash(), want, "preset {name}");
        let json = serde_json::to_string(&p).unwrap();
        for key in ["measurement", "hysteresis", "span_ranges"] {
            assert!(!json.contains(key), "{name} serialises {key}");
        }
    }
    // The third version's keys are serialised, so its hash differs.
    let v3 = SimParams::preset("paper-v3").unwrap();
    let json = serde_json::to_string(&v3).unwrap();
    assert!(json.contains("\"measurement\"") && json.contains("\"hysteresis\""));
    assert_ne!(v3.hash(), SimParams::preset("paper-v2").unwrap().hash());
    // `paper` names the third version now, under the same hash as `paper-v3`.
    assert_eq!(v3.hash(), SimParams::preset("paper").unwrap().hash());
    // The same through a spec's `[simulate]` table, which names the preset it asks for.
    let from = |name: &str| {
        let t: toml::Table = toml::from_str(&format!("preset = \"{name}\"")).unwrap();
        SimParams::from_table(&t).unwrap().hash()
    };
    assert_eq!(from("paper"), v3.hash());
    assert_eq!(from("paper-v3"), v3.hash());
    assert_eq!(
        from("paper-v2"),
        "9f5fbf761c921a2af0ca70edda9cc495db2eb73f7434fe6c8d764242c8c7c290"
    );
    assert_eq!(from("tiny"), SimParams::preset("tiny").unwrap().hash());
    let empty = SimParams::from_table(&toml::Table::new()).unwrap();
    assert_eq!(empty.hash(), v3.hash(), "no preset: the default, `paper`");
}

/// Every third-version key can be set on a preset that leaves it out, and a bad value is named.
#[test]
fn third_version_keys_merge_onto_any_preset_and_are_checked() {
    let t: toml::Table = toml::from_str(
        "preset = \"tiny\"\n[measurement]\nplacement_sd_m = 0.02\n[sensor]\nhysteresis = 0.1\nhysteresis_tau_s = 2.0\n[participants]\nspan_ranges = true\n",
    )
    .unwrap();
    let p = SimParams::from_table(&t).unwrap();
    assert_eq!(p.measurement.placement_sd_m, 0.02);
    assert_eq!(p.sensor.hysteresis_tau_s, 2.0);
    assert!(p.participants.span_ranges);
    let back = p.to_table().unwrap();
    let again: SimParams = toml::Value::Table(back).try_into().unwrap();
    assert_eq!(again, p);
    for (text, key) in [
        (
            "[measurement]\nplacement_sd_m = -0.01",
            "measurement.placement_sd_m",
        ),
        ("[measurement]\nscan_s = nan", "measurement.scan_s"),
        ("[measurement]\nscan_s = 0.5", "measurement.scan_s"),
        ("[measurement]\nswap_share = 1.5", "measurement.swap_share"),
        (
            "[measurement]\nfault_rate_per_frame = 0.01\nfault_min_frames = 0",
            "measurement.fault_min_frames",
        ),
        (
            "[measurement]\nregistration_rot_sd_deg = inf",
            "measurement.registration_rot_sd_deg",
        ),
        (
            "[measurement]\nplacment_sd_m = 0.01",
            "measurement.placment_sd_m",
        ),
        ("[sensor]\nhysteresis = 0.2", "sensor.hysteresis_tau_s"),
        (
            "[sensor]\nhysteresis = 0.9\nhysteresis_tau_s = 1.0",
            "sensor.hysteresis",
        ),
        (
            "[participants]\nspan_ranges = 3",
            "participants.span_ranges",
        ),
    ] {
        // On the second version, which leaves the third version's keys off.
        let t: toml::Table = toml::from_str(&format!("preset = \"paper-v2\"\n{text}")).unwrap();
        let e = SimParams::from_table(&t).unwrap_err();
        assert!(e.is_input());
        let e = e.to_string();
        assert!(e.contains(&format!("`{key}`")), "{text}: {e}");
    }
}

#[test]
fn hash_changes_with_any_field() {
    let a = SimParams::default();
    let mut b = a.clone();
    assert_eq!(a.hash(), b.hash());
    b.sensor.crosstalk += 0.01;
    assert_ne!(a.hash(), b.hash());
}

#[test]
fn size_bounds_are_named_and_checked_without_overflow() {
    let err = |text: &str| {
        let t: toml::Table = toml::from_str(text).unwrap();
        SimParams::from_table(&t).unwrap_err().to_string()
    };
    for (text, key, reason) in [
        ("[mat]\nrows = 100000000000", "`mat.rows`", "MAX_MAT_SIDE"),
        ("[mat]\ncols = 100000000000", "`mat.cols`", "MAX_MAT_SIDE"),
        (
            "[mat]\nrows = 4294967296\ncols = 4294967296",
            "`mat.rows`",
            "MAX_MAT_SIDE",
        ),
        ("[mat]\nrows = 2000\ncols = 2000", "`mat.rows`", "MAX_MAT_TAXELS"),
        ("[mat]\npad = 1000000000000", "`mat.pad`", "MAX_MAT_PAD"),
        (
            "[mat]\nrows = 1000\ncols = 1000\npad = 256",
            "`mat.pad`",
            "MAX_PADDED_TAXELS",
        ),
        ("[bed]\nmargin_taxels = 100000", "`bed.margin_taxels`", "MAX_BED_MARGIN_TAXELS"),
        (
            "[sensor]\nsubsamples = 100000",
            "`sensor.subsamples`",
            "MAX_SENSOR_SUBSAMPLES",
        ),
        (
            "[mat]\nrows = 1000\ncols = 1000\n[sensor]\nsubsamples = 16",
            "`sensor.subsamples`",
            "MAX_CONTACT_SUBPOINTS",
        ),
        (
            "[participants]\nn_cv = 9223372036854775807\nn_design = 9223372036854775807",
            "`participants.n_design`",
            "MAX_PARTICIPANTS",
        ),
        (
            "[participants]\nn_cv = 150\nn_design = 150",
            "`participants.n_cv`",
            "MAX_PARTICIPANTS",
        ),
        (
            "[participants]\nfirst_id = 4000000000",
            "`participants.first_id`",
            "MAX_PARTICIPANT_ID",
        ),
        (
            "[motion]\nleg_air_frames = 9223372036854775807",
            "`motion.leg_air_frames`",
            "MAX_FRAMES_PER_MOTION",
        ),
        (
            "[motion]\narm_sweep_frames = 60000\nelbow_flex_frames = 60000",
            "`motion.arm_sweep_frames`",
            "MAX_FRAMES_PER_SIDE",
        ),
        (
            "[mat]\nrows = 1000\ncols = 1000\npad = 0\n[bed]\nmargin_taxels = 0\n[sensor]\nsubsamples = 1",
            "`motion.arm_sweep_frames`",
            "MAX_STUDY_PRESSURE_VALUES",
        ),
        ("[body]\ntrunk_capsules = 1000", "`body.trunk_capsules`", "MAX_TRUNK_CAPSULES"),
        (
            "[mat]\npitch_m = 0.00001\n[sensor]\ncover_spread_m = 0.01",
            "`sensor.cover_spread_m`",
            "2 taxel pitches",
        ),
        ("[motion.habits]\ntempo = [1.2, 0.9]", "`motion.habits.tempo`", "low < high"),
        ("[motion.habits]\ntempo = [1.0]", "`motion.habits.tempo`", ""),
        ("[body]\nheel_gain = nan", "`body.heel_gain`", "0–50"),
        (
            "[contact]\noverlap_iterations = 1000",
            "`contact.overlap_iterations`",
            "MAX_OVERLAP_ITERATIONS",
        ),
        // A type error names its key too.
        ("[mat]\nrows = 1e11", "`mat.rows`", "expected integer"),
        ("seed = -1", "`seed`", "u64"),
    ] {
        let e = err(text);
        assert!(e.contains(key) && e.contains(reason), "{text}: {e}");
    }
    // The paper's protocol with the most participants allowed fits the study bound.
    let t: toml::Table =
        toml::from_str("[participants]\nn_design = 100\nn_cv = 100\nfirst_id = 2").unwrap();
    SimParams::from_table(&t).unwrap();
}
