//! The runner end to end on a small synthesised benchmark: records for every (method,
//! sample), a resumed run redoes nothing, a run killed mid-way (a record cut short)
//! finishes with the same records as an uninterrupted one, and the tables list what we
//! lack instead of dropping it.

use eval::{Method, RunSpec, Store};
use grasp_synth::{Workers, synthesise};
use tch::Device;

fn bench(cfg: &tpgp_config::Config) -> benchmark::Benchmark {
    let model = mano::open_hand();
    let objs: Vec<_> = benchmark::objects::named(0)
        .into_iter()
        .filter(|o| o.name == "ball")
        .collect();
    synthesise(model, cfg, objs, 3, &Workers::default(), |_, _| {})
        .unwrap()
        .0
}

/// The run's `report.html` (its tables, renders and motions) in headless Chromium: no
/// console or page errors, no network requests, the tables and images there, the
/// viewer's canvas drawn. Skipped without node, playwright-core and Chromium (`cargo
/// xtask test` installs them). Screenshots go to `TPGP_SCREENSHOT_DIR` when set.
fn report_opens_in_a_browser(run: &std::path::Path, records: &[eval::Record]) {
    let names = ["linear", "tpgp-nohposer"];
    let t = eval::tables::tables(records, &names, "a test run");
    let page = eval::report::write(run, "tpgp evaluation: a test run", &t.markdown).unwrap();
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.contains("<table>") && html.contains("class=\"motion\""));
    assert!(
        !html.contains("src=\"http") && !html.contains("src=\"//"),
        "nothing is fetched"
    );
    let Some(node_path) = test_fixtures::node::node_path("the browser check") else {
        return;
    };
    let shots = std::env::var_os("TPGP_SCREENSHOT_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| run.to_owned());
    std::fs::create_dir_all(&shots).unwrap();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/js/report_check.js");
    let text = test_fixtures::node::run(
        &node_path,
        &script,
        &[&page, &shots],
        &[("TPGP_REPORT_TIME", "0.9")],
    );
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    assert_eq!(v["errors"], serde_json::json!([]), "{text}");
    assert_eq!(v["requests"], serde_json::json!([]), "{text}");
    assert!(v["tables"].as_u64().unwrap() >= 3, "{text}");
    assert_eq!(v["motions"].as_u64().unwrap(), 2, "{text}");
    assert_eq!(v["images"].as_u64().unwrap(), 2, "{text}");
    let (painted, pixels) = (
        v["painted"].as_u64().unwrap(),
        v["pixels"].as_u64().unwrap(),
    );
    assert!(
        painted * 100 > pixels,
        "the viewer drew {painted} of {pixels} pixels: {text}"
    );
    assert_eq!(v["played"], true, "play did not advance the frame: {text}");
    assert_eq!(
        v["scrubbed"], true,
        "the slider did not go back to frame 1: {text}"
    );
    for k in ["page", "viewer"] {
        let png = std::path::PathBuf::from(v["shots"][k].as_str().unwrap());
        assert!(
            std::fs::metadata(&png).unwrap().len() > 1000,
            "{}",
            png.display()
        );
    }
}

#[test]
fn runs_resume_without_redoing_or_losing_work() {
    let mut cfg = tpgp_config::Config::default();
    cfg.synth.candidates_per_object = 12;
    cfg.synth.antipodal_candidates = 4;
    // Every candidate, then the 3 most diverse (the rounds would stop after the first
    // third): the JTO check below wants the spread of grasps it was written for.
    cfg.synth.rounds = 1;
    cfg.planner.max_iters = 15;
    cfg.jto.iters = 5;
    let b = bench(&cfg);
    assert!(
        b.samples.len() >= 2,
        "the ball should give at least two grasps"
    );
    let samples: Vec<usize> = (0..b.samples.len()).collect();
    let methods = vec![
        Method::Linear,
        Method::Tpgp {
            hposer: false,
            jto: true,
        },
    ];
    let dir = tempfile::tempdir().unwrap();
    fn spec<'a>(
        b: &'a benchmark::Benchmark,
        cfg: &'a tpgp_config::Config,
        methods: &[Method],
        samples: &[usize],
        out: &'a std::path::Path,
    ) -> RunSpec<'a> {
        RunSpec {
            bench: b,
            model: mano::open_hand(),
            cfg,
            methods: methods.to_vec(),
            samples: samples.to_vec(),
            prior: None,
            priors_by_dz: Vec::new(),
            trained: eval::Trained::default(),
            cache: None,
            out,
            device: Device::Cpu,
            renders: 1,
            gltf: 1,
            trajectories: 1,
            seeds: Vec::new(),
        }
    }
    let spec = |out| spec(&b, &cfg, &methods, &samples, out);
    let full = dir.path().join("full");
    let mut seen = 0;
    let store = eval::run(&spec(&full), |_, done, total| {
        seen += 1;
        assert!(done <= total);
    })
    .unwrap();
    let n = methods.len() * samples.len();
    assert_eq!(seen, n);
    assert_eq!(store.records.len(), n);
    for r in &store.records {
        assert!(r.tpv_cm3.is_finite() && r.gpv_cm3 >= 0.0 && r.se_cm_s3 >= 0.0);
        assert!(r.seconds >= 0.0 && r.batch == samples.len());
    }
    // One figure per method for the first sample, a readable PNG of the default size.
    for m in &methods {
        let png = full.join(format!("renders/{:05}_{}.png", samples[0], m.name()));
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
        let info = decoder.read_info().unwrap();
        assert_eq!(
            (info.info().width, info.info().height),
            (640, 480),
            "{}",
            png.display()
        );
    }
    assert_eq!(
        std::fs::read_dir(full.join("renders")).unwrap().count(),
        methods.len()
    );
    // One motion per method for the first sample: the straight line beside the plan
    // (linear alone for linear), at the planner's frame count.
    for (m, names) in [
        ("linear", vec!["linear"]),
        ("tpgp-nohposer", vec!["straight line", "tpgp-nohposer"]),
    ] {
        let glb = full.join(format!("motions/{:05}_{m}.glb", samples[0]));
        let shown = motion_gltf::read::read(&std::fs::read(&glb).unwrap()).unwrap();
        let got: Vec<&str> = shown.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(got, names, "{}", glb.display());
        assert!(
            shown
                .iter()
                .all(|s| s.frames.len() == cfg.planner.frames + 1)
        );
    }
    // The planned frames of the first sample, one file per method: T + 1 poses from the
    // sample's start; the straight line's last is the benchmark's stored target.
    let s0 = &b.samples[samples[0]];
    let flat = |p: &mano::pose::Pose| -> Vec<f64> {
        [&p.transl[..], &p.global_orient[..], &p.hand_pose[..]].concat()
    };
    let close = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(a, b)| (a - b).abs() < 1e-6);
    let dumped: Vec<_> = std::fs::read_dir(full.join("trajectories"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(dumped.len(), methods.len(), "{dumped:?}");
    for m in &methods {
        let suffix = format!("_{}.h5", m.name());
        let prefix = format!("{:05}_s", samples[0]);
        let file = dumped
            .iter()
            .find(|p| {
                let n = p.file_name().unwrap().to_string_lossy();
                n.starts_with(&prefix) && n.ends_with(&suffix)
            })
            .unwrap_or_else(|| panic!("no trajectory of {}: {dumped:?}", m.name()));
        let frames = mano::pose::read_trajectory(file).unwrap();
        assert_eq!(frames.len(), cfg.planner.frames + 1, "{}", file.display());
        assert!(close(&flat(&frames[0]), &s0.start), "{}", file.display());
        if *m == Method::Linear {
            let last = flat(frames.last().unwrap());
            assert!(close(&last, &s0.target), "{}", file.display());
            assert!(!close(&flat(&frames[1]), &s0.start));
        }
    }
    report_opens_in_a_browser(&full, &store.records);
    // The linear baseline ends exactly on the noisy target: its GPV is the target's.
    // JTO lowers the penetration of the same targets on average.
    let mean = |m: &str| {
        let v: Vec<f64> = store
            .records
            .iter()
            .filter(|r| r.method == m)
            .map(|r| r.gpv_cm3)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(
        mean("tpgp-nohposer") <= mean("linear"),
        "JTO made the targets worse"
    );

    // Re-running redoes nothing.
    let again = eval::run(&spec(&full), |_, _, _| panic!("nothing should be redone")).unwrap();
    assert_eq!(again.records, store.records);

    // A run killed mid-way: keep the first record whole and half of the second.
    let cut = dir.path().join("cut");
    std::fs::create_dir(&cut).unwrap();
    let text = std::fs::read_to_string(full.join(Store::FILE)).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let partial = format!("{}\n{}", lines[0], &lines[1][..lines[1].len() / 2]);
    std::fs::write(cut.join(Store::FILE), partial).unwrap();
    let prov = eval::RunInputs::FILE;
    std::fs::copy(full.join(prov), cut.join(prov)).unwrap();
    let mut redone = 0;
    let resumed = eval::run(&spec(&cut), |_, _, _| redone += 1).unwrap();
    assert_eq!(redone, n - 1, "only the first record survived the kill");
    assert_eq!(resumed.records.len(), n);
    // Same records as the uninterrupted run (the resumed batch is smaller, so compare
    // to float tolerance).
    for r in &resumed.records {
        let o = store
            .records
            .iter()
            .find(|o| o.method == r.method && o.sample == r.sample)
            .unwrap();
        assert_eq!(
            (r.success, &r.outcome, r.in_contact),
            (o.success, &o.outcome, o.in_contact)
        );
        assert!((r.tpv_cm3 - o.tpv_cm3).abs() < 1e-3 && (r.gpv_cm3 - o.gpv_cm3).abs() < 1e-3);
        assert!((r.se_cm_s3 - o.se_cm_s3).abs() <= 1e-3 * o.se_cm_s3.max(1.0));
    }
    let reopened = Store::open(&cut).unwrap();
    assert_eq!(reopened.records.len(), n);

    // Tables: our rows with counts, the paper's rows labelled, the missing methods named.
    let t = eval::tables::tables(&store.records, &["tpgp-nohposer", "linear"], "test run");
    for needle in [
        "| linear | ",
        "not in this run (method `toch`)",
        "CHOMP",
        "GraspTTA",
        "The paper's Table I",
        "71.25",
    ] {
        assert!(
            t.markdown.contains(needle),
            "missing {needle:?}:\n{}",
            t.markdown
        );
    }
    assert_eq!(t.csv.lines().count(), 3);

    // A method that needs HPoser without a checkpoint is refused up front.
    let mut s = spec(&cut);
    s.methods = vec![Method::Tpgp {
        hposer: true,
        jto: true,
    }];
    let e = eval::run(&s, |_, _, _| {}).err().unwrap().to_string();
    assert!(e.contains("HPoser"), "{e}");
    // So is a learned refiner without its network, named.
    s.methods = vec![Method::parse("contactopt").unwrap()];
    let e = eval::run(&s, |_, _, _| {}).err().unwrap().to_string();
    assert!(e.contains("ContactOpt's DeepContact"), "{e}");

    // Records are only extended by a run with the same inputs: another config is refused
    // naming the key and both values, and so is a folder whose inputs.json is gone.
    let mut other = cfg.clone();
    other.jto.attraction = tpgp_config::AttractionSet::Tips;
    let mut s = spec(&full);
    s.cfg = &other;
    let e = eval::run(&s, |_, _, _| panic!("nothing may run"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("jto.attraction") && e.contains("\"palmar\" → \"tips\""),
        "{e}"
    );
    // Shards run with different inputs do not merge.
    let odd = dir.path().join("odd");
    std::fs::create_dir(&odd).unwrap();
    std::fs::copy(full.join(Store::FILE), odd.join(Store::FILE)).unwrap();
    eval::RunInputs::of(&s).unwrap().write(&odd).unwrap();
    let e = eval::records::merge(&[full.clone(), odd.clone()], &dir.path().join("merged"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("jto.attraction"), "{e}");
    // Nor does a shard of unknown inputs (no inputs.json) with one of known inputs.
    std::fs::remove_file(odd.join(prov)).unwrap();
    let e = eval::records::merge(&[full.clone(), odd], &dir.path().join("merged"))
        .unwrap_err()
        .to_string();
    assert!(e.contains(prov) && e.contains("unknown"), "{e}");
    std::fs::remove_file(full.join(prov)).unwrap();
    let e = eval::run(&spec(&full), |_, _, _| panic!("nothing may run"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains(prov) && e.contains("another --out"), "{e}");
}

#[test]
fn the_performance_report_times_every_stage_and_states_each_target() {
    let mut cfg = tpgp_config::Config::default();
    cfg.synth.candidates_per_object = 12;
    cfg.synth.antipodal_candidates = 4;
    cfg.planner.max_iters = 6;
    cfg.jto.iters = 3;
    cfg.cem.iterations = 2;
    cfg.chomp.iterations = 4;
    let b = bench(&cfg);
    tch::manual_seed(4);
    // Timing does not depend on training: a fresh network has the same shapes.
    let prior = hposer::Hposer::new(5, 64, 0.1, tpgp_config::Activation::LeakyRelu, Device::Cpu);
    let spec = eval::bench::BenchSpec {
        bench: &b,
        model: mano::open_hand(),
        cfg: &cfg,
        prior: &prior,
        trained: eval::Trained::default(),
        samples: (0..b.samples.len()).collect(),
        batch: 3,
        singles: 1,
        budget_s: 0.0,
        cache: None,
        device: Device::Cpu,
    };
    let mut seen = 0;
    let r = eval::bench::run(&spec, &mut |_| seen += 1).unwrap();
    assert_eq!(seen, r.entries.len());
    let names: Vec<String> = r.entries.iter().map(|e| e.name.clone()).collect();
    for want in [
        "HPoser decode Z → θp",
        "hand layer forward",
        "hand layer forward + backward",
        "hand layer forward + backward, libtorch",
        "hand layer + grid-SDF lookup, as the planner runs them, forward + backward",
        "grid-SDF lookup (all vertices)",
        "backward (difference)",
        "JTO as a separate step (as CHOMP + JTO runs it)",
        "grid-SDF lookup forward + backward",
        "same, libtorch's grid_sampler (reference)",
        "tpgp, B = 1",
        "tpgp, B = 3",
        "tpgp (6 iterations), B = 3",
        "chomp, B = 3",
        "cem, B = 1",
        "jto alone, then linear, B = 3",
        "GSR lift episode",
        "SD run (35 steps + hold)",
        "TPV of the trajectory (all frames voxelised)",
    ] {
        assert!(names.iter().any(|n| n == want), "missing {want}: {names:?}");
    }
    for e in &r.entries {
        assert!(e.median_s.is_finite() && e.median_s >= 0.0, "{e:?}");
        assert!(e.min_s <= e.median_s + 1e-12, "{e:?}");
    }
    // The open hand has no pose blend shapes: its FLOPs per pose are the skinning's
    // alone, 2 × 201 per vertex (a pose blend would add 2 × 405 per vertex).
    let v = mano::open_hand().num_vertices() as f64;
    assert!(
        (r.estimate.hand_mflop_per_pose - 2.0 * 201.0 * v / 1e6).abs() < 1e-12,
        "{:?}",
        r.estimate
    );
    // The batched TPGP entry counts the FLOPs of the iterations its samples ran.
    let tpgp = r.entries.iter().find(|e| e.name == "tpgp, B = 3").unwrap();
    let it = tpgp.gflop.unwrap() * 1e3 / r.estimate.mflop_per_iteration;
    assert!(
        (3.0..=3.0 * 6.0 + 1e-6).contains(&it),
        "{it} sample-iterations"
    );
    assert!((it - it.round()).abs() < 1e-6);
    assert!(r.machine.matmul_gflops > 0.1 && r.machine.logical_cores >= 1);
    // The bound's divisor is the best of the run's two measurements.
    let runs = &r.machine.matmul_gflops_runs;
    assert_eq!(runs.len(), 2);
    assert_eq!(r.machine.matmul_gflops, runs[0].max(runs[1]));
    // Lift episodes in parallel: one per plan of the batch.
    let lifts = r
        .entries
        .iter()
        .find(|e| e.name.starts_with("GSR lift episodes, 3 on "))
        .unwrap_or_else(|| panic!("no parallel lift entry: {names:?}"));
    assert!(lifts.note.contains("episodes/s"), "{lifts:?}");
    // The same episodes again with the objects' hulls reduced (the config keeps them
    // exact), and a throughput check for each.
    assert!(
        r.entries
            .iter()
            .any(|e| e.name.starts_with("GSR lift episodes, 3 on ")
                && e.name.ends_with("hulls of ≤ 512 vertices")),
        "{names:?}"
    );
    assert_eq!(
        r.checks
            .iter()
            .filter(|c| c.what.starts_with("lift test throughput"))
            .count(),
        2
    );
    // Peak memory of one plan, a batch and a synthesis, each at least the process
    // before it and all of it resident (Linux reads /proc).
    if cfg!(target_os = "linux") {
        assert_eq!(r.memory.len(), 3, "{:?}", r.memory);
        for m in &r.memory {
            assert!(m.peak_bytes >= m.baseline_bytes, "{m:?}");
            assert!(
                m.baseline_bytes > 50_000_000,
                "libtorch alone is larger: {m:?}"
            );
        }
        assert!(r.memory[2].name.contains("candidates"), "{:?}", r.memory[2]);
        assert!(r.markdown().contains("Peak resident memory"));
    }
    // Five timing targets, two lift throughputs (exact and reduced hulls), memory.
    assert_eq!(r.checks.len(), 5 + 2 + usize::from(!r.memory.is_empty()));
    let why = r.checks.iter().find(|c| c.met.is_none()).unwrap();
    assert!(
        why.measured
            .contains("hand layer + grid-SDF lookup as the planner runs them"),
        "{why:?}"
    );
    let md = r.markdown();
    assert!(
        md.contains("TPGP per trajectory, B = 1") && md.contains("4.28"),
        "{md}"
    );
    let json = serde_json::to_value(&r).unwrap();
    assert!(json["entries"].as_array().unwrap().len() == r.entries.len());
}

#[test]
fn a_trajectory_through_the_object_renders_red_and_one_above_it_does_not() {
    let c = test_fixtures::case();
    let model = mano::open_hand();
    let exact = sdf::ExactSdf::new(&c.ball, "ball").unwrap();
    let layer = mano::HandLayer::new(model, Device::Cpu, tch::Kind::Double, true).unwrap();
    // The straight line from the fixture's start to its target sweeps the fingers
    // through the ball; the same line 12 cm higher clears it.
    let frames = |lift: f64| -> Vec<Vec<[f64; 3]>> {
        let (s, t) = (
            tch::Tensor::from_slice(&c.start),
            tch::Tensor::from_slice(&c.target),
        );
        let x = tch::Tensor::linspace(0.0, 1.0, 9, (tch::Kind::Double, Device::Cpu)).view([-1, 1]);
        let f = (&t - &s).unsqueeze(0) * x + s.unsqueeze(0);
        let up = tch::Tensor::from_slice(&[0.0, 0.0, lift]).view([1, 3]);
        let out = layer
            .forward(&mano::HandParams {
                transl: &(f.narrow(1, 0, 3) + up),
                global_orient: &f.narrow(1, 3, 3),
                hand_pose: &f.narrow(1, 6, 45),
                betas: None,
            })
            .unwrap();
        let v: Vec<f64> = Vec::try_from(out.vertices.flatten(0, -1)).unwrap();
        v.chunks(model.num_vertices() * 3)
            .map(|c| c.chunks(3).map(|p| [p[0], p[1], p[2]]).collect())
            .collect()
    };
    let panels = [
        eval::render::panel(model, &c.ball, &exact, &frames(0.0)),
        eval::render::panel(model, &c.ball, &exact, &frames(0.12)),
    ];
    let style = eval::render::Style {
        width: 200,
        height: 150,
        frames_shown: 5,
    };
    let dir = tempfile::tempdir().unwrap();
    let path = std::env::var_os("TPGP_KEEP_FIGURE")
        .map_or_else(|| dir.path().join("fig.png"), std::path::PathBuf::from);
    eval::render::write_png(&path, &panels, style).unwrap();
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (400, 150));
    let (mut red, mut blue) = ([0usize; 2], [0usize; 2]);
    for y in 0..150 {
        for x in 0..400 {
            let p = &buf[(y * 400 + x) * 3..][..3];
            let side = x / 200;
            let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
            if r > g + 60 && r > b + 60 {
                red[side] += 1;
            }
            if b > r + 15 && b > g {
                blue[side] += 1;
            }
        }
    }
    assert!(red[0] > 30 && red[1] == 0, "red pixels {red:?}");
    assert!(blue[0] > 50 && blue[1] > 100, "object pixels {blue:?}");
    let mut bad = frames(0.0);
    bad[0][0][0] = f64::NAN;
    let nan = [eval::render::panel(model, &c.ball, &exact, &bad)];
    assert!(eval::render::render_rgb(&nan, style).is_err());
}

#[test]
fn seeds_redraw_the_targets_and_resume_per_seed() {
    let mut cfg = tpgp_config::Config::default();
    cfg.synth.candidates_per_object = 12;
    cfg.synth.antipodal_candidates = 4;
    let b = bench(&cfg);
    let samples = vec![0];
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("seeds");
    let spec = |seeds: Vec<u64>| RunSpec {
        bench: &b,
        model: mano::open_hand(),
        cfg: &cfg,
        methods: vec![Method::Linear],
        samples: samples.clone(),
        prior: None,
        priors_by_dz: Vec::new(),
        trained: eval::Trained::default(),
        cache: None,
        out: &out,
        device: Device::Cpu,
        renders: 0,
        gltf: 0,
        trajectories: 0,
        seeds,
    };
    let store = eval::run(&spec(vec![b.seed, 7]), |_, _, total| assert_eq!(total, 2)).unwrap();
    assert_eq!(store.records.len(), 2);
    let by_seed = |k: u64| store.records.iter().find(|r| r.seed == k).unwrap().clone();
    // The benchmark's own seed plans to its stored target; seed 7 to a fresh draw of the
    // same noise around the same ground truth.
    let own = b.target_for_seed(0, b.seed, &cfg.data);
    assert_eq!(own, b.samples[0].target);
    let fresh = b.target_for_seed(0, 7, &cfg.data);
    assert_ne!(fresh, own);
    let spread: f64 = (0..3)
        .map(|k| (fresh[k] - b.samples[0].gt[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(spread < 0.1, "noise of the configured size: {spread} m");
    assert_eq!(b.target_for_seed(0, 7, &cfg.data), fresh, "deterministic");
    assert_ne!(by_seed(b.seed).gpv_cm3, by_seed(7).gpv_cm3);
    // The straight line ends on the input target; its palm centre's distance to the
    // ground truth's, from the posed joints here, is the record's.
    let layer =
        mano::HandLayer::new(mano::open_hand(), Device::Cpu, tch::Kind::Double, true).unwrap();
    let palm = |p: &[f64; 51]| {
        let j = layer
            .forward_pose(&tch::Tensor::from_slice(p).view([1, 51]))
            .unwrap()
            .joints;
        let v: Vec<f64> = Vec::try_from(j.flatten(0, -1)).unwrap();
        let joints: [[f64; 3]; 16] =
            std::array::from_fn(|k| [v[3 * k], v[3 * k + 1], v[3 * k + 2]]);
        mano::HandModel::palm_of(&joints).0
    };
    for (k, target) in [(b.seed, own), (7, fresh)] {
        let r = by_seed(k);
        let want = mesh::vec3::norm(mesh::vec3::sub(palm(&target), palm(&b.samples[0].gt))) * 100.0;
        let moved = r.target_moved_cm.unwrap();
        let from_gt = r.from_gt_cm.unwrap();
        assert!(moved < 1e-4, "seed {k}: the line's end moved {moved} cm");
        assert!(
            want > 0.1 && (from_gt - want).abs() < 1e-4,
            "seed {k}: {from_gt} cm against {want}"
        );
    }
    // Adding a seed runs only the new one.
    let mut new = 0;
    let more = eval::run(&spec(vec![b.seed, 7, 8]), |r, _, _| {
        assert_eq!(r.seed, 8);
        new += 1;
    })
    .unwrap();
    assert_eq!((new, more.records.len()), (1, 3));
}
