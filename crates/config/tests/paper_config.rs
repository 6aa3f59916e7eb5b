use std::path::PathBuf;

use tpgp_config::{AttractionSet, Config, ConfigError};

fn paper_toml() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper.toml")
}

#[test]
fn paper_toml_states_the_papers_values() {
    let cfg = Config::from_file(paper_toml()).unwrap();
    // The file writes every key out; it must agree with the built-in defaults.
    assert_eq!(cfg, Config::default());
    assert_eq!(cfg.planner.frames, 40);
    assert_eq!(cfg.planner.sigma, 10.0);
    assert_eq!(cfg.planner.gamma, [15.0, 1.0]);
    assert_eq!(cfg.jto.omega, [100.0, 20.0, 0.2]);
    assert_eq!(cfg.jto.iters, 50);
    assert_eq!(cfg.jto.attraction, AttractionSet::Palmar);
    assert_eq!(cfg.jto.translation_step, 0.1);
    assert_eq!(cfg.jto.steps(), [0.1, 1.0]);
    assert_eq!(cfg.planner.lr, 2e-2);
    assert_eq!(cfg.planner.max_iters, 200);
    assert_eq!(cfg.planner.early_stop, 1e-3);
    assert_eq!(cfg.hposer.dim_z, 5);
    assert_eq!(cfg.hposer.lr, 1e-4);
    assert_eq!(cfg.hposer.batch_size, 128);
    assert_eq!(cfg.hposer.epochs, 6);
    assert_eq!(cfg.metrics.voxel_size, 0.005);
    assert!((cfg.planner.palm_cos_threshold() - 3f64.sqrt() / 2.0).abs() < 1e-12);
    assert!((cfg.sim.dt - 1.0 / 240.0).abs() < 1e-15);
}

#[test]
fn every_key_of_paper_toml_is_known() {
    // Round trip: writing the defaults out and reading them back is lossless.
    let text = Config::default().to_toml_string();
    let back = Config::from_toml_str(&text, "roundtrip").unwrap();
    assert_eq!(back, Config::default());
}

fn err(text: &str) -> String {
    Config::from_toml_str(text, "bad.toml")
        .unwrap_err()
        .to_string()
}

#[test]
fn unknown_key_is_rejected_by_name() {
    let e = err("[planner]\nlearning_rate = 0.1\n");
    assert!(e.contains("bad.toml"), "{e}");
    assert!(e.contains("learning_rate"), "{e}");
    let e = err("sede = 3\n");
    assert!(e.contains("sede"), "{e}");
    let e = err("[plannr]\nframes = 3\n");
    assert!(e.contains("plannr"), "{e}");
}

#[test]
fn out_of_range_values_name_their_key() {
    let cases = [
        ("[planner]\nlr = -0.1\n", "planner.lr"),
        // Sizes a typo makes absurd: refused before anything is allocated.
        ("[planner]\nframes = 1000000000\n", "planner.frames"),
        ("[hposer]\nhidden = 3000000000\n", "hposer.hidden"),
        ("[metrics]\nvoxel_size = 1e-9\n", "metrics.voxel_size"),
        ("[grid]\ncell = 1e-7\n", "grid.cell"),
        ("[cem]\npopulation = 100000000\n", "cem.population"),
        (
            "[refinenet]\nbatch_size = 10000000\n",
            "refinenet.batch_size",
        ),
        ("[grasptta]\nglobal = 100000\n", "grasptta.global"),
        ("[planner]\nframes = 1\n", "planner.frames"),
        ("[planner]\nsigma = 0.0\n", "planner.sigma"),
        ("[hposer]\nlr = 0.0\n", "hposer.lr"),
        ("[hposer]\ndim_z = 0\n", "hposer.dim_z"),
        ("[hposer]\ndropout = 1.0\n", "hposer.dropout"),
        ("[jto]\nomega = [100.0, -1.0, 0.2]\n", "jto.omega[1]"),
        ("[jto]\ntranslation_step = 0.0\n", "jto.translation_step"),
        ("[jto]\norient_step = 0.0\n", "jto.orient_step"),
        ("[planner]\nclose_frames = 0\n", "planner.close_frames"),
        ("[metrics]\nvoxel_size = 0.5\n", "metrics.voxel_size"),
        ("[sim]\ndt = 0.0166\n", "sim.dt"),
        ("[sim]\nsuccess_height = 0.3\n", "sim.success_height"),
        ("device = \"gpu\"\n", "device"),
        ("[planner]\nlr = nan\n", "planner.lr"),
        (
            "[planner]\ninit_logit_accel = 30.0\n",
            "planner.init_logit_accel",
        ),
        ("[planner]\nclearance = -0.01\n", "planner.clearance"),
        ("[planner]\nclearance = 0.1\n", "planner.clearance"),
        (
            "[planner]\nclearance_ramp = 0.0\n",
            "planner.clearance_ramp",
        ),
        (
            "[planner]\npreshape_open_deg = -5.0\n",
            "planner.preshape_open_deg",
        ),
        (
            "[planner]\npreshape_open_deg = 90.0\n",
            "planner.preshape_open_deg",
        ),
        (
            "[planner]\npreshape_knots = [0.8, 0.5]\n",
            "planner.preshape_knots",
        ),
        (
            "[planner]\npreshape_knots = [0.5, 1.0]\n",
            "planner.preshape_knots",
        ),
        (
            "[planner]\nfinger_path_degree = 1\n",
            "planner.finger_path_degree",
        ),
        (
            "[planner]\nfinger_path_degree = 41\n",
            "planner.finger_path_degree",
        ),
        (
            "[planner]\nextra_bends = [1.0, 2.5]\n",
            "planner.extra_bends[1]",
        ),
        (
            "[planner]\nextra_bends = [0.0, 0.1, 0.2, 0.3, 0.4, 0.6, 0.7, 0.8]\n",
            "planner.extra_bends",
        ),
    ];
    for (text, key) in cases {
        match Config::from_toml_str(text, "bad.toml") {
            Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key, "{text}"),
            other => panic!("{text}: expected an Invalid error for {key}, got {other:?}"),
        }
    }
}

#[test]
fn wrong_type_is_a_parse_error_naming_the_key() {
    let e = err("[planner]\nframes = \"forty\"\n");
    assert!(e.contains("frames"), "{e}");
    let e = err("[planner]\ngamma = [15.0]\n");
    assert!(e.contains("gamma"), "{e}");
    let e = err("[hposer]\nactivation = \"relu\"\n");
    assert!(e.contains("relu") && e.contains("silu"), "{e}");
    let e = err("[planner]\naccel_term = \"sqrt\"\n");
    assert!(e.contains("sqrt") && e.contains("ease_out"), "{e}");
    let e = err("[jto]\nattraction = \"palm\"\n");
    assert!(e.contains("attraction") && e.contains("fingers"), "{e}");
    for (name, set) in [
        ("fingers", AttractionSet::Fingers),
        ("tips", AttractionSet::Tips),
        ("palmar", AttractionSet::Palmar),
        ("pads", AttractionSet::Pads),
        ("five", AttractionSet::Five),
    ] {
        let text = format!("[jto]\nattraction = \"{name}\"\n");
        let cfg = Config::from_toml_str(&text, "t.toml").unwrap();
        assert_eq!(cfg.jto.attraction, set);
    }
}

#[test]
fn missing_file_names_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("nope.toml");
    let e = Config::from_file(&p).unwrap_err().to_string();
    assert!(e.contains("nope.toml"), "{e}");
}

#[test]
fn partial_config_keeps_the_papers_other_values() {
    let cfg = Config::from_toml_str("[jto]\nenabled = false\n", "ablation.toml").unwrap();
    assert!(!cfg.jto.enabled);
    assert_eq!(cfg.jto.omega, [100.0, 20.0, 0.2]);
    assert_eq!(cfg.planner, Config::default().planner);
}

#[test]
fn the_accelerating_terms_start_can_differ_from_the_decelerating_ones() {
    // By default (absent) every a and l starts at init_logit (−4), and the key is not
    // written out; set, a starts there.
    let same = Config::default();
    assert_eq!(same.planner.init_logit_accel, None);
    assert_eq!(same.planner.initial_logits(2), vec![-4.0; 4]);
    assert!(!same.to_toml_string().contains("init_logit_accel"));
    let mut low = Config::default();
    low.planner.init_logit_accel = Some(-8.0);
    assert_eq!(low.planner.initial_logits(2), vec![-8.0, -8.0, -4.0, -4.0]);
    let cfg = Config::from_toml_str(
        "[planner]\ninit_logit = -2.0\ninit_logit_accel = -8.0\n",
        "t.toml",
    )
    .unwrap();
    assert_eq!(
        cfg.planner.initial_logits(3),
        vec![-8.0, -8.0, -8.0, -2.0, -2.0, -2.0]
    );
    let back = Config::from_toml_str(&cfg.to_toml_string(), "roundtrip").unwrap();
    assert_eq!(back, cfg);
}

#[test]
fn the_full_size_training_config_changes_only_the_learned_baselines_epochs() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/refiners-full.toml");
    let cfg = Config::from_file(&p).unwrap();
    let d = Config::default();
    let epochs = [
        cfg.refinenet.epochs,
        cfg.grasptta.epochs,
        cfg.contactopt.epochs,
        cfg.goal.epochs,
        cfg.toch.epochs,
    ];
    assert_eq!(epochs, [1, 1, 1, 9, 3]);
    // With the epochs put back it is the default config: nothing else (planner, data,
    // networks' sizes, rates, min_steps) differs from what the default size trains with.
    let mut back = cfg.clone();
    back.refinenet.epochs = d.refinenet.epochs;
    back.grasptta.epochs = d.grasptta.epochs;
    back.contactopt.epochs = d.contactopt.epochs;
    back.goal.epochs = d.goal.epochs;
    back.toch.epochs = d.toch.epochs;
    assert_eq!(back, d);
}
