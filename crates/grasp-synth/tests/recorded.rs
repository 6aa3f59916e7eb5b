//! The GRAB and ContactPose loaders, and the assembly of what they read, on fixtures written in the real formats by our own code
//! (GRAB's pickled npz through scripts/grab_npz.py, ContactPose's JSON and PLY directly):
//! the known poses, object placements and frame choices come back, and malformed files
//! are errors naming the file.

use std::path::Path;
use std::process::Command;

use benchmark::{Benchmark, Pose51, Split, contactpose, grab};
use grasp_synth::{Synthesiser, assemble_recorded};
use mano::{HandModel, open_hand, rotation_matrix};
use serde_json::json;
use tch::{Device, Kind, Tensor};

fn config() -> tpgp_config::Config {
    let mut cfg = tpgp_config::Config::default();
    cfg.synth.candidates_per_object = 4;
    cfg.synth.iterations = 5;
    cfg
}

/// The open hand with a PCA basis (a permutation of θp's axes) and a non-zero mean, so the
/// PCA and mean paths are exercised without the licensed model.
fn pca_hand() -> HandModel {
    let mut h = open_hand().clone();
    let mut comps = vec![0.0; 45 * 45];
    for i in 0..45 {
        comps[i * 45 + (i * 7) % 45] = 1.0;
    }
    h.hands_components = Some(comps);
    h.hands_mean = std::array::from_fn(|k| 0.01 * (k % 5) as f64);
    h
}

fn python() -> Option<String> {
    let py = std::env::var("TPGP_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&py)
        .args(["-c", "import numpy, h5py"])
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        return Some(py);
    }
    assert!(
        std::env::var("TPGP_REQUIRE_PYTHON_CHECKS").is_err(),
        "TPGP_REQUIRE_PYTHON_CHECKS is set but `{py} -c 'import numpy, h5py'` fails"
    );
    eprintln!("skipped: numpy / h5py not importable (cargo xtask test installs them)");
    None
}

fn script() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/grab_npz.py")
}

fn run_py(py: &str, args: &[&std::ffi::OsStr]) -> (bool, String) {
    let out = Command::new(py).arg(script()).args(args).output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

/// GRAB's object placement, written as GRAB's code does it: row vectors, `v @ R + t`.
fn row_vector_place(v: [f64; 3], aa: [f64; 3], t: [f64; 3]) -> [f64; 3] {
    let r = rotation_matrix(aa);
    std::array::from_fn(|j| (0..3).map(|i| v[i] * r[i][j]).sum::<f64>() + t[j])
}

fn f32r(x: f64) -> f64 {
    f64::from(x as f32)
}

/// One fixture sequence at 120 fps: the hand moves along −x toward the object for
/// `lift` frames, closing its fingers; from `lift` on the object rises with the hand.
struct Seq {
    object: &'static str,
    subject: &'static str,
    frames: usize,
    lift: usize,
    fullpose: bool,
    framerate: f64,
}

const OBJ_AA: [f64; 3] = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
const OBJ_T: [f64; 3] = [0.3, 0.1, 0.8];
const HAND_AA: [f64; 3] = [0.1, -1.4, 0.2];

fn hand_at(s: &Seq, f: usize) -> ([f64; 3], [f64; 45]) {
    let a = (f.min(s.lift) as f64) / s.lift as f64;
    let up = f.saturating_sub(s.lift) as f64 * 0.001;
    let t = [0.75 - 0.65 * a, 0.05, 0.75 + up];
    let hp = std::array::from_fn(|k| if k % 3 == 2 { 0.5 * a } else { 0.02 * a });
    (t, hp)
}

fn sequence_json(s: &Seq, take: usize) -> serde_json::Value {
    let (mut go, mut tr, mut fp, mut pca, mut oo, mut ot) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for f in 0..s.frames {
        let (t, hp) = hand_at(s, f);
        go.push(HAND_AA.to_vec());
        tr.push(t.to_vec());
        fp.push(hp.to_vec());
        // The PCA basis is a permutation: coefficient i drives θp[(7 i) % 45].
        pca.push((0..24).map(|i| hp[(i * 7) % 45]).collect::<Vec<_>>());
        oo.push(OBJ_AA.to_vec());
        let up = f.saturating_sub(s.lift) as f64 * 0.001;
        ot.push(vec![OBJ_T[0], OBJ_T[1], OBJ_T[2] + up]);
    }
    let mut v = json!({
        "subject": s.subject, "object": s.object, "intent": "pass", "take": take,
        "framerate": s.framerate,
        "rhand_global_orient": go, "rhand_transl": tr,
        "object_global_orient": oo, "object_transl": ot,
    });
    if s.fullpose {
        v["rhand_fullpose"] = json!(fp);
    } else {
        v["rhand_hand_pose"] = json!(pca);
    }
    v
}

fn object_mesh() -> mesh::TriMesh {
    mesh::primitives::cuboid([-0.03, -0.02, -0.05], [0.03, 0.02, 0.05])
}

fn write_grab(dir: &Path, seqs: &[Seq], model: &HandModel, py: &str) {
    let meshes = dir.join("tools/object_meshes/contact_meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    for s in seqs {
        mesh::write::ply(&object_mesh(), &meshes.join(format!("{}.ply", s.object))).unwrap();
    }
    // s1's template: the model's, 1 mm along +x (its root joint moves by exactly that).
    let tdir = dir.join("tools/subject_meshes/male");
    std::fs::create_dir_all(&tdir).unwrap();
    let mut t = model.rest_mesh();
    for v in &mut t.vertices {
        v[0] += 0.001;
    }
    mesh::write::ply(&t, &tdir.join("s1_rhand.ply")).unwrap();
    let spec = json!({"sequences": seqs.iter().enumerate().map(|(i, s)| sequence_json(s, i + 1)).collect::<Vec<_>>()});
    let spec_path = dir.join("spec.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let (ok, text) = run_py(
        py,
        &["fixture".as_ref(), spec_path.as_os_str(), dir.as_os_str()],
    );
    assert!(ok, "{text}");
}

#[test]
fn grab_sequences_become_samples_with_toch_frames_and_row_vector_objects() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let model = pca_hand();
    let seqs = [
        Seq {
            object: "mug",
            subject: "s1",
            frames: 321,
            lift: 200,
            fullpose: true,
            framerate: 120.0,
        },
        Seq {
            object: "apple",
            subject: "s2",
            frames: 241,
            lift: 160,
            fullpose: false,
            framerate: 120.0,
        },
        Seq {
            object: "cubesmall",
            subject: "s3",
            frames: 101,
            lift: 60,
            fullpose: true,
            framerate: 120.0,
        },
    ];
    write_grab(dir.path(), &seqs, &model, &py);
    let raw = dir.path().join("raw.h5");
    let (ok, text) = run_py(
        &py,
        &["read".as_ref(), dir.path().as_os_str(), raw.as_os_str()],
    );
    assert!(ok, "{text}");

    let cfg = config();
    let syn = Synthesiser::new(&model, &cfg, None).unwrap();
    let (recorded, report) = grab::prepare(&raw, dir.path(), &model, &cfg, |_, _| {}).unwrap();
    let bench = assemble_recorded(&syn, &cfg, recorded).unwrap();
    println!("{report:?}");
    assert_eq!(report.sequences, 3);
    assert_eq!(report.samples, 2, "mug (test) and apple (val)");
    assert_eq!(report.corpus_sequences, 1);
    assert_eq!(
        report.corpus_poses,
        101usize.div_ceil(4),
        "every 4th frame of cubesmall"
    );
    assert_eq!(report.missing_templates, 2, "only s1 has a template");

    let layer = mano::HandLayer::new(&model, Device::Cpu, Kind::Double, true).unwrap();
    for (s, name, split) in [
        (&seqs[0], "mug@s1_mug_pass_1", Split::Test),
        (&seqs[1], "apple@s2_apple_pass_2", Split::Val),
    ] {
        let oi = bench
            .objects
            .iter()
            .position(|o| o.name == name)
            .unwrap_or_else(|| {
                panic!(
                    "{name} missing: {:?}",
                    bench.objects.iter().map(|o| &o.name).collect::<Vec<_>>()
                )
            });
        let o = &bench.objects[oi];
        assert_eq!(o.split, split);
        // The object as GRAB places it (row vectors), then on the table.
        let placed: Vec<[f64; 3]> = object_mesh()
            .vertices
            .iter()
            .map(|v| row_vector_place(*v, OBJ_AA.map(f32r), OBJ_T.map(f32r)))
            .collect();
        let lo = [0, 1, 2].map(|k| placed.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min));
        let hi = [0, 1, 2].map(|k| {
            placed
                .iter()
                .map(|p| p[k])
                .fold(f64::NEG_INFINITY, f64::max)
        });
        let off = [-0.5 * (lo[0] + hi[0]), -0.5 * (lo[1] + hi[1]), -lo[2]];
        for (a, b) in o.mesh.vertices.iter().zip(&placed) {
            for k in 0..3 {
                assert!(
                    (a[k] - (b[k] + off[k])).abs() < 1e-6,
                    "{a:?} vs {b:?} + {off:?}"
                );
            }
        }
        // The turned box is 4 cm along x and 6 cm along y (the vertex-by-vertex check
        // above is what tells row from column vectors: they turn it by ∓90°).
        let ext = [0, 1].map(|k| {
            let v = o.mesh.vertices.iter().map(|p| p[k]);
            v.clone().fold(f64::NEG_INFINITY, f64::max) - v.fold(f64::INFINITY, f64::min)
        });
        assert!(
            (ext[0] - 0.04).abs() < 1e-6 && (ext[1] - 0.06).abs() < 1e-6,
            "{ext:?}"
        );

        let sample = bench.samples.iter().find(|x| x.object == oi).unwrap();
        // The grasp: the last 30-fps frame before the object moved 5 mm (it rises 1 mm per
        // 120-fps frame from `lift`): frames 0, 4, …; the first moved one is > lift + 5.
        let first_moved = (0..s.frames).step_by(4).find(|&f| f > s.lift + 5).unwrap();
        let g = first_moved - 4;
        let expect = |f: usize| -> Pose51 {
            let (t, hp) = hand_at(s, f);
            let shift = if s.subject == "s1" { 0.001 } else { 0.0 };
            let mut p = [0.0; 51];
            for k in 0..3 {
                p[k] = f32r(t[k]) + off[k] + if k == 0 { shift } else { 0.0 };
            }
            let aa = HAND_AA.map(f32r);
            p[3..6].copy_from_slice(&mano::axis_angle(rotation_matrix(aa)));
            // Through 24 PCA coefficients only the dofs (7 i) % 45, i < 24, survive.
            let kept = |k: usize| s.fullpose || (0..24).any(|i| (i * 7) % 45 == k);
            for k in 0..45 {
                p[6 + k] = if kept(k) { f32r(hp[k]) } else { 0.0 };
            }
            p
        };
        let close = |a: &Pose51, b: &Pose51, what: &str| {
            for k in 0..51 {
                assert!(
                    (a[k] - b[k]).abs() < 1e-6,
                    "{what}[{k}]: {} vs {}",
                    a[k],
                    b[k]
                );
            }
        };
        close(&sample.gt, &expect(g), "gt");
        // The start: the first 30-fps frame with a keypoint within 15 cm of the object.
        let kp = |p: &Pose51| -> f64 {
            let t = Tensor::from_slice(p);
            let out = layer.forward_pose(&t).unwrap();
            let k: Vec<f64> = Vec::try_from(out.keypoints.flatten(0, -1)).unwrap();
            k.chunks(3)
                .flat_map(|q| {
                    o.mesh
                        .vertices
                        .iter()
                        .map(move |v| (0..3).map(|i| (q[i] - v[i]).powi(2)).sum::<f64>())
                })
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        };
        let start_f = (0..=g)
            .step_by(4)
            .find(|&f| kp(&expect(f)) <= 0.15)
            .unwrap();
        assert!(start_f > 0, "the fixture starts outside the radius");
        close(&sample.start, &expect(start_f), "start");
        assert_eq!(sample.approach.len(), (g - start_f) / 4 + 1);
        for (i, a) in sample.approach.iter().enumerate() {
            close(a, &expect(start_f + 4 * i), "approach");
        }
        assert!(sample.kind.is_none(), "recorded grasp");
    }

    // Variable approach lengths survive the file.
    let out = dir.path().join("grab.h5");
    bench.save(&out).unwrap();
    let back = Benchmark::load(&out).unwrap();
    assert_eq!(back, bench);

    // A frame rate that is not a multiple of 30 fps is refused, naming the sequence.
    let dir2 = tempfile::tempdir().unwrap();
    let odd = [Seq {
        object: "mug",
        subject: "s1",
        frames: 50,
        lift: 30,
        fullpose: true,
        framerate: 100.0,
    }];
    write_grab(dir2.path(), &odd, &model, &py);
    let raw2 = dir2.path().join("raw.h5");
    assert!(
        run_py(
            &py,
            &["read".as_ref(), dir2.path().as_os_str(), raw2.as_os_str()]
        )
        .0
    );
    let e = grab::prepare(&raw2, dir2.path(), &model, &cfg, |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("mug@s1_mug_pass_1") && e.contains("frame rate 100"),
        "{e}"
    );

    // An npz without the hand is an error naming the file and the entry.
    std::fs::write(dir2.path().join("s1/broken.npz"), b"not a zip").unwrap();
    let (ok, text) = run_py(
        &py,
        &["read".as_ref(), dir2.path().as_os_str(), raw2.as_os_str()],
    );
    assert!(!ok && text.contains("s1/broken.npz"), "{text}");
    // A file that is not the reader's output.
    let e = grab::prepare(&out, dir.path(), &model, &cfg, |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("tpgp-grab-raw"), "{e}");
}

/// Quaternion (w, x, y, z) of an axis-angle.
fn quat_of(aa: [f64; 3]) -> [f64; 4] {
    let th = (aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2]).sqrt();
    let s = (th / 2.0).sin() / th;
    [(th / 2.0).cos(), aa[0] * s, aa[1] * s, aa[2] * s]
}

#[test]
fn contactpose_fits_map_into_the_object_frame_with_pca_mean_and_htm() {
    let dir = tempfile::tempdir().unwrap();
    let model = pca_hand();
    let data = dir.path().join("contactpose_data");
    let objects = dir.path().join("object_models");
    std::fs::create_dir_all(&objects).unwrap();
    // The mug in millimetres (scaled on reading), the banana in metres.
    let mut mug_mm = object_mesh();
    for v in &mut mug_mm.vertices {
        for x in v.iter_mut() {
            *x *= 1000.0;
        }
    }
    mesh::write::ply(&mug_mm, &objects.join("mug.ply")).unwrap();
    mesh::write::ply(&object_mesh(), &objects.join("banana.ply")).unwrap();
    // mTc: rotation 0.7 rad about a tilted axis, a translation; given as a quaternion in
    // one file and as a 4x4 matrix in another.
    let m_aa = [0.3, -0.5, 0.4];
    let m_t = [0.05, -0.12, 0.3];
    let pose: Vec<f64> = (0..18).map(|i| 0.05 * (i as f64 - 6.0)).collect();
    let hand = |mtc: serde_json::Value, betas: f64| json!({"valid": true, "pose": pose, "betas": [betas, 0, 0, 0, 0, 0, 0, 0, 0, 0], "mTc": mtc});
    let quat = json!({"translation": m_t, "rotation": quat_of(m_aa)});
    let r = rotation_matrix(m_aa);
    let matrix = json!([
        [r[0][0], r[0][1], r[0][2], m_t[0]],
        [r[1][0], r[1][1], r[1][2], m_t[1]],
        [r[2][0], r[2][1], r[2][2], m_t[2]],
        [0, 0, 0, 1]
    ]);
    let write = |session: &str, object: &str, fits: serde_json::Value| {
        let d = data.join(session).join(object);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("mano_fits_15.json"), fits.to_string()).unwrap();
    };
    write("full1_use", "mug", json!([null, hand(quat.clone(), 0.0)]));
    write("full2_use", "mug", json!([null, hand(matrix, 0.0)]));
    write(
        "full3_handoff",
        "mug",
        json!([null, hand(quat.clone(), 0.8)]),
    );
    write("full4_use", "mug", json!([null, {"valid": false}]));
    write("full1_use", "banana", json!([null, hand(quat, 0.0)]));

    let cfg = config();
    let syn = Synthesiser::new(&model, &cfg, None).unwrap();
    let (recorded, report) = contactpose::prepare(&data, &objects, &model, &cfg).unwrap();
    let bench = assemble_recorded(&syn, &cfg, recorded).unwrap();
    println!("{report:?}");
    assert_eq!(report.grasps, 5);
    assert_eq!(report.samples, 3);
    assert_eq!(report.invalid_right_hands, 1);
    assert_eq!(report.corpus_poses, 1, "banana is a train object");
    assert_eq!(report.scaled_from_mm.len(), 1);
    let mug = bench.objects.iter().position(|o| o.name == "mug").unwrap();
    assert_eq!(bench.objects[mug].split, Split::Test);
    let lo = bench.objects[mug].mesh.bounds().unwrap().0;
    assert!(lo[2].abs() < 1e-12, "on the table");
    let off = bench.objects[mug].offset;
    assert!(
        (off[2] - 0.05).abs() < 1e-9,
        "{off:?}: the metre-scaled box's half height"
    );

    // Independent truth: MANO with θp = PCA + mean and the fitted β, then x ↦ hTm x.
    let layer = mano::HandLayer::new(&model, Device::Cpu, Kind::Double, true).unwrap();
    let comps = model.hands_components.as_ref().unwrap();
    let hp: [f64; 45] = std::array::from_fn(|d| {
        model.hands_mean[d]
            + (0..15)
                .map(|i| pose[3 + i] * comps[i * 45 + d])
                .sum::<f64>()
    });
    let verts =
        |transl: &[f64], go: &[f64], hp: &[f64], betas: Option<f64>| -> (Vec<f64>, Vec<f64>) {
            let b = betas.map(|b| {
                Tensor::from_slice(&[b, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unsqueeze(0)
            });
            let out = layer
                .forward(&mano::HandParams {
                    transl: &Tensor::from_slice(transl).unsqueeze(0),
                    global_orient: &Tensor::from_slice(go).unsqueeze(0),
                    hand_pose: &Tensor::from_slice(hp).unsqueeze(0),
                    betas: b.as_ref(),
                })
                .unwrap();
            (
                Vec::try_from(out.vertices.flatten(0, -1)).unwrap(),
                Vec::try_from(out.joints.flatten(0, -1)).unwrap(),
            )
        };
    let h_t_m = |x: &[f64]| -> [f64; 3] {
        // hTm = inv(mTc): x_h = Rᵀ (x_m − t).
        let d = [0, 1, 2].map(|k| x[k] - m_t[k]);
        std::array::from_fn(|i| (0..3).map(|k| r[k][i] * d[k]).sum::<f64>() + off[i])
    };
    let samples: Vec<_> = bench.samples.iter().filter(|s| s.object == mug).collect();
    assert_eq!(samples.len(), 3);
    for (si, betas) in [(0, 0.0), (1, 0.0), (2, 0.8)] {
        let s = samples[si];
        let (truth_v, truth_j) = verts(&[0.0; 3], &pose[..3], &hp, Some(betas));
        let (ours_v, ours_j) = verts(&s.gt[..3], &s.gt[3..6], &s.gt[6..], None);
        let root = h_t_m(&truth_j[..3]);
        for k in 0..3 {
            assert!(
                (ours_j[k] - root[k]).abs() < 1e-9,
                "sample {si}: root {:?} vs {root:?}",
                &ours_j[..3]
            );
        }
        if betas == 0.0 {
            for (a, b) in ours_v.chunks(3).zip(truth_v.chunks(3)) {
                let b = h_t_m(b);
                for k in 0..3 {
                    assert!((a[k] - b[k]).abs() < 1e-9, "sample {si}: {a:?} vs {b:?}");
                }
            }
        }
    }

    // Malformed fits are errors naming the file.
    write(
        "full5_use",
        "mug",
        json!([null, {"valid": true, "pose": [0.0, 1.0], "betas": [], "mTc": {}}]),
    );
    let e = contactpose::prepare(&data, &objects, &model, &cfg)
        .unwrap_err()
        .to_string();
    assert!(e.contains("full5_use") && e.contains("pose"), "{e}");
    std::fs::write(data.join("full5_use/mug/mano_fits_15.json"), "{not json").unwrap();
    let e = contactpose::prepare(&data, &objects, &model, &cfg)
        .unwrap_err()
        .to_string();
    assert!(e.contains("full5_use") && e.contains("not JSON"), "{e}");
    // A shape far outside MANO's space is refused, naming the file and the field.
    write(
        "full5_use",
        "mug",
        json!([
            null,
            hand(
                json!({"translation": [0, 0, 0.5], "rotation": [1, 0, 0, 0]}),
                40.0
            )
        ]),
    );
    let e = contactpose::prepare(&data, &objects, &model, &cfg)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("full5_use") && e.contains("right hand: betas[0] is 40"),
        "{e}"
    );
    // The open hand has no PCA basis: refused with the reason.
    let e = contactpose::prepare(&data, &objects, open_hand(), &cfg)
        .unwrap_err()
        .to_string();
    assert!(e.contains("hands_components"), "{e}");
}
