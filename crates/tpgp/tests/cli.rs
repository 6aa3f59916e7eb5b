//! The binary end to end: exit codes and messages a user sees.

use std::process::Command;

fn tpgp(args: &[&str]) -> (bool, String) {
    tpgp_at(std::path::Path::new("."), args)
}

/// [`tpgp`] run in `dir` (where relative default paths such as data/hposer/dz5 resolve).
fn tpgp_at(dir: &std::path::Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tpgp"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr),
    )
}

#[test]
fn config_check_accepts_the_paper_and_names_bad_keys() {
    let paper = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/paper.toml");
    let (ok, text) = tpgp(&["config", "check", paper]);
    assert!(ok, "{text}");
    let d = tempfile::tempdir().unwrap();
    for (body, key) in [
        ("[planner]\nlr = -0.5\n", "planner.lr"),
        ("[planner]\nframes = 1\n", "planner.frames"),
        ("[planner]\nlearning_rate = 0.1\n", "learning_rate"),
    ] {
        let p = d.path().join("bad.toml");
        std::fs::write(&p, body).unwrap();
        let (ok, text) = tpgp(&["config", "check", p.to_str().unwrap()]);
        assert!(!ok, "{body} accepted");
        assert!(text.contains(key) && text.contains("bad.toml"), "{text}");
    }
}

#[test]
fn hand_info_reads_a_urdf_robot_hand_and_names_a_broken_link() {
    let leap = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/robot-hands/leap_hand/leap_hand_right.urdf");
    if leap.is_file() {
        let (ok, text) = tpgp(&["hand", "info", "--model", leap.to_str().unwrap()]);
        assert!(ok, "{text}");
        for x in [
            "16 degrees of freedom",
            "a pose has 22 values",
            "palm_lower",
            "10 boxes",
            "3 boxes + 1 mesh (white_tip.obj)",
            "limits [-18.0, 127.8]",
            "size at zero angles",
        ] {
            assert!(text.contains(x), "`{x}` not in:\n{text}");
        }
        // Its collision solids, posed halfway between the limits, as one closed mesh.
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("leap.ply");
        let (ok, text) = tpgp(&[
            "hand",
            "export",
            "--model",
            leap.to_str().unwrap(),
            "--pose",
            "mid",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(ok, "{text}");
        let m = mesh::read(&out).unwrap();
        assert_eq!(m.vertices.len(), 25592, "{text}");
        assert!(m.topology().is_closed_manifold());
        // The other hand commands say what they cannot do yet.
        let (ok, text) = tpgp(&[
            "hand",
            "pose",
            "--model",
            leap.to_str().unwrap(),
            "--pose",
            "rest",
            "--out",
            "x.json",
        ]);
        assert!(!ok && text.contains("a URDF robot hand"), "{text}");
    } else {
        eprintln!("skipped the bundled hand: {} not found", leap.display());
    }
    let d = tempfile::tempdir().unwrap();
    std::fs::write(
        d.path().join("shell.obj"),
        "v 0 0 0\nv 0.02 0 0\nv 0 0.02 0\nf 1 2 3\n",
    )
    .unwrap();
    let urdf = d.path().join("hand.urdf");
    std::fs::write(
        &urdf,
        r#"<robot name="h"><link name="palm"><collision><geometry><mesh filename="shell.obj"/></geometry></collision></link></robot>"#,
    )
    .unwrap();
    let (ok, text) = tpgp(&["hand", "info", "--model", urdf.to_str().unwrap()]);
    assert!(!ok, "{text}");
    assert!(
        text.contains("hand.urdf")
            && text.contains("link `palm`")
            && text.contains("not a closed solid"),
        "{text}"
    );
}

#[test]
fn hand_export_writes_a_closed_fist_and_bad_pose_files_fail_cleanly() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("fist.ply");
    let (ok, text) = tpgp(&[
        "hand",
        "export",
        "--pose",
        "fist",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    let m = mesh::read(&out).unwrap();
    assert!(m.topology().is_closed_manifold());
    let bad = d.path().join("pose.json");
    std::fs::write(&bad, r#"[{"hand_pose": [1, 2]}]"#).unwrap();
    let (ok, text) = tpgp(&[
        "hand",
        "pose",
        "--pose",
        bad.to_str().unwrap(),
        "--out",
        "/dev/null",
    ]);
    assert!(
        !ok && text.contains("pose.json") && text.contains("45"),
        "{text}"
    );
    assert!(!text.contains("panicked"), "{text}");
    // Finite but absurd: refused, naming the file, the pose and the field; nothing written.
    let zeros = vec!["0"; 45].join(",");
    std::fs::write(
        &bad,
        format!(
            r#"[{{"hand_pose": [{zeros}]}}, {{"transl": [1e300, 0, 0], "hand_pose": [{zeros}]}}]"#
        ),
    )
    .unwrap();
    let posed = d.path().join("posed.json");
    let (ok, text) = tpgp(&[
        "hand",
        "pose",
        "--pose",
        bad.to_str().unwrap(),
        "--out",
        posed.to_str().unwrap(),
    ]);
    assert!(
        !ok && text.contains("pose.json") && text.contains("pose 1") && text.contains("transl[0]"),
        "{text}"
    );
    assert!(!posed.exists());
}

#[test]
fn mesh_check_fails_on_an_inverted_mesh_and_objects_are_written() {
    let d = tempfile::tempdir().unwrap();
    let (ok, text) = tpgp(&["mesh", "objects", "--out", d.path().to_str().unwrap()]);
    assert!(ok, "{text}");
    let can = d.path().join("can.obj");
    let mut m = mesh::read(&can).unwrap();
    m.flip_orientation();
    let inv = d.path().join("inverted.obj");
    mesh::write::obj(&m, &inv).unwrap();
    let (ok, text) = tpgp(&[
        "mesh",
        "check",
        can.to_str().unwrap(),
        inv.to_str().unwrap(),
    ]);
    assert!(!ok, "{text}");
    assert!(
        text.contains("inverted.obj") && text.contains("inside out") && text.contains("1 of 2"),
        "{text}"
    );
    let (ok, text) = tpgp(&["mesh", "check", "--fix-orientation", inv.to_str().unwrap()]);
    assert!(ok, "{text}");
    let (ok, text) = tpgp(&[
        "mesh",
        "overlap",
        can.to_str().unwrap(),
        can.to_str().unwrap(),
    ]);
    assert!(ok && text.contains("overlap"), "{text}");
}

#[test]
fn sim_hold_reports_free_fall_for_a_distant_hand_and_refuses_floating_objects() {
    let d = tempfile::tempdir().unwrap();
    let (ok, text) = tpgp(&["mesh", "objects", "--out", d.path().to_str().unwrap()]);
    assert!(ok, "{text}");
    let can = d.path().join("can.obj");
    let pose = d.path().join("far.json");
    let zeros = vec!["0"; 45].join(",");
    std::fs::write(
        &pose,
        format!(r#"[{{"transl": [1.0, 0.0, 0.05], "hand_pose": [{zeros}]}}]"#),
    )
    .unwrap();
    let report = d.path().join("sd.json");
    let (ok, text) = tpgp(&[
        "sim",
        "hold",
        "--object",
        can.to_str().unwrap(),
        "--trajectory",
        pose.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let sd = r["sd_cm"].as_f64().unwrap();
    assert!((sd - 10.5).abs() < 0.1, "free fall over 35 steps: {sd} cm");
    // An object that does not stand on z = 0 is refused with the reason.
    let mut m = mesh::read(&can).unwrap();
    for v in &mut m.vertices {
        v[2] += 0.1;
    }
    let up = d.path().join("floating.obj");
    mesh::write::obj(&m, &up).unwrap();
    let (ok, text) = tpgp(&[
        "sim",
        "lift",
        "--object",
        up.to_str().unwrap(),
        "--trajectory",
        pose.to_str().unwrap(),
    ]);
    assert!(
        !ok && text.contains("floating.obj") && text.contains("z = 0"),
        "{text}"
    );
}

#[test]
fn sim_lift_reports_the_outcome_and_writes_scene_frames() {
    let d = tempfile::tempdir().unwrap();
    let (ok, text) = tpgp(&["mesh", "objects", "--out", d.path().to_str().unwrap()]);
    assert!(ok, "{text}");
    let can = d.path().join("can.obj");
    let zeros = vec!["0"; 45].join(",");
    let far = format!(r#"{{"transl": [0.5, 0.0, 0.05], "hand_pose": [{zeros}]}}"#);
    let traj = d.path().join("traj.json");
    std::fs::write(&traj, format!("[{far},{far},{far}]")).unwrap();
    let frames = d.path().join("frames");
    let report = d.path().join("lift.json");
    let (ok, text) = tpgp(&[
        "sim",
        "lift",
        "--object",
        can.to_str().unwrap(),
        "--trajectory",
        traj.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
        "--states",
        frames.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["outcome"], "NeverContacted", "{r}");
    assert_eq!(r["success"], false);
    let n = std::fs::read_dir(&frames).unwrap().count();
    assert!(n >= 10, "{n} frames");
    let scene = mesh::read(&frames.join("frame_0000.obj")).unwrap();
    assert_eq!(scene.topology().components, 2, "object and hand");
}

#[test]
fn train_hposer_checkpoints_and_resumes() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("hp");
    let o = out.to_str().unwrap();
    let (ok, text) = tpgp(&[
        "train-hposer",
        "--dataset",
        "anatomical",
        "--epochs",
        "1",
        "--samples",
        "400",
        "--out",
        o,
    ]);
    assert!(ok, "{text}");
    let side = |p: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p.join("hposer.json")).unwrap()).unwrap()
    };
    assert_eq!(side(&out)["epochs_done"], 1);
    // Asking for two epochs continues from the first.
    let (ok, text) = tpgp(&[
        "train-hposer",
        "--dataset",
        "anatomical",
        "--epochs",
        "2",
        "--samples",
        "400",
        "--out",
        o,
    ]);
    assert!(ok, "{text}");
    assert_eq!(side(&out)["epochs_done"], 2);
    assert!(text.contains("epoch 2"), "{text}");
    // A different latent size in the same folder is refused, not silently mixed.
    let (ok, text) = tpgp(&[
        "train-hposer",
        "--dataset",
        "anatomical",
        "--dim-z",
        "8",
        "--epochs",
        "3",
        "--samples",
        "400",
        "--out",
        o,
    ]);
    assert!(!ok && text.contains("dz 5"), "{text}");
}

#[test]
fn data_synth_writes_a_benchmark_from_a_mesh_folder_that_info_reads() {
    let d = tempfile::tempdir().unwrap();
    let objs = d.path().join("objects");
    std::fs::create_dir(&objs).unwrap();
    // A ball in its own coordinates, 5 cm above the origin: synth places it on the table.
    let ball = mesh::primitives::icosphere([0.01, -0.02, 0.05], 0.033, 3);
    mesh::write::obj(&ball, &objs.join("ball.obj")).unwrap();
    let cfg = d.path().join("small.toml");
    std::fs::write(
        &cfg,
        "[synth]\ncandidates_per_object = 8\nantipodal_candidates = 4\nmin_grasps = 2\n",
    )
    .unwrap();
    let out = d.path().join("b.h5");
    let args = |o: &str| {
        vec![
            "data".to_owned(),
            "synth".into(),
            "--objects".into(),
            o.into(),
            "--grasps-per-object".into(),
            "2".into(),
            "--config".into(),
            cfg.display().to_string(),
            "--cache".into(),
            d.path().join("cache").display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ]
    };
    let run = |a: Vec<String>| tpgp(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let (ok, text) = run(args(objs.to_str().unwrap()));
    assert!(ok, "{text}");
    assert!(
        text.contains("1 objects") && text.contains("ball"),
        "{text}"
    );
    assert!(
        text.contains("most common rejections") && text.contains("worker time"),
        "{text}"
    );
    assert!(!d.path().join("b.parts").exists(), "the parts are removed");
    let (ok, info) = tpgp(&["data", "info", out.to_str().unwrap()]);
    assert!(ok, "{info}");
    assert!(info.contains("acceptance"), "{info}");
    // The short-object threshold is the one the file's config recorded.
    assert!(info.contains("objects have >= 2 accepted grasps"), "{info}");
    // Evaluated again by the judge, every kept grasp lifts: the per-family (here
    // per-object) ground-truth GSR is 100 %.
    let (ok, info) = tpgp(&["data", "info", out.to_str().unwrap(), "--evaluate"]);
    assert!(ok, "{info}");
    let row = info
        .lines()
        .skip_while(|l| !l.starts_with("per family"))
        .find(|l| l.trim_start().starts_with("ball"))
        .unwrap_or_else(|| panic!("no per-family row for the ball: {info}"));
    let cells: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(cells[2], "100.0", "{row}");
    // Judged with a config given instead of the recorded one (its C_dir angle is
    // printed); a missing one is named; without --evaluate it is refused, not ignored.
    assert!(info.contains("more than 30°"), "{info}");
    let other = d.path().join("other.toml");
    std::fs::write(&other, "[planner]\npalm_max_angle_deg = 33.0\n").unwrap();
    let missing = d.path().join("nope.toml");
    let info_with = |c: &std::path::Path, evaluate: bool| {
        let mut a = vec!["data", "info", out.to_str().unwrap()];
        a.extend(evaluate.then_some("--evaluate"));
        a.extend(["--config", c.to_str().unwrap()]);
        tpgp(&a)
    };
    let (ok, again) = info_with(&other, true);
    assert!(ok && again.contains("more than 33°"), "{again}");
    let (ok, text) = info_with(&missing, true);
    assert!(!ok && text.contains("nope.toml"), "{text}");
    let (ok, text) = info_with(&other, false);
    assert!(!ok && text.contains("--evaluate"), "{text}");
    // --families names procedural families only.
    let (ok, text) = tpgp(&[
        "data",
        "synth",
        "--families",
        "teapot",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        !ok && text.contains("no family `teapot`") && text.contains("marker"),
        "{text}"
    );
    let (ok, text) = run([
        args(objs.to_str().unwrap()),
        vec!["--families".into(), "can".into()],
    ]
    .concat());
    assert!(
        !ok && text.contains("--families picks procedural families"),
        "{text}"
    );
    // A folder without meshes, and a file that is not a benchmark.
    let empty = d.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let (ok, text) = run(args(empty.to_str().unwrap()));
    assert!(
        !ok && text.contains("no .obj, .ply or .stl") && text.contains("empty"),
        "{text}"
    );
    let (ok, text) = tpgp(&["data", "info", cfg.to_str().unwrap()]);
    assert!(!ok && text.contains("small.toml"), "{text}");
}

#[test]
fn plan_writes_a_trajectory_from_start_to_grasp_and_rejects_bad_input() {
    let d = tempfile::tempdir().unwrap();
    // A ball in front of the open hand's fingers (they point along +x at rest).
    let ball = mesh::primitives::icosphere([0.12, -0.03, 0.0], 0.03, 3);
    let obj = d.path().join("ball.obj");
    mesh::write::obj(&ball, &obj).unwrap();
    let grasp = d.path().join("grasp.json");
    std::fs::write(
        &grasp,
        r#"{"transl": [0.0, 0.0, 0.0], "global_orient": [0.0, 0.0, 0.0], "hand_pose": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}"#,
    )
    .unwrap();
    let cfg = d.path().join("quick.toml");
    std::fs::write(&cfg, "[planner]\nmax_iters = 5\n").unwrap();
    let out = d.path().join("traj.json");
    let frames = d.path().join("frames");
    let cache = d.path().join("cache");
    let base = |out: &std::path::Path, g: &std::path::Path| {
        vec![
            "plan".to_owned(),
            "--object".into(),
            obj.display().to_string(),
            "--grasp".into(),
            g.display().to_string(),
            "--hposer".into(),
            "none".into(),
            "--no-jto".into(),
            "--config".into(),
            cfg.display().to_string(),
            "--cache".into(),
            cache.display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ]
    };
    let run = |a: Vec<String>| tpgp(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let mut args = base(&out, &grasp);
    let fig = d.path().join("fig.png");
    let glb = d.path().join("motion.glb");
    args.extend([
        "--export-meshes".to_owned(),
        frames.display().to_string(),
        "--render".into(),
        fig.display().to_string(),
        "--gltf".into(),
        glb.display().to_string(),
    ]);
    let (ok, text) = run(args);
    assert!(ok, "{text}");
    assert!(text.contains("41 frames") && text.contains("TPV"), "{text}");
    let poses = mano::pose::load(&out).unwrap();
    assert_eq!(poses.len(), 41);
    // Without JTO the plan ends on the grasp (to float rounding: the planner runs in f32)
    // and starts where the benchmark's rule puts a reach's start: relaxed fingers, the
    // wrist turned 20–90° from the grasp's, the palm 12–25 cm from the grasp's.
    assert!(
        poses[40].transl.iter().all(|x| x.abs() < 1e-6),
        "{:?}",
        poses[40].transl
    );
    let flex = poses[0]
        .hand_pose
        .iter()
        .map(|x| x.abs())
        .fold(0.0, f64::max);
    assert!(flex > 0.0 && flex < 21f64.to_radians(), "{flex}");
    let as51 = |p: &mano::pose::Pose| -> [f64; 51] {
        let mut x = [0.0; 51];
        x[..3].copy_from_slice(&p.transl);
        x[3..6].copy_from_slice(&p.global_orient);
        x[6..].copy_from_slice(&p.hand_pose);
        x
    };
    let (s0, g) = (as51(&poses[0]), as51(&poses[40]));
    let turn = benchmark::motion::rotation_between([s0[3], s0[4], s0[5]], [g[3], g[4], g[5]]);
    assert!(
        (19.9..=90.1).contains(&turn.to_degrees()),
        "{}",
        turn.to_degrees()
    );
    let reach =
        benchmark::motion::Reach::new(mano::open_hand(), &tpgp_config::DataConfig::default());
    let (ps, pg) = (reach.palm_centre(&s0), reach.palm_centre(&g));
    let dx = (0..3).map(|k| (ps[k] - pg[k]).powi(2)).sum::<f64>().sqrt();
    assert!((0.1199..=0.2501).contains(&dx), "{dx}");
    assert_eq!(std::fs::read_dir(&frames).unwrap().count(), 41);
    let png = std::fs::read(&fig).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000);
    // The glTF motion: the straight line and the plan; the plan's keyframes are the
    // hand of the exported OBJ frames (written by another path, 9 digits).
    let shown = motion_gltf::read::read(&std::fs::read(&glb).unwrap()).unwrap();
    let names: Vec<&str> = shown.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["straight line", "plan"]);
    let ball_vertices = mesh::validate::load(&obj, &Default::default())
        .unwrap()
        .mesh
        .vertices
        .len();
    let worst = against_obj_frames(&shown[1].frames, &frames, Some(ball_vertices));
    assert!(worst < 1e-5, "glTF against OBJ frames: {worst} m");
    // HDF5 output.
    let h5 = d.path().join("traj.h5");
    let (ok, text) = run(base(&h5, &grasp));
    assert!(ok && h5.is_file(), "{text}");
    // …which the lift test reads (the ball floats above the table here, so only the
    // reading is checked: the same episode from JSON and from HDF5).
    let lift = |t: &std::path::Path| {
        let ball_on_table = d.path().join("ball_table.obj");
        let m = mesh::primitives::icosphere([0.12, -0.03, 0.03], 0.03, 3);
        mesh::write::obj(&m, &ball_on_table).unwrap();
        tpgp(&[
            "sim",
            "lift",
            "--object",
            ball_on_table.to_str().unwrap(),
            "--trajectory",
            t.to_str().unwrap(),
        ])
    };
    let (ok_j, tj) = lift(&out);
    let (ok_h, th) = lift(&h5);
    assert!(ok_j && ok_h, "{tj}\n{th}");
    let outcome = |t: &str| t.lines().find(|l| l.contains("outcome")).map(str::to_owned);
    assert_eq!(outcome(&tj), outcome(&th));
    // A NaN in the grasp and an unknown output type are refused, naming the problem.
    let bad = d.path().join("bad.json");
    std::fs::write(
        &bad,
        std::fs::read_to_string(&grasp)
            .unwrap()
            .replacen("0.0]", "NaN]", 1),
    )
    .unwrap();
    let (ok, text) = run(base(&out, &bad));
    assert!(!ok && text.contains("bad.json"), "{text}");
    let (ok, text) = run(base(&d.path().join("t.csv"), &grasp));
    assert!(!ok && text.contains(".json or .h5"), "{text}");
}

/// A benchmark of one ball made in `dir` by `tpgp data synth`, with `synth` as the
/// config's `[synth]` keys and `grasps` samples kept: (objects folder, config, benchmark,
/// grid cache).
fn ball_benchmark(
    dir: &std::path::Path,
    synth: &str,
    grasps: usize,
) -> (
    std::path::PathBuf,
    std::path::PathBuf,
    std::path::PathBuf,
    std::path::PathBuf,
) {
    let objs = dir.join("objects");
    std::fs::create_dir(&objs).unwrap();
    let ball = mesh::primitives::icosphere([0.0, 0.0, 0.05], 0.033, 3);
    mesh::write::obj(&ball, &objs.join("ball.obj")).unwrap();
    let cfg = dir.join("small.toml");
    std::fs::write(&cfg, format!("[synth]\n{synth}")).unwrap();
    let (bench, cache) = (dir.join("b.h5"), dir.join("cache"));
    let s = |p: &std::path::Path| p.display().to_string();
    let (ok, text) = tpgp(&[
        "data",
        "synth",
        "--objects",
        &s(&objs),
        "--grasps-per-object",
        &grasps.to_string(),
        "--config",
        &s(&cfg),
        "--cache",
        &s(&cache),
        "--out",
        &s(&bench),
    ]);
    assert!(ok, "{text}");
    (objs, cfg, bench, cache)
}

#[test]
fn eval_shards_merge_back_survive_kills_and_repeat_bit_for_bit() {
    let d = tempfile::tempdir().unwrap();
    let (objs, cfg, bench, cache) = ball_benchmark(
        d.path(),
        "candidates_per_object = 12\nantipodal_candidates = 4\n",
        4,
    );
    let s = |p: &std::path::Path| p.display().to_string();
    let records = |dir: &std::path::Path| -> Vec<usize> {
        let mut v: Vec<usize> = std::fs::read_to_string(dir.join("records.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).unwrap()["sample"]
                    .as_u64()
                    .unwrap() as usize
            })
            .collect();
        v.sort();
        v
    };
    let run = |shard: Option<&str>, out: &std::path::Path| {
        let mut a = vec![
            "eval",
            "--benchmark",
            &s(&bench),
            "--methods",
            "linear",
            "--split",
            "all",
            "--cache",
            &s(&cache),
            "--out",
            &s(out),
        ]
        .into_iter()
        .map(str::to_owned)
        .collect::<Vec<_>>();
        if let Some(k) = shard {
            a.extend(["--shard".to_owned(), k.to_owned()]);
        }
        tpgp(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let whole = d.path().join("whole");
    let (ok, text) = run(None, &whole);
    assert!(ok, "{text}");
    let all = records(&whole);
    assert!(all.len() >= 2, "{all:?}");
    // A cluster's preparation job plans nothing; its shards (--no-prepare) refuse to
    // train the default HPoser they lack instead of building it (run in an empty folder,
    // where the default data/hposer/dz5 does not exist).
    let in_dir = |args: &[&str]| tpgp_at(d.path(), args);
    let prep = d.path().join("prep");
    let common = [
        "eval",
        "--benchmark",
        &s(&bench),
        "--cache",
        &s(&cache),
        "--out",
        &s(&prep),
    ];
    let (ok, text) = in_dir(&[&common[..], &["--methods", "linear", "--prepare-only"]].concat());
    assert!(ok && text.contains("prepared"), "{text}");
    assert!(
        !prep.join("records.jsonl").exists(),
        "--prepare-only ran samples"
    );
    let (ok, text) = in_dir(&[&common[..], &["--methods", "tpgp", "--no-prepare"]].concat());
    assert!(
        !ok && text.contains("--no-prepare") && text.contains("HPoser"),
        "{text}"
    );
    assert!(
        !d.path().join("data/hposer").exists(),
        "--no-prepare trained HPoser"
    );
    // While another process holds the folder (here: this one), a second writer is
    // refused and the records stay as they were; the benchmark likewise.
    let held = util::lock::Lock::acquire(&whole).unwrap();
    let before = std::fs::read(whole.join("records.jsonl")).unwrap();
    let (ok, text) = run(None, &whole);
    assert!(!ok && text.contains("another process is writing"), "{text}");
    assert_eq!(std::fs::read(whole.join("records.jsonl")).unwrap(), before);
    drop(held);
    let (ok, text) = run(None, &whole);
    assert!(ok, "{text}");
    assert_eq!(std::fs::read(whole.join("records.jsonl")).unwrap(), before);
    // A file-size limit (what a full disk does to a write) while records are appended:
    // an error naming the records file, the records before it intact, and the resumed
    // run equal to the uninterrupted one.
    let limited = d.path().join("limited");
    let eval_args = |out: &std::path::Path| {
        vec![
            "eval".to_owned(),
            "--benchmark".into(),
            s(&bench),
            "--methods".into(),
            "linear".into(),
            "--split".into(),
            "all".into(),
            "--renders".into(),
            "0".into(),
            "--gltf".into(),
            "0".into(),
            "--cache".into(),
            s(&cache),
            "--out".into(),
            s(out),
        ]
    };
    let (ok, text) = tpgp(
        &[eval_args(&limited), vec!["--limit".into(), "1".into()]]
            .concat()
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(ok, "{text}");
    let first = std::fs::read(limited.join("records.jsonl")).unwrap();
    let cap = first.len() as u64 + 100;
    let (code, text) = under_file_size_limit(&eval_args(&limited), cap);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("records.jsonl"), "{text}");
    let kept = std::fs::read(limited.join("records.jsonl")).unwrap();
    assert!(
        kept.starts_with(&first) && kept.len() as u64 <= cap,
        "{}",
        kept.len()
    );
    let (ok, text) = tpgp(
        &eval_args(&limited)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(ok, "{text}");
    assert_eq!(records(&limited), all);

    let held = util::lock::Lock::acquire(&bench).unwrap();
    let (ok, text) = tpgp(&[
        "data",
        "synth",
        "--objects",
        &s(&objs),
        "--config",
        &s(&cfg),
        "--out",
        &s(&bench),
    ]);
    assert!(!ok && text.contains("another process is writing"), "{text}");
    drop(held);
    let (one, two) = (d.path().join("s1"), d.path().join("s2"));
    assert!(run(Some("1/2"), &one).0 && run(Some("2/2"), &two).0);
    let (a, b) = (records(&one), records(&two));
    assert!(
        !a.is_empty() && !b.is_empty() && a.iter().all(|i| !b.contains(i)),
        "{a:?} {b:?}"
    );
    let merged = d.path().join("merged");
    let (ok, text) = tpgp(&["merge", "--out", &s(&merged), &s(&one), &s(&two)]);
    assert!(ok, "{text}");
    assert_eq!(records(&merged), all);
    // The shards' motions and renders (the first two samples of each, the defaults) are
    // gathered into the merged folder, and its report embeds every motion.
    let count = |dir: &std::path::Path, sub: &str| {
        std::fs::read_dir(dir.join(sub)).map_or(0, |r| r.count())
    };
    for sub in ["motions", "renders"] {
        let want = count(&one, sub) + count(&two, sub);
        assert!(want >= 2, "{sub}: {want}");
        assert_eq!(count(&merged, sub), want, "{sub}");
    }
    let page = std::fs::read_to_string(merged.join("report.html")).unwrap();
    assert_eq!(
        page.matches("class=\"motion\"").count(),
        count(&merged, "motions")
    );
    let (ok, text) = run(Some("3/2"), &d.path().join("bad"));
    assert!(!ok && text.contains("3/2"), "{text}");

    // Every field of every record but the timing and the batch size, in sample order.
    let fields = |dir: &std::path::Path| -> Vec<serde_json::Value> {
        let mut v: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("records.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut r: serde_json::Value = serde_json::from_str(l).unwrap();
                let o = r.as_object_mut().unwrap();
                o.remove("seconds");
                o.remove("batch");
                r
            })
            .collect();
        v.sort_by_key(|r| (r["method"].to_string(), r["sample"].as_u64()));
        v
    };
    // Killed with SIGKILL at several points — before its first record, after the first
    // batch (one seed's records), after the second — and started again: the records
    // equal the uninterrupted run's.
    let bin = env!("CARGO_BIN_EXE_tpgp");
    let three = |out: &std::path::Path| {
        let mut a = eval_args(out);
        a.extend(["--seeds".into(), "0,1,2".into()]);
        a
    };
    let reference = d.path().join("three-seeds");
    let (ok, text) = tpgp(
        &three(&reference)
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(ok, "{text}");
    let per_batch = all.len();
    assert_eq!(fields(&reference).len(), 3 * per_batch);
    let mut mid_run = 0;
    for k in [0, per_batch, 2 * per_batch] {
        let out = d.path().join(format!("killed-{k}"));
        let lines = || {
            std::fs::read_to_string(out.join("records.jsonl"))
                .map(|t| t.lines().count())
                .unwrap_or(0)
        };
        let mut child = Command::new(bin)
            .args(three(&out))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        while child.try_wait().unwrap().is_none() {
            if (k == 0 && out.join("inputs.json").is_file()) || (k > 0 && lines() >= k) {
                child.kill().unwrap();
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        child.wait().unwrap();
        let kept = lines();
        mid_run += usize::from(kept < 3 * per_batch);
        let (ok, text) = tpgp(&three(&out).iter().map(String::as_str).collect::<Vec<_>>());
        assert!(ok, "{text}");
        assert_eq!(
            fields(&out),
            fields(&reference),
            "killed after {kept} records"
        );
    }
    // A poll could in principle miss a batch's end; the kills must mostly land mid-run.
    assert!(
        mid_run >= 2,
        "only {mid_run} kills landed before the run ended"
    );
    // Bit-identical records from one run to the next, with one thread or two (libtorch's
    // and rayon's): planned with TPGP without HPoser, judged by the same lift test.
    let planned = |out: &std::path::Path, threads: &str| {
        let mut a = eval_args(out);
        a[4] = "tpgp-nohposer".into();
        a.extend(["--limit".into(), "2".into()]);
        let out = Command::new(bin)
            .args(&a)
            .env("OMP_NUM_THREADS", threads)
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let (two, again, one) = (
        d.path().join("threads-2"),
        d.path().join("threads-2-again"),
        d.path().join("threads-1"),
    );
    planned(&two, "2");
    planned(&again, "2");
    planned(&one, "1");
    assert_eq!(fields(&two).len(), 2);
    assert_eq!(fields(&two), fields(&again));
    // With one thread instead of two the plans need not be bit-identical — on an AVX-512
    // CPU libtorch's kernels sum in another order with another thread count, and 200
    // iterations amplify the last bits (measured: 0.3 % in a depth) — so the fields the
    // plan decides agree to 2 %; the physics (SD, the outcome, when the object moved)
    // can amplify them further and is not compared.
    for (x, y) in fields(&two).iter().zip(fields(&one)) {
        for k in ["method", "sample", "seed", "object", "grasp"] {
            assert_eq!(x[k], y[k], "{k}");
        }
        for k in ["tpv_cm3", "gpv_cm3", "max_depth_mm", "se_cm_s3", "se_wrist"] {
            let (a, b) = (x[k].as_f64().unwrap(), y[k].as_f64().unwrap());
            assert!(
                (a - b).abs() <= 2e-2 * a.abs().max(b.abs()).max(1.0),
                "{k}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn contactpose_prepares_through_the_cli_and_missing_datasets_say_how_to_make_them() {
    let d = tempfile::tempdir().unwrap();
    // A MANO-like model file: the open hand with a PCA basis (ContactPose fits are PCA).
    let mut hand = mano::open_hand().clone();
    let mut comps = vec![0.0; 45 * 45];
    for i in 0..45 {
        comps[i * 45 + i] = 1.0;
    }
    hand.hands_components = Some(comps);
    let model = d.path().join("hand.h5");
    mano::file::save(&hand, &model).unwrap();
    let objects = d.path().join("object_models");
    std::fs::create_dir_all(&objects).unwrap();
    let cube = mesh::primitives::cuboid([-0.03, -0.03, -0.04], [0.03, 0.03, 0.04]);
    mesh::write::ply(&cube, &objects.join("mug.ply")).unwrap();
    let grasp = d.path().join("contactpose_data/full1_use/mug");
    std::fs::create_dir_all(&grasp).unwrap();
    let right = serde_json::json!({
        "valid": true,
        "pose": [0.1, 0.2, 0.3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
        "betas": [0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
        "mTc": {"translation": [0.0, -0.1, 0.05], "rotation": [1, 0, 0, 0]}
    });
    std::fs::write(
        grasp.join("mano_fits_15.json"),
        serde_json::json!([null, right]).to_string(),
    )
    .unwrap();
    let out = d.path().join("cp.h5");
    let (ok, text) = tpgp(&[
        "data",
        "contactpose",
        "--dir",
        d.path().join("contactpose_data").to_str().unwrap(),
        "--objects",
        objects.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--cache",
        d.path().join("cache").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    assert!(text.contains("\"samples\": 1"), "{text}");
    let b = benchmark::Benchmark::load(&out).unwrap();
    assert_eq!(b.samples.len(), 1);
    assert_eq!(b.objects[0].split, benchmark::Split::Test);

    // Real datasets that are not prepared yet: the error names the command that makes them.
    let missing = d.path().join("nothing.h5");
    let (ok, text) = tpgp(&["eval", "--dataset", "grab", "--limit", "1"]);
    assert!(!ok && text.contains("prepare-grab"), "{text}");
    let (ok, text) = tpgp(&["eval", "--dataset", "imagenet"]);
    assert!(
        !ok && text.contains("synthetic, ycb, grab or contactpose"),
        "{text}"
    );
    let (ok, text) = tpgp(&["eval", "--benchmark", missing.to_str().unwrap()]);
    assert!(!ok && text.contains("no such benchmark file"), "{text}");
}

/// `copies` damaged copies of `good` (one random byte changed each, at random places),
/// each read by `read(copy)`: every one must fail with exit code 1 (no crash, no signal)
/// and a message naming the copy.
fn damaged_copies_fail_cleanly(
    good: &std::path::Path,
    copies: usize,
    seed: u64,
    read: impl Fn(&std::path::Path) -> std::process::Output,
) {
    let bytes = std::fs::read(good).unwrap();
    let mut rng = util::SplitMix(seed);
    for k in 0..copies {
        let mut bad = bytes.clone();
        let at = (rng.next_u64() % bytes.len() as u64) as usize;
        bad[at] ^= 1 + (rng.next_u64() % 255) as u8;
        let name = format!(
            "damaged-{k}-{}",
            good.file_name().unwrap().to_string_lossy()
        );
        let copy = good.with_file_name(name);
        std::fs::write(&copy, &bad).unwrap();
        let out = read(&copy);
        let text = String::from_utf8_lossy(&out.stderr).into_owned()
            + &String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(1),
            "byte {at} of {} changed: {text}",
            good.display()
        );
        assert!(
            text.contains(&*copy.file_name().unwrap().to_string_lossy()),
            "byte {at}: {text}"
        );
        std::fs::remove_file(&copy).unwrap();
    }
}

#[test]
fn damaged_benchmarks_hand_models_and_checkpoints_are_errors_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_tpgp");
    let s = |p: &std::path::Path| p.display().to_string();
    // A benchmark: one ball, few candidates.
    let (_, _, bench, _) = ball_benchmark(
        d.path(),
        "candidates_per_object = 8\nantipodal_candidates = 4\nmin_grasps = 1\n",
        2,
    );
    damaged_copies_fail_cleanly(&bench, 24, 1, |p| {
        Command::new(bin)
            .args(["data", "info", &s(p)])
            .output()
            .unwrap()
    });
    // A hand model file written by `hand save`.
    let hand = d.path().join("hand.h5");
    assert!(tpgp(&["hand", "save", "--out", &s(&hand)]).0);
    assert!(tpgp(&["hand", "info", "--model", &s(&hand)]).0);
    damaged_copies_fail_cleanly(&hand, 24, 2, |p| {
        Command::new(bin)
            .args(["hand", "info", "--model", &s(p)])
            .output()
            .unwrap()
    });
    // An HPoser checkpoint: resuming its training reads the weights.
    let hp = d.path().join("hp");
    let train = |out: &std::path::Path, epochs: &str| {
        Command::new(bin)
            .args([
                "train-hposer",
                "--dataset",
                "anatomical",
                "--samples",
                "400",
                "--epochs",
                epochs,
                "--out",
                &s(out),
            ])
            .output()
            .unwrap()
    };
    assert!(train(&hp, "1").status.success());
    let weights = hp.join("hposer.safetensors");
    let bytes = std::fs::read(&weights).unwrap();
    let mut rng = util::SplitMix(3);
    for k in 0..8 {
        let copy = d.path().join(format!("hp-{k}"));
        std::fs::create_dir(&copy).unwrap();
        std::fs::copy(hp.join("hposer.json"), copy.join("hposer.json")).unwrap();
        let mut bad = bytes.clone();
        let at = (rng.next_u64() % bytes.len() as u64) as usize;
        bad[at] ^= 1 + (rng.next_u64() % 255) as u8;
        std::fs::write(copy.join("hposer.safetensors"), &bad).unwrap();
        let out = train(&copy, "2");
        let text = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "byte {at}: {text}");
        assert!(
            text.contains(&format!("hp-{k}")) && text.contains("hposer.safetensors"),
            "byte {at}: {text}"
        );
    }
}

#[test]
fn foreign_hdf5_files_are_read_in_a_child_first_so_a_crash_or_hang_is_an_error() {
    let d = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_tpgp");
    let s = |p: &std::path::Path| p.display().to_string();
    let ours = d.path().join("hand.h5");
    assert!(tpgp(&["hand", "save", "--out", &s(&ours)]).0);
    let plain = d.path().join("plain.h5");
    // A copy as another program (h5py) writes one: no tpgp-rs checksum block.
    util::h5::plain_copy(&ours, &plain).unwrap();
    let (ok, text) = tpgp(&["hand", "info", "--model", &s(&plain)]);
    assert!(ok && text.contains("1300"), "{text}");
    let bytes = std::fs::read(&plain).unwrap();
    // One changed byte in the file's two ends (superblock, object headers, heaps): the
    // first 24 copies, and three that crash a process reading the whole file with
    // Ubuntu's libhdf5 1.10.8 (a SIGSEGV inside libhdf5, which killed `hand info` itself
    // before reads were isolated; a SIGABRT on a damaged length) or send it into an
    // endless loop.
    let regressions = [769, 1058, 1341];
    let mut rng = util::SplitMix(7);
    let mut refused = 0;
    for k in 0..=1341 {
        let r = (rng.next_u64() % 4096) as usize;
        let at = if k % 2 == 0 { r } else { bytes.len() - 1 - r };
        let flip = 1 + (rng.next_u64() % 255) as u8;
        if k >= 24 && !regressions.contains(&k) {
            continue;
        }
        let mut bad = bytes.clone();
        bad[at] ^= flip;
        let copy = d.path().join(format!("foreign-{k}.h5"));
        std::fs::write(&copy, &bad).unwrap();
        let out = Command::new(bin)
            .args(["hand", "info", "--model", &s(&copy)])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(
            matches!(out.status.code(), Some(0 | 1)),
            "byte {at}: {:?} {text}",
            out.status
        );
        if out.status.code() == Some(1) {
            refused += 1;
            assert!(
                text.contains(&format!("foreign-{k}.h5")),
                "byte {at}: {text}"
            );
        }
        if regressions.contains(&k) {
            // Where this machine's libhdf5 does crash or hang on the file read in full,
            // the command must have said so.
            let mut probe = Command::new(bin)
                .args([util::h5::PROBE_ARG, &s(&copy)])
                .spawn()
                .unwrap();
            let t0 = std::time::Instant::now();
            let died = loop {
                if let Some(st) = probe.try_wait().unwrap() {
                    break st.code().is_none();
                }
                if t0.elapsed() > util::h5::probe_timeout(bad.len() as u64) {
                    probe.kill().unwrap();
                    probe.wait().unwrap();
                    break true;
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            };
            println!("copy {k} (byte {at}): libhdf5 crashed or hung: {died}; {text}");
            if died {
                assert_eq!(out.status.code(), Some(1), "byte {at}: {text}");
                assert!(
                    text.contains("crashed the separate process")
                        || text.contains("did not finish"),
                    "byte {at}: {text}"
                );
            }
        }
    }
    println!("{refused} of 27 damaged foreign copies refused");
}

/// Runs `args` as `tpgp` with a file-size limit of `cap` bytes (what a full disk does to
/// a write: EFBIG, which the binary turns into an error) → (exit code, stderr).
fn under_file_size_limit(args: &[String], cap: u64) -> (Option<i32>, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_tpgp"));
    cmd.args(args);
    // SAFETY: setrlimit is async-signal-safe; it runs in the child between fork and exec.
    unsafe {
        use std::os::unix::process::CommandExt;
        cmd.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: cap,
                rlim_max: cap,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs `args` as `tpgp`, SIGKILLs it once `ready()` holds (polled every 2 ms) and
/// waits; true when the kill landed before the command finished on its own.
fn kill_when(args: &[String], ready: impl Fn() -> bool) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_tpgp"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut killed = false;
    while child.try_wait().unwrap().is_none() {
        if ready() {
            child.kill().unwrap();
            killed = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    let status = child.wait().unwrap();
    killed && !status.success()
}

#[test]
fn data_synth_and_train_hposer_killed_and_restarted_end_as_an_uninterrupted_run() {
    let d = tempfile::tempdir().unwrap();
    let s = |p: &std::path::Path| p.display().to_string();
    let run = |args: &[String]| {
        let (ok, text) = tpgp(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(ok, "{text}");
    };
    // Synthesis of three objects, one at a time, killed once the first is in its parts
    // folder and again once the second is: the benchmark file equals the uninterrupted
    // run's byte for byte.
    let objs = d.path().join("objects");
    std::fs::create_dir(&objs).unwrap();
    for (name, m) in [
        (
            "ball",
            mesh::primitives::icosphere([0.0, 0.0, 0.04], 0.03, 3),
        ),
        (
            "box",
            mesh::primitives::cuboid([-0.03, -0.025, 0.0], [0.03, 0.025, 0.07]),
        ),
        ("can", mesh::primitives::cylinder(0.03, 0.1, 24)),
    ] {
        mesh::write::obj(&m, &objs.join(format!("{name}.obj"))).unwrap();
    }
    let cfg = d.path().join("small.toml");
    std::fs::write(
        &cfg,
        "[synth]\ncandidates_per_object = 12\nantipodal_candidates = 4\nmin_grasps = 1\n",
    )
    .unwrap();
    let synth = |out: &std::path::Path| -> Vec<String> {
        [
            "data",
            "synth",
            "--objects",
            &s(&objs),
            "--grasps-per-object",
            "2",
            "--jobs",
            "1",
            "--config",
            &s(&cfg),
            "--cache",
            &s(&d.path().join("cache")),
            "--out",
            &s(out),
        ]
        .map(str::to_owned)
        .to_vec()
    };
    let reference = d.path().join("reference.h5");
    run(&synth(&reference));
    let killed = d.path().join("killed.h5");
    let parts = d.path().join("killed.parts");
    let done = |n: usize| {
        std::fs::read_dir(&parts)
            .map(|r| {
                r.filter_map(Result::ok)
                    .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
                    .count()
            })
            .unwrap_or(0)
            >= n
    };
    let mut mid_run = 0;
    for n in [1, 2] {
        mid_run += usize::from(kill_when(&synth(&killed), || done(n)));
        assert!(
            !killed.exists() || mid_run < n,
            "the file exists before the run ended"
        );
    }
    run(&synth(&killed));
    assert!(
        std::fs::read(&killed).unwrap() == std::fs::read(&reference).unwrap(),
        "the resumed benchmark differs from the uninterrupted one"
    );
    assert!(!parts.exists(), "the parts folder outlived the file");
    // A file-size limit below the benchmark's size (a full disk as the file is written):
    // an error naming the file, no file under its name, and the rerun without the limit
    // byte for byte the uninterrupted run's.
    let full = d.path().join("full.h5");
    let size = std::fs::metadata(&reference).unwrap().len();
    let (code, text) = under_file_size_limit(&synth(&full), size / 2);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("full.h5"), "{text}");
    assert!(!full.exists(), "a cut-short benchmark under the final name");
    run(&synth(&full));
    assert!(
        std::fs::read(&full).unwrap() == std::fs::read(&reference).unwrap(),
        "the benchmark after a full disk differs from the uninterrupted one"
    );
    // HPoser training killed once its first epoch's checkpoint is written: the weights
    // and sidecar equal the uninterrupted run's.
    let train = |out: &std::path::Path| -> Vec<String> {
        [
            "train-hposer",
            "--dataset",
            "anatomical",
            "--samples",
            "400",
            "--epochs",
            "3",
            "--out",
            &s(out),
        ]
        .map(str::to_owned)
        .to_vec()
    };
    let (hp_ref, hp) = (d.path().join("hp-ref"), d.path().join("hp-killed"));
    run(&train(&hp_ref));
    let epochs = || -> u64 {
        std::fs::read_to_string(hp.join("hposer.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["epochs_done"].as_u64())
            .unwrap_or(0)
    };
    mid_run += usize::from(kill_when(&train(&hp), || epochs() >= 1));
    run(&train(&hp));
    // The same training with a file-size limit below the checkpoint's size: an error
    // naming it, and the rerun's files the uninterrupted run's.
    let hp_full = d.path().join("hp-full");
    let weights = std::fs::metadata(hp_ref.join("hposer.safetensors"))
        .unwrap()
        .len();
    let (code, text) = under_file_size_limit(&train(&hp_full), weights / 2);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("hposer.safetensors"), "{text}");
    run(&train(&hp_full));
    for dir in [&hp, &hp_full] {
        for f in ["hposer.safetensors", "hposer.json"] {
            assert!(
                std::fs::read(dir.join(f)).unwrap() == std::fs::read(hp_ref.join(f)).unwrap(),
                "{f} differs after the kill or the full disk ({})",
                dir.display()
            );
        }
    }
    // A poll could in principle miss the moment; the kills must mostly land mid-run.
    assert!(
        mid_run >= 2,
        "only {mid_run} of 3 kills landed before the run ended"
    );
}

#[test]
fn robot_grasps_replay_in_the_physics_exactly_and_their_plans_export() {
    // `tpgp hand grasps` on one YCB object with the Allegro hand, then `tpgp sim lift`
    // and `sim hold --grasp` replay its first accepted grasp from the file: the same
    // height gain and displacement, bit for bit (the file's numbers round-trip).
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    let allegro = root.join("robot-hands/allegro_hand/allegro_hand_right.urdf");
    let ycb = root.join("ycb/lowpoly");
    if !allegro.is_file() || !ycb.is_dir() {
        eprintln!(
            "skipped: {} or {} not found",
            allegro.display(),
            ycb.display()
        );
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let cfg = d.path().join("few.toml");
    std::fs::write(
        &cfg,
        "[synth]\ncandidates_per_object = 6\ntop_candidates = 2\n",
    )
    .unwrap();
    let out = d.path().join("grasps.json");
    let (ok, text) = tpgp(&[
        "hand",
        "grasps",
        "--model",
        allegro.to_str().unwrap(),
        "--objects",
        ycb.to_str().unwrap(),
        "--only",
        "003_cracker_box",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{text}");
    assert!(text.contains("| 003_cracker_box | 8 |"), "{text}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(doc["hand"], "allegro_right");
    assert_eq!(doc["dofs"].as_array().unwrap().len(), 16);
    let g = &doc["objects"][0]["accepted"][0];
    assert!(g.is_object(), "no accepted grasp: {text}");
    let object = ycb.join("003_cracker_box.obj");
    let run = |cmd: &str, grasp: &str| {
        let report = d.path().join(format!("{cmd}.json"));
        let (ok, text) = tpgp(&[
            "sim",
            cmd,
            "--model",
            allegro.to_str().unwrap(),
            "--object",
            object.to_str().unwrap(),
            "--trajectory",
            out.to_str().unwrap(),
            "--grasp",
            grasp,
            "--report",
            report.to_str().unwrap(),
        ]);
        (ok, text, report)
    };
    let (ok, text, report) = run("lift", "003_cracker_box/0");
    assert!(ok, "{text}");
    let lift: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap();
    assert_eq!(lift["success"], true);
    assert_eq!(lift["height_gain_cm"].as_f64(), g["lift_cm"].as_f64());
    let (ok, text, report) = run("hold", "003_cracker_box/0");
    assert!(ok, "{text}");
    let sd: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report).unwrap()).unwrap();
    assert_eq!(sd["sd_cm"].as_f64(), g["sd_cm"].as_f64());
    let n = doc["objects"][0]["accepted"].as_array().unwrap().len();
    let (ok, text, _) = run("lift", "003_cracker_box/99");
    assert!(
        !ok && text.contains(&format!("has {n} accepted grasps, no grasp 99")),
        "{text}"
    );
    let (ok, text, _) = run("lift", "nothing");
    assert!(!ok && text.contains("expected OBJECT/K"), "{text}");
    // `tpgp hand plan` to that grasp, TPGP and the line, with the motion and the OBJ
    // frames: the two files, written by different paths, hold the same hands.
    std::fs::write(
        &cfg,
        "[synth]\ncandidates_per_object = 6\ntop_candidates = 2\n[planner]\nmax_iters = 30\n",
    )
    .unwrap();
    let plan = d.path().join("plan");
    let plan_args = |methods: &str| {
        vec![
            "hand".to_string(),
            "plan".into(),
            "--model".into(),
            allegro.to_str().unwrap().into(),
            "--grasps".into(),
            out.to_str().unwrap().into(),
            "--objects".into(),
            ycb.to_str().unwrap().into(),
            "--per-object".into(),
            "1".into(),
            "--methods".into(),
            methods.into(),
            "--gltf".into(),
            "1".into(),
            "--export-meshes".into(),
            "1".into(),
            "--config".into(),
            cfg.to_str().unwrap().into(),
            "--cache".into(),
            d.path().join("cache").to_str().unwrap().into(),
            "--out".into(),
            plan.to_str().unwrap().into(),
        ]
    };
    let args = plan_args("tpgp-nohposer,linear");
    let (ok, text) = tpgp(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{text}");
    // The records are the human hand's, judged by the robot's solids and physics; the
    // tables are Tables I–III.
    let records = eval::Store::read(&plan).unwrap().records;
    assert_eq!(records.len(), 2);
    let tpgp_row = records
        .iter()
        .find(|r| r.method == "tpgp-nohposer")
        .unwrap();
    let line = records.iter().find(|r| r.method == "linear").unwrap();
    assert_eq!((tpgp_row.sample, line.sample), (0, 0));
    assert_eq!(tpgp_row.object, "003_cracker_box");
    for r in &records {
        assert!(
            r.tpv_cm3.is_finite() && r.tpv_cm3 >= 0.0 && r.gpv_cm3 >= 0.0,
            "{r:?}"
        );
        assert!(r.se_cm_s3.is_finite() && r.se_cm_s3 > 0.0, "{r:?}");
        assert!(r.sd_cm.is_finite(), "{r:?}");
    }
    let tables = std::fs::read_to_string(plan.join("tables.md")).unwrap();
    assert!(tables.contains("**Table I — trajectories**"), "{tables}");
    assert!(tables.contains("| tpgp-nohposer | 1 / 1 / 1 |"), "{tables}");
    assert!(
        tables.contains("**Table II — the grasp (last pose)**"),
        "{tables}"
    );
    assert!(plan.join("report.html").is_file());
    let problems: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(plan.join("problems.json")).unwrap())
            .unwrap();
    assert_eq!(problems["hand"], "allegro_right");
    assert_eq!(problems["dofs"].as_array().unwrap().len(), 16);
    assert_eq!(
        problems["problems"][0]["target"].as_array().unwrap().len(),
        22
    );
    // A second run with one more method plans only that one: the first two records stay
    // as they were, byte for byte.
    let before = std::fs::read_to_string(plan.join("records.jsonl")).unwrap();
    let args = plan_args("tpgp-nohposer,linear,tpgp-nojto-nohposer");
    let (ok, text) = tpgp(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{text}");
    let after = std::fs::read_to_string(plan.join("records.jsonl")).unwrap();
    assert!(
        after.starts_with(&before) && after.lines().count() == 3,
        "{after}"
    );
    let tables = std::fs::read_to_string(plan.join("tables.md")).unwrap();
    assert!(tables.contains("**Table III — ablation**"), "{tables}");
    // Another seed in the same folder is refused, naming what differs.
    let mut args = plan_args("linear");
    args.extend(["--seed".into(), "5".into()]);
    let (ok, text) = tpgp(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        !ok && text.contains("other inputs") && text.contains("seed"),
        "{text}"
    );
    // `tpgp eval --hand` makes the grasps itself (the same config and seed: the same
    // grasps) and plans them: its records equal `hand plan`'s but for the timing.
    let one = d.path().join("one-object");
    std::fs::create_dir_all(&one).unwrap();
    std::fs::copy(&object, one.join("003_cracker_box.obj")).unwrap();
    let evald = d.path().join("eval-robot");
    let cache = d.path().join("cache");
    let eval_args = |extra: &[&str]| {
        let mut v = vec![
            "eval",
            "--hand",
            allegro.to_str().unwrap(),
            "--objects",
            one.to_str().unwrap(),
            "--per-object",
            "1",
            "--methods",
            "tpgp-nohposer,linear",
            "--renders",
            "0",
            "--gltf",
            "0",
            "--config",
            cfg.to_str().unwrap(),
            "--cache",
            cache.to_str().unwrap(),
            "--out",
            evald.to_str().unwrap(),
        ];
        v.extend_from_slice(extra);
        tpgp(&v)
    };
    let (ok, text) = eval_args(&[]);
    assert!(ok, "{text}");
    assert!(text.contains("**Table I — trajectories**"), "{text}");
    let grasps_made: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(evald.join("grasps.json")).unwrap()).unwrap();
    assert_eq!(
        grasps_made["objects"][0]["accepted"],
        doc["objects"][0]["accepted"]
    );
    let mine = eval::Store::read(&evald).unwrap().records;
    assert_eq!(mine.len(), 2);
    for r in &mine {
        let mut theirs = records
            .iter()
            .find(|x| x.method == r.method)
            .unwrap()
            .clone();
        theirs.seconds = r.seconds;
        assert_eq!(r, &theirs);
    }
    let (ok, text) = eval_args(&["--shard", "1/2"]);
    assert!(
        !ok && text.contains("--shard is for the human hand's benchmark"),
        "{text}"
    );
    let glb = plan.join("motions/003_cracker_box_00.glb");
    let shown = motion_gltf::read::read(&std::fs::read(&glb).unwrap()).unwrap();
    let names: Vec<&str> = shown.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["tpgp-nohposer", "linear"]);
    for m in &shown {
        assert_eq!(m.frames.len(), 41, "{}", m.name);
        let dir = d
            .path()
            .join(format!("plan/meshes/003_cracker_box_00_{}", m.name));
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 41);
        let worst = against_obj_frames(&m.frames, &dir, None);
        assert!(
            worst < 1e-5,
            "{}: glTF against OBJ frames: {worst} m",
            m.name
        );
    }
    // Both start from the same pose.
    let first = |m: &motion_gltf::read::Shown| m.frames[0].clone();
    let gap = first(&shown[0])
        .iter()
        .zip(first(&shown[1]))
        .map(|(a, b)| (0..3).map(|c| (a[c] - b[c]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(gap < 1e-5, "the starts differ by {gap} m");
}

/// The largest coordinate difference between glTF keyframes and the hand in the OBJ
/// frames `dir/frame_KKKK.obj` (the object first: its vertex count, or `None` for "the
/// file's last vertices are the hand's").
fn against_obj_frames(
    frames: &[Vec<[f64; 3]>],
    dir: &std::path::Path,
    object_vertices: Option<usize>,
) -> f64 {
    let mut worst = 0f64;
    for (k, f) in frames.iter().enumerate() {
        let text = std::fs::read_to_string(dir.join(format!("frame_{k:04}.obj"))).unwrap();
        let v: Vec<[f64; 3]> = text
            .lines()
            .filter_map(|l| l.strip_prefix("v "))
            .map(|l| {
                let x: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
                [x[0], x[1], x[2]]
            })
            .collect();
        let hand = &v[object_vertices.unwrap_or(v.len().saturating_sub(f.len()))..];
        assert_eq!(hand.len(), f.len(), "frame {k}");
        for (a, b) in f.iter().zip(hand) {
            for c in 0..3 {
                worst = worst.max((a[c] - b[c]).abs());
            }
        }
    }
    worst
}

#[test]
fn data_synth_for_a_robot_hand_refuses_what_does_not_apply() {
    // Refused before any file is read: the URDF need not exist.
    let d = tempfile::tempdir().unwrap();
    let h = d.path().join("hand.urdf");
    let run = |extra: &[&str]| {
        let mut v = vec!["data", "synth", "--hand", h.to_str().unwrap()];
        v.extend_from_slice(extra);
        tpgp(&v)
    };
    let (ok, text) = run(&["--out", "g.h5"]);
    assert!(!ok && text.contains("give --out FILE.json"), "{text}");
    let (ok, text) = run(&["--size", "full", "--out", "g.json"]);
    assert!(!ok && text.contains("--size full"), "{text}");
    let (ok, text) = run(&["--model", "x.h5", "--out", "g.json"]);
    assert!(!ok && text.contains("give one hand"), "{text}");
    let (ok, text) = run(&["--families", "plate", "--out", "g.json"]);
    assert!(!ok && text.contains("cannot be used with"), "{text}");
    // And the URDF itself, once it is read: an error naming it.
    let (ok, text) = run(&["--out", "g.json"]);
    assert!(!ok && text.contains("hand.urdf"), "{text}");
}
