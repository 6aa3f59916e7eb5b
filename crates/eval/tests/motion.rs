//! A hand trajectory as glTF: written by `eval::motion`, read back through the `gltf`
//! crate, every keyframe equals the hand layer's vertices; the red frames are those whose
//! hand overlaps the object; the Khronos validator accepts the file.

use judge::{Judge, ObjectContext};
use tch::{Kind, Tensor};

fn pose(transl: [f64; 3], curl: f64) -> Vec<f64> {
    let mut p = vec![0.0; 51];
    p[..3].copy_from_slice(&transl);
    p[3] = 0.4;
    for k in 0..45 {
        // Flex about each joint's first axis, more towards the fingertips.
        if k % 3 == 2 {
            p[6 + k] = curl * (1.0 + (k / 9) as f64 * 0.1);
        }
    }
    p
}

#[test]
fn a_hand_motion_reads_back_as_the_hand_layer_posed_it() {
    let model = mano::open_hand();
    let cfg = tpgp_config::Config::default();
    let judge = Judge::new(model, &cfg).unwrap();
    let ball = mesh::primitives::icosphere([0.0, 0.0, 0.05], 0.04, 3);
    let ctx = ObjectContext::new(&ball, "ball", &cfg).unwrap();
    let s = Tensor::from_slice(&pose([0.45, 0.1, 0.2], 0.0)).view([1, 51]);
    let t = Tensor::from_slice(&pose([0.0, 0.0, 0.05], 0.6)).view([1, 51]);
    let traj = tpgp_opt::mapping::linear(&s, &t, 20).to_kind(Kind::Double);
    let posed = judge.pose(&traj).unwrap().remove(0);
    let plan = eval::motion::motion(model, &ctx, &posed.vertices, "plan").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plan.glb");
    eval::motion::write(&path, model, &ball, vec![plan], cfg.data.fps).unwrap();
    let shown = motion_gltf::read::read(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(shown.len(), 1);
    let s = &shown[0];
    assert_eq!(s.frames.len(), 21);
    assert!((s.times[20] - 20.0 / cfg.data.fps).abs() < 1e-6);
    let nv = model.num_vertices();
    let mut worst = 0f64;
    for (k, (f, v)) in s.frames.iter().zip(&posed.vertices).enumerate() {
        let closed = metrics::closed_hand(model, v);
        assert_eq!(f.len(), closed.vertices.len(), "frame {k}");
        assert!(
            f.len() >= nv,
            "the hand's vertices (a wrist cap may add its centre)"
        );
        for (a, b) in f.iter().zip(&closed.vertices) {
            for c in 0..3 {
                worst = worst.max((a[c] - b[c]).abs());
            }
        }
    }
    assert!(worst < 1e-5, "largest vertex error {worst} m");
    let volumes = judge.volumes(&ctx, &posed).unwrap();
    let want: Vec<bool> = volumes.per_frame_cm3.iter().map(|&v| v > 0.0).collect();
    assert_eq!(s.marked, want);
    assert!(
        !s.marked[0] && s.marked[20],
        "the start is clear, the end inside the ball"
    );

    // The Khronos validator on this hand's file (skipped without node + gltf-validator).
    test_fixtures::node::assert_valid_gltf(&path);
}
