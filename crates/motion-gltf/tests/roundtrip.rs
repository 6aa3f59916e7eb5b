//! Motions written as `.glb` and read back through the `gltf` crate's parser: every
//! keyframe's vertices, the marks, the timing, the placement and the refusals.

use motion_gltf::{Motion, Scene, read::read, to_glb};

/// A sphere "hand" that moves on a curve, turns and shrinks: every vertex's path is a
/// closed-form function of the frame, so the file's frames have an independent truth.
fn moving_sphere(frames: usize) -> (mesh::TriMesh, Vec<Vec<[f64; 3]>>) {
    let s = mesh::primitives::icosphere([0.0; 3], 0.02, 2);
    let path = (0..frames)
        .map(|k| {
            let t = k as f64 / (frames - 1) as f64;
            let (c, sn) = ((1.5 * t).cos(), (1.5 * t).sin());
            let scale = 1.0 - 0.3 * t;
            s.vertices
                .iter()
                .map(|v| {
                    let [x, y, z] = *v;
                    [
                        0.2 * (1.0 - t) + scale * (c * x - sn * y),
                        0.05 * (3.0 * t).sin() + scale * (sn * x + c * y),
                        0.1 + scale * z,
                    ]
                })
                .collect()
        })
        .collect();
    (s, path)
}

#[test]
fn every_keyframe_reads_back_to_float_precision() {
    let object = mesh::primitives::cuboid([-0.03, -0.03, 0.0], [0.03, 0.03, 0.12]);
    let (hand, plan) = moving_sphere(40);
    let line: Vec<Vec<[f64; 3]>> = plan.iter().rev().cloned().collect();
    let marks: Vec<bool> = (0..40).map(|k| k % 7 == 3 || k > 35).collect();
    let scene = Scene {
        object: &object,
        hand_faces: &hand.faces,
        motions: vec![
            Motion {
                name: "straight line".into(),
                frames: line.clone(),
                marked: vec![false; 40],
            },
            Motion {
                name: "plan".into(),
                frames: plan.clone(),
                marked: marks.clone(),
            },
        ],
        fps: 30.0,
    };
    let bytes = to_glb(&scene).unwrap();
    assert_eq!(&bytes[..4], b"glTF");
    let header_len = u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize;
    assert_eq!(header_len, bytes.len(), "the GLB header's length");
    let shown = read(&bytes).unwrap();
    assert_eq!(shown.len(), 2);
    let mut worst = 0f64;
    for (s, truth) in shown.iter().zip([&line, &plan]) {
        assert_eq!(s.frames.len(), 40);
        for (k, t) in s.times.iter().enumerate() {
            assert!((t - k as f64 / 30.0).abs() < 1e-6, "time of frame {k}: {t}");
        }
        for (f, g) in s.frames.iter().zip(truth.iter()) {
            for (a, b) in f.iter().zip(g) {
                for c in 0..3 {
                    worst = worst.max((a[c] - b[c]).abs());
                }
            }
        }
    }
    assert!(worst < 1e-6, "largest vertex error {worst} m");
    assert_eq!(shown[0].marked, vec![false; 40]);
    assert_eq!(shown[1].marked, marks);
    assert_eq!(shown[0].name, "straight line");
    // Side by side, centred, one scene width + 5 cm apart.
    let width = 0.2 + 0.02 + 0.03;
    assert!((shown[1].offset - shown[0].offset - (width + 0.05)).abs() < 1e-5);
    assert!((shown[0].offset + shown[1].offset).abs() < 1e-6);
    // y-up: the object's top (z = 0.12 m here) is at glTF y = 0.12, its y-extent on −z.
    let top = shown[0]
        .object_world
        .iter()
        .map(|p| p[1])
        .fold(f64::MIN, f64::max);
    let zmin = shown[0]
        .object_world
        .iter()
        .map(|p| p[2])
        .fold(f64::MAX, f64::min);
    assert!(
        (top - 0.12).abs() < 1e-6 && (zmin + 0.03).abs() < 1e-6,
        "{top} {zmin}"
    );
}

#[test]
fn between_keyframes_the_hand_moves_linearly() {
    // Linear weight interpolation: halfway between frames k and k+1 every vertex is at
    // the mean of the two, which is what the weights' keyframes encode (one-hot rows).
    let object = mesh::primitives::cuboid([-0.03, -0.03, 0.0], [0.03, 0.03, 0.12]);
    let (hand, plan) = moving_sphere(5);
    let scene = Scene {
        object: &object,
        hand_faces: &hand.faces,
        motions: vec![Motion {
            name: "plan".into(),
            frames: plan,
            marked: vec![false; 5],
        }],
        fps: 30.0,
    };
    let bytes = to_glb(&scene).unwrap();
    let doc = gltf::Gltf::from_slice(&bytes).unwrap();
    let anim = doc.animations().next().unwrap();
    let blob = doc.blob.as_deref();
    let channel = |p: gltf::animation::Property| {
        anim.channels()
            .find(|c| c.target().property() == p)
            .unwrap()
    };
    let ch = channel(gltf::animation::Property::MorphTargetWeights);
    assert_eq!(
        ch.sampler().interpolation(),
        gltf::animation::Interpolation::Linear
    );
    let w: Vec<f32> = match ch.reader(|_| blob).read_outputs().unwrap() {
        gltf::animation::util::ReadOutputs::MorphTargetWeights(w) => w.into_f32().collect(),
        _ => unreachable!(),
    };
    // 5 keyframes × 4 targets: frame 0 all zero, frame k one-hot at k − 1.
    let want: Vec<f32> = (0..5)
        .flat_map(|k| (0..4).map(move |i| if k > 0 && i == k - 1 { 1.0 } else { 0.0 }))
        .collect();
    assert_eq!(w, want);
    assert_eq!(
        channel(gltf::animation::Property::Scale)
            .sampler()
            .interpolation(),
        gltf::animation::Interpolation::Step
    );
}

#[test]
fn bad_motions_are_refused_with_the_reason() {
    let object = mesh::primitives::cuboid([-0.03, -0.03, 0.0], [0.03, 0.03, 0.12]);
    let (hand, plan) = moving_sphere(4);
    let make = |frames: Vec<Vec<[f64; 3]>>, marked: Vec<bool>, fps: f64| {
        let scene = Scene {
            object: &object,
            hand_faces: &hand.faces,
            motions: vec![Motion {
                name: "plan".into(),
                frames,
                marked,
            }],
            fps,
        };
        to_glb(&scene).map(|_| ()).unwrap_err().to_string()
    };
    let mut nan = plan.clone();
    nan[2][5][1] = f64::NAN;
    assert!(make(nan, vec![false; 4], 30.0).contains("frame 2: a vertex is not finite"));
    assert!(make(plan[..1].to_vec(), vec![false], 30.0).contains("at least 2"));
    assert!(make(plan.clone(), vec![false; 3], 30.0).contains("3 marks for 4 frames"));
    assert!(make(plan.clone(), vec![false; 4], 0.0).contains("frame rate"));
    let mut short = plan.clone();
    short[1].pop();
    assert!(make(short, vec![false; 4], 30.0).contains("frame 1 has"));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.glb");
    let scene = Scene {
        object: &object,
        hand_faces: &hand.faces,
        motions: Vec::new(),
        fps: 30.0,
    };
    let e = motion_gltf::write(&path, &scene).unwrap_err().to_string();
    assert!(e.contains("m.glb") && e.contains("no motion"), "{e}");
    assert!(!path.exists());
    assert!(read(b"glTF not really").is_err());
}

/// The Khronos glTF validator's report on a written file (node and the npm package
/// `gltf-validator`, which `cargo xtask test` installs; skipped without them).
#[test]
fn the_khronos_validator_finds_no_errors() {
    let object = mesh::primitives::cuboid([-0.03, -0.03, 0.0], [0.03, 0.03, 0.12]);
    let (hand, plan) = moving_sphere(40);
    let scene = Scene {
        object: &object,
        hand_faces: &hand.faces,
        motions: vec![
            Motion {
                name: "straight line".into(),
                frames: plan.iter().rev().cloned().collect(),
                marked: vec![false; 40],
            },
            Motion {
                name: "plan".into(),
                frames: plan,
                marked: (0..40).map(|k| k % 3 == 0).collect(),
            },
        ],
        fps: 30.0,
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("motion.glb");
    motion_gltf::write(&path, &scene).unwrap();
    test_fixtures::node::assert_valid_gltf(&path);
}
