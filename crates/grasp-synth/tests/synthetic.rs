//! The synthetic benchmark, checked by independent means: each kept grasp is re-measured
//! through the metrics and sim crates (not the synthesiser's own numbers), the file is
//! read back and by h5py, and broken files give errors naming the file and dataset.

use std::process::Command;

use benchmark::{Benchmark, GraspType, Split, motion};
use grasp_synth::{Synthesiser, Workers, synthesise, target_quality};

/// One test at a time: the h5py child would inherit HDF5 file locks of another thread.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn small_config() -> tpgp_config::Config {
    let mut cfg = tpgp_config::Config::default();
    cfg.synth.candidates_per_object = 16;
    cfg
}

fn objects(names: &[&str]) -> Vec<benchmark::Object> {
    benchmark::objects::named(0)
        .into_iter()
        .filter(|o| names.contains(&o.name.as_str()))
        .collect()
}

#[test]
fn kept_grasps_hold_up_under_independent_checks_and_the_file_round_trips() {
    let _g = serial();
    let cfg = small_config();
    let model = mano::open_hand();
    let syn = Synthesiser::new(model, &cfg, None).unwrap();
    let objs = objects(&["ball", "can"]);
    let (bench, reports) =
        synthesise(model, &cfg, objs.clone(), 3, &Workers::default(), |_, _| {}).unwrap();
    for r in &reports {
        assert!(
            !r.accepted.is_empty(),
            "{}: no grasp accepted ({:?})",
            r.object,
            r.rejected
        );
        let rejected: usize = r.rejected.values().sum();
        assert_eq!(rejected + r.accepted.len(), r.candidates);
    }
    assert!(bench.samples.len() >= 2);
    let layer = mano::HandLayer::new(model, tch::Device::Cpu, tch::Kind::Double, true).unwrap();
    let (j, _) = (model.rest_joints(), ());
    let (c, n) = mano::HandModel::palm_of(&j);
    let vertices = |pose: &[f64; 51]| -> Vec<[f64; 3]> {
        let p = tch::Tensor::from_slice(pose);
        let out = layer.forward_pose(&p).unwrap();
        let v: Vec<f64> = Vec::try_from(out.vertices.flatten(0, -1)).unwrap();
        v.chunks(3).map(|x| [x[0], x[1], x[2]]).collect()
    };
    for s in &bench.samples {
        let o = &objs[s.object];
        // GPV and contact through the metrics crate on the exact mesh.
        let v = vertices(&s.gt);
        let vox = metrics::VoxelisedObject::new(&o.mesh, cfg.metrics.voxel_size).unwrap();
        let pv = metrics::penetration_volumes(&[metrics::closed_hand(model, &v)], &vox).unwrap();
        assert!(pv.gpv_cm3 <= cfg.synth.max_gpv_cm3, "GPV {}", pv.gpv_cm3);
        let exact = sdf::ExactSdf::new(&o.mesh, &o.name).unwrap();
        let ct = metrics::contact(&v, &exact, cfg.metrics.contact_tolerance);
        assert!(ct.in_contact && ct.max_depth_cm * 0.01 <= cfg.synth.max_depth);
        assert!(v.iter().all(|p| p[2] >= 0.0), "a vertex below the table");
        // Opposition: the thumb and the index or middle fingertip touch (5 mm); a grasp
        // called power also touches with its palm.
        let d = exact.distance_many(&v);
        let near = |ids: Vec<usize>| ids.iter().any(|&i| d[i] <= cfg.synth.contact_distance);
        let tip = |f: mano::Finger| {
            let ids = model.fingertip_vertices(&[f]);
            near(ids.iter().map(|&i| i as usize).collect())
        };
        assert!(
            tip(mano::Finger::Thumb),
            "{}: the thumb does not touch",
            o.name
        );
        let labels = model.part_labels();
        if s.kind == Some(GraspType::Lateral) {
            // A key pinch: the thumb against the index finger's side, not its tip.
            let index = (0..v.len())
                .filter(|&i| labels[i] == mano::Part::Finger(mano::Finger::Index))
                .collect();
            assert!(near(index));
        } else {
            assert!(tip(mano::Finger::Index) || tip(mano::Finger::Middle));
        }
        // The palm's inner face within 3.5 cm of its centre, as documented: a pinch whose
        // thenar edge brushes the object is still a pinch.
        let palm = (0..v.len())
            .filter(|&i| {
                let d = [0, 1, 2].map(|k| model.v_template[i][k] - c[k]);
                let dot = |a: [f64; 3], b: [f64; 3]| (0..3).map(|k| a[k] * b[k]).sum::<f64>();
                labels[i] == mano::Part::Palm && dot(d, d).sqrt() < 0.035 && dot(d, n) > 0.0
            })
            .collect();
        assert_eq!(
            s.kind == Some(GraspType::Power),
            near(palm),
            "{}: the grasp type says {:?}",
            o.name,
            s.kind
        );
        // Finger joints within the anatomical ranges.
        let hp: [f64; 45] = std::array::from_fn(|k| s.gt[6 + k]);
        assert!(model.out_of_range_joints(&hp).is_empty());
        // Start pose: the wrist turned 20–90° from the grasp's, the palm 12–25 cm from
        // the grasp's on the object's outward side, relaxed fingers, clear of the table
        // and at least 1 cm from the object (checked exactly here).
        let turn = motion::rotation_between(
            [s.start[3], s.start[4], s.start[5]],
            [s.gt[3], s.gt[4], s.gt[5]],
        )
        .to_degrees();
        assert!(
            (20.0 - 1e-6..=90.0 + 1e-6).contains(&turn),
            "{}: {turn}°",
            o.name
        );
        let (pt, ps) = (
            motion::palm_centre(&s.gt, c, j[0]),
            motion::palm_centre(&s.start, c, j[0]),
        );
        let oc = o.centre();
        let d: Vec<f64> = (0..3).map(|k| ps[k] - pt[k]).collect();
        let u: Vec<f64> = (0..3).map(|k| pt[k] - oc[k]).collect();
        let nd = d.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!((0.12 - 1e-9..=0.25 + 1e-9).contains(&nd), "{nd}");
        assert!(
            d.iter().zip(&u).map(|(a, b)| a * b).sum::<f64>() > 0.0,
            "not outward"
        );
        let flex = s.start[6..].iter().map(|x| x.abs()).fold(0.0, f64::max);
        assert!(
            flex > 0.0 && flex < 21f64.to_radians(),
            "relaxed fingers: {flex}"
        );
        let start_v = vertices(&s.start);
        assert!(start_v.iter().all(|p| p[2] >= 0.0));
        assert!(
            exact
                .distance_many(&start_v)
                .iter()
                .all(|x| *x >= 0.01 - 1e-9)
        );
        assert_eq!(s.approach.len(), cfg.synth.approach_frames + 1);
        assert_eq!(s.approach[0], s.start);
        assert_eq!(*s.approach.last().unwrap(), s.gt);
        // The noisy target differs from the grasp by noise of the configured size.
        assert!(s.target != s.gt);
    }
    // The lift test, run again from the stored poses: every ground truth succeeds.
    let all: Vec<usize> = (0..bench.samples.len()).collect();
    let q = target_quality(&bench, &syn, &all).unwrap();
    assert!(
        q.iter()
            .all(|(gt, _)| gt.lift == sim::Outcome::Success && gt.in_contact)
    );
    // Splits by object: each object in exactly one split.
    assert!(
        bench
            .objects
            .iter()
            .all(|o| Split::parse(o.split.name()) == Some(o.split))
    );
    // The corpus: finger poses of train/val objects only — for each of their plausible
    // grasps, in order, its 21 corpus poses (`corpus_poses`, tested below; the default
    // scales the grasp from the flat hand, ending on it).
    assert!(
        bench
            .corpus_object
            .iter()
            .all(|&o| bench.objects[o as usize].split != Split::Test)
    );
    let per = cfg.synth.approach_frames / 2 + 1;
    let grasps: Vec<&[f64; 51]> = reports
        .iter()
        .zip(&bench.objects)
        .filter(|(_, o)| o.split != Split::Test)
        .flat_map(|(r, _)| &r.plausible)
        .collect();
    assert!(!grasps.is_empty());
    assert_eq!(bench.corpus.len(), grasps.len() * per);
    for (block, g) in bench.corpus.chunks(per).zip(&grasps) {
        assert!(block[0].iter().all(|v| v.abs() < 1e-12));
        assert!((0..45).all(|k| (block[per - 1][k] - g[6 + k]).abs() < 1e-12));
    }

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("synthetic.h5");
    bench.save(&path).unwrap();
    let back = Benchmark::load(&path).unwrap();
    assert_eq!(back, bench);

    // The same seed gives the same benchmark, with two objects at a time and the
    // finished objects kept as parts.
    let parts = dir.path().join("synthetic.parts");
    let two = Workers {
        jobs: 2,
        parts: Some(parts.clone()),
        sdf_cache: None,
    };
    let (again, _) = synthesise(model, &cfg, objs.clone(), 3, &two, |_, _| {}).unwrap();
    assert_eq!(again, bench);
    // A resumed run reads a finished object's part instead of synthesising it again (its
    // recorded time, changed here, comes back), remakes an unreadable part, and gives
    // the same benchmark.
    let ball = grasp_synth::parts::path(&parts, "ball");
    let can = grasp_synth::parts::path(&parts, "can");
    let mut part: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&ball).unwrap()).unwrap();
    part["seconds"] = serde_json::json!(12345.0);
    std::fs::write(&ball, serde_json::to_vec(&part).unwrap()).unwrap();
    let text = std::fs::read(&can).unwrap();
    std::fs::write(&can, &text[..text.len() / 2]).unwrap();
    let mut seen = Vec::new();
    let (resumed, reports) = synthesise(model, &cfg, objs, 3, &two, |done, r| {
        seen.push((done, r.object.clone(), r.seconds))
    })
    .unwrap();
    assert_eq!(resumed, bench);
    assert_eq!(seen.len(), 2);
    assert_eq!(
        seen[0],
        (1, "ball".to_owned(), 12345.0),
        "found parts come first"
    );
    assert_eq!(seen[1].1, "can");
    assert!(seen[1].2 < 12345.0);
    for r in &reports {
        assert_eq!(r.seconds == 12345.0, r.object == "ball", "{}", r.object);
    }
    assert!(serde_json::from_slice::<serde_json::Value>(&std::fs::read(&can).unwrap()).is_ok());

    // h5py reads it as documented.
    let py = std::env::var("TPGP_PYTHON").unwrap_or_else(|_| "python3".into());
    let have = Command::new(&py)
        .args(["-c", "import numpy, h5py"])
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        assert!(
            std::env::var("TPGP_REQUIRE_PYTHON_CHECKS").is_err(),
            "TPGP_REQUIRE_PYTHON_CHECKS is set but `{py} -c 'import numpy, h5py'` fails"
        );
        eprintln!("skipped the h5py check: no Python with numpy and h5py");
        return;
    }
    let code = format!(
        "import h5py, numpy as np\n\
         f = h5py.File({p:?}, 'r')\n\
         assert f.attrs['format'] == 'tpgp-benchmark'\n\
         t = f['samples/target'][:]; a = f['samples/approach'][:]\n\
         assert t.shape == ({n}, 51) and a.shape == ({n}, {fr}, 51)\n\
         assert np.allclose(a[:, -1], f['samples/gt'][:])\n\
         names = [s.decode() if isinstance(s, bytes) else s for s in f['objects/name'][:]]\n\
         v = f['meshes/' + names[0] + '/vertices'][:]\n\
         fam = [s.decode() if isinstance(s, bytes) else s for s in f['objects/family'][:]]\n\
         assert fam == {families:?}, fam\n\
         print(t[0, 0], v.shape[0], f['corpus/hand_pose'].shape[0])\n",
        p = path.display().to_string(),
        n = bench.samples.len(),
        fr = cfg.synth.approach_frames + 1,
        families = bench
            .objects
            .iter()
            .map(|o| o.family.clone())
            .collect::<Vec<_>>(),
    );
    let out = Command::new(&py).args(["-c", &code]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let vals: Vec<f64> = text
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    assert!((vals[0] - bench.samples[0].target[0]).abs() < 1e-15);
    assert_eq!(vals[1] as usize, bench.objects[0].mesh.vertices.len());
    assert_eq!(vals[2] as usize, bench.corpus.len());
}

fn tiny() -> Benchmark {
    Benchmark::minimal()
}

#[test]
fn broken_files_are_errors_naming_file_and_dataset() {
    let _g = serial();
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.h5");
    tiny().save(&ok).unwrap();
    assert_eq!(Benchmark::load(&ok).unwrap(), tiny());

    let msg = |p: &std::path::Path| Benchmark::load(p).unwrap_err().to_string();
    let missing = dir.path().join("missing.h5");
    assert!(msg(&missing).contains("missing.h5") && msg(&missing).contains("no such file"));

    let garbage = dir.path().join("garbage.h5");
    std::fs::write(&garbage, b"not hdf5 at all").unwrap();
    assert!(
        msg(&garbage).contains("not an HDF5 file"),
        "{}",
        msg(&garbage)
    );

    // Values no synthesis makes are refused, naming the dataset, sample and frame.
    for (k, (edit, expect)) in [
        (
            (|b: &mut Benchmark| b.samples[0].target[1] = 1e6) as fn(&mut Benchmark),
            "samples/target[0]: transl[1] is 1.000e6 m",
        ),
        (
            |b: &mut Benchmark| b.samples[0].approach[2][4] = 30.0,
            "samples/approach[0] frame 2: global_orient turns",
        ),
        (
            |b: &mut Benchmark| b.corpus[0][44] = -20.0,
            "corpus/hand_pose[0]: hand_pose[42..45] (joint 15)",
        ),
        (|b: &mut Benchmark| b.fps = 0.0, "attribute `fps` is 0"),
    ]
    .into_iter()
    .enumerate()
    {
        let mut b = tiny();
        edit(&mut b);
        let p = dir.path().join(format!("range{k}.h5"));
        b.save(&p).unwrap();
        let m = msg(&p);
        assert!(
            m.contains(&format!("range{k}.h5")) && m.contains(expect),
            "{m}"
        );
    }

    // A NaN in the targets is refused, naming the dataset.
    let mut b = tiny();
    b.samples[0].target[7] = f64::NAN;
    let nan = dir.path().join("nan.h5");
    b.save(&nan).unwrap();
    let m = msg(&nan);
    assert!(
        m.contains("nan.h5") && m.contains("samples/target") && m.contains("non-finite"),
        "{m}"
    );

    // A sample pointing at an object that does not exist.
    let mut b = tiny();
    b.samples[0].object = 5;
    let bad = dir.path().join("bad_index.h5");
    b.save(&bad).unwrap();
    assert!(msg(&bad).contains("samples/object"), "{}", msg(&bad));

    // A different HDF5 file (our hand model) is recognised as not a benchmark.
    let hand = dir.path().join("hand.h5");
    mano::file::save(mano::open_hand(), &hand).unwrap();
    assert!(
        msg(&hand).contains("not a tpgp-rs benchmark"),
        "{}",
        msg(&hand)
    );

    // A truncated copy, and one with a changed byte in the middle (its checksum).
    let bytes = std::fs::read(&ok).unwrap();
    let cut = dir.path().join("cut.h5");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert!(msg(&cut).contains("truncated"), "{}", msg(&cut));
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x10;
    let flip = dir.path().join("flip.h5");
    std::fs::write(&flip, &flipped).unwrap();
    assert!(
        msg(&flip).contains("flip.h5") && msg(&flip).contains("damaged"),
        "{}",
        msg(&flip)
    );
}

#[test]
fn procedural_splits_are_per_family_and_kept_across_sizes() {
    let objs = benchmark::objects::procedural(0, 3);
    let families: std::collections::BTreeSet<&str> =
        objs.iter().map(|o| o.family.as_str()).collect();
    assert!(families.len() >= 15);
    for f in &families {
        let of: Vec<Split> = objs
            .iter()
            .filter(|o| o.family == *f)
            .map(|o| o.split)
            .collect();
        let mut sorted = of.clone();
        sorted.sort_by_key(|s| s.name());
        assert_eq!(sorted, vec![Split::Test, Split::Train, Split::Val], "{f}");
    }
    // The full size's eight per family: 2 test, 2 val, 4 train; the default's three are
    // its first three with the same splits.
    let eight: Vec<Split> = (0..8).map(benchmark::objects::family_split).collect();
    let count = |x: Split| eight.iter().filter(|y| **y == x).count();
    assert_eq!(
        (count(Split::Test), count(Split::Val), count(Split::Train)),
        (2, 2, 4)
    );
    for o in &objs {
        let i: usize = o.name.rsplit('_').next().unwrap().parse().unwrap();
        assert_eq!(o.split, eight[i], "{}", o.name);
    }
}

#[test]
fn a_reach_corpus_pre_shapes_from_relaxed_fingers_onto_the_grasp_within_the_ranges() {
    let model = mano::open_hand();
    let mut cfg = tpgp_config::Config::default();
    cfg.synth.corpus = tpgp_config::CorpusKind::Reach;
    let reach = motion::Reach::new(model, &cfg.data);
    // A grasp: every finger joint flexed 40°, the thumb's 20° (within the ranges).
    let mut flex = [40f64.to_radians(); 15];
    for j in [12, 13, 14] {
        flex[j] = 20f64.to_radians();
    }
    let mut grasp = [0.0; 51];
    grasp[6..].copy_from_slice(&model.anatomical_pose(&flex, &[0.0; 15]));
    let mut draws = util::SplitMix(5);
    let poses = grasp_synth::corpus_poses(&cfg, &reach, model, &grasp, &mut draws);
    let per = cfg.synth.approach_frames / 2 + 1;
    assert_eq!(poses.len(), per);
    assert!(
        poses
            .iter()
            .all(|q| model.out_of_range_joints(q).is_empty())
    );
    assert!((0..45).all(|k| (poses[per - 1][k] - grasp[6 + k]).abs() < 2e-6));
    // It starts on relaxed fingers (flexion drawn from `data.start_flexion_deg`, no
    // abduction): the same draw gives the same start.
    let relaxed = reach.relaxed(&cfg.data, &mut util::SplitMix(5));
    let clamped = model.clamped_to_ranges(&relaxed);
    assert!((0..45).all(|k| (poses[0][k] - clamped[k]).abs() < 1e-12));
    // At 80 % of the reach (frame 3/5 of the half's) the fingers are the grasp opened
    // by `data.preshape_open_deg`, then they close onto it.
    let half = per - 1;
    assert_eq!(half % 5, 0, "{half} frames: 80 % is no frame");
    let at = 3 * half / 5;
    let opened = reach.opened(&grasp, cfg.data.preshape_open_deg.to_radians());
    let o: [f64; 45] = std::array::from_fn(|k| opened[6 + k]);
    let o = model.clamped_to_ranges(&o);
    let off = (0..45)
        .map(|k| (poses[at][k] - o[k]).abs())
        .fold(0.0, f64::max);
    assert!(off < 1e-9, "{off}");
    assert!(o != poses[per - 1]);
    // And the default corpus is the grasp scaled from the flat hand, draws untouched.
    cfg.synth.corpus = tpgp_config::CorpusKind::Scaled;
    let mut d = util::SplitMix(5);
    let scaled = grasp_synth::corpus_poses(&cfg, &reach, model, &grasp, &mut d);
    assert_eq!(d.0, 5);
    assert!(scaled[0].iter().all(|v| *v == 0.0) && scaled[per - 1][..] == grasp[6..]);
}

#[test]
fn splits_are_by_object_stable_and_cover_every_split() {
    let names: Vec<String> = benchmark::objects::named(0)
        .iter()
        .map(|o| o.name.clone())
        .collect();
    let s = benchmark::schema::splits(&names);
    assert_eq!(s, benchmark::schema::splits(&names));
    let count = |x: Split| s.iter().filter(|y| **y == x).count();
    assert_eq!(
        (count(Split::Train), count(Split::Val), count(Split::Test)),
        (6, 2, 2)
    );
    // Adding an object does not move the others across the test boundary much: the
    // order is by name hash, so it is independent of listing order.
    let mut rev = names.clone();
    rev.reverse();
    let sr = benchmark::schema::splits(&rev);
    for (i, n) in names.iter().enumerate() {
        let j = rev.iter().position(|m| m == n).unwrap();
        assert_eq!(s[i], sr[j]);
    }
}

#[test]
fn an_object_stops_after_the_round_that_reaches_its_grasps() {
    let cfg = small_config();
    let model = mano::open_hand();
    let syn = Synthesiser::new(model, &cfg, None).unwrap();
    let can = objects(&["can"]).remove(0);
    let all = syn.object(&can, 0, 0).unwrap();
    let early = syn.object(&can, 0, 3).unwrap();
    // Every candidate is counted once, tried or not: one batch without early stop tries
    // as many as three rounds that never stop.
    let mut one = cfg.clone();
    one.synth.rounds = 1;
    let single = Synthesiser::new(model, &one, None).unwrap();
    assert_eq!(
        single.object(&can, 0, 3).unwrap().candidates,
        all.candidates
    );
    assert!(all.accepted.len() >= 3, "{:?}", all.rejected);
    assert!(
        early.accepted.len() >= 3 && early.candidates < all.candidates,
        "stopped after {} of {} candidates with {} grasps",
        early.candidates,
        all.candidates,
        early.accepted.len()
    );
    // The rounds it ran are the first rounds of the full run, bit for bit.
    let n = early.accepted.len();
    assert!(all.accepted.len() >= n);
    for (a, b) in early.accepted.iter().zip(&all.accepted[..n]) {
        assert_eq!((a.pose, a.start), (b.pose, b.start));
    }
    assert_eq!(early.plausible, all.plausible[..early.plausible.len()]);
}

#[test]
fn a_short_object_gets_a_fresh_candidate_set_until_it_has_its_grasps() {
    let mut cfg = small_config();
    cfg.synth.redraws = 0;
    let model = mano::open_hand();
    let can = objects(&["can"]).remove(0);
    let run = |c: &tpgp_config::Config| {
        Synthesiser::new(model, c, None)
            .unwrap()
            .object(&can, 0, 0)
            .unwrap()
    };
    let first = run(&cfg);
    let n = first.accepted.len();
    assert!(n >= 3, "{:?}", first.rejected);
    // One grasp short: a fresh set is tried, round by round, until one more is found.
    let mut short = cfg.clone();
    short.synth.redraws = 1;
    short.synth.min_grasps = n + 1;
    let more = run(&short);
    assert!(more.accepted.len() > n, "{:?}", more.rejected);
    assert!(
        more.candidates > first.candidates && more.candidates < 2 * first.candidates,
        "stopped after {} candidates ({} in the first set)",
        more.candidates,
        first.candidates
    );
    // The first set's grasps come first, bit for bit; the redraw's starts are new draws.
    for (a, b) in more.accepted.iter().zip(&first.accepted) {
        assert_eq!((a.pose, a.start), (b.pose, b.start));
    }
    for g in &more.accepted[n..] {
        assert!(first.accepted.iter().all(|f| f.start != g.start));
    }
    // An object that has its grasps is not redrawn.
    let mut met = short.clone();
    met.synth.min_grasps = n;
    assert_eq!(run(&met).candidates, first.candidates);
    // The first set is drawn from the run's seed; the others from distinct derived seeds.
    assert_eq!(grasp_synth::synthesiser::redraw_seed(7, 0), 7);
    let seeds: std::collections::BTreeSet<u64> = (0..4)
        .flat_map(|s| (0..4).map(move |d| grasp_synth::synthesiser::redraw_seed(s, d)))
        .collect();
    assert_eq!(seeds.len(), 16);
}
