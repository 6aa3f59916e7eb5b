//! The hand pass written out on the CPU (`mano::fused`) against libtorch's layer in f64
//! (itself checked against smplx), against finite differences, and through the
//! two-step backward the planner uses.

use mano::fused::FusedHand;
use mano::{DiffHand, HandLayer, open_hand};
use tch::{Device, Kind, Tensor};

/// `n` poses (`n × 51`) of a fixed draw: translations of a few centimetres, wrist
/// rotations up to about 2 rad, finger axis-angles up to about 0.8 rad — and one
/// finger joint exactly at zero, where the axis is defined only by Rodrigues' 1e-8.
fn poses(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut out = Vec::with_capacity(n * 51);
    for _ in 0..n {
        for k in 0..51 {
            let scale = match k {
                0..3 => 0.05,
                3..6 => 2.0,
                _ => 0.8,
            };
            out.push(next() * scale);
        }
        let z = out.len() - 51 + 6 + 3 * 4;
        out[z..z + 3].fill(0.0);
    }
    out
}

fn tensor(x: &[f64], shape: &[i64]) -> Tensor {
    Tensor::from_slice(x).view(shape)
}

fn values(t: &Tensor) -> Vec<f64> {
    Vec::try_from(t.to_kind(Kind::Double).contiguous().view([-1])).expect("f64 values")
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn fused(flat: bool) -> FusedHand {
    FusedHand::new(open_hand(), flat)
        .expect("a valid model")
        .expect("the open hand has no pose blend shapes")
}

#[test]
fn forward_equals_libtorchs_layer_flat_and_with_the_mean() {
    for flat in [true, false] {
        let f = fused(flat);
        let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, flat).expect("layer");
        let p = poses(7, 3);
        let (v, j) = f.forward::<f64>(&p);
        let out = layer.forward_pose(&tensor(&p, &[7, 51])).expect("forward");
        let dv = max_diff(&v, &values(&out.vertices));
        let dj = max_diff(&j, &values(&out.joints));
        assert!(
            dv < 1e-12 && dj < 1e-12,
            "flat {flat}: vertices {dv:e} m, joints {dj:e} m"
        );
        // Not a trivial agreement: the poses move the vertices by centimetres.
        let rest = layer.forward_pose(&Tensor::zeros([1, 51], (Kind::Double, Device::Cpu)));
        let moved = max_diff(&v[..v.len() / 7], &values(&rest.expect("rest").vertices));
        assert!(moved > 0.02, "the first pose moves the hand by {moved} m");
    }
}

#[test]
fn backward_equals_libtorchs_autograd() {
    for flat in [true, false] {
        let f = fused(flat);
        let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, flat).expect("layer");
        let n = 5;
        let p = poses(n, 11);
        let nv = f.num_vertices();
        // Arbitrary output gradients.
        let gv: Vec<f64> = (0..n * nv * 3)
            .map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.4)
            .collect();
        let gj: Vec<f64> = (0..n * 48)
            .map(|i| ((i * 31) % 11) as f64 / 11.0 - 0.5)
            .collect();
        let leaf = tensor(&p, &[n as i64, 51]).set_requires_grad(true);
        let out = layer.forward_pose(&leaf).expect("forward");
        let loss = (&out.vertices * tensor(&gv, &[n as i64, nv as i64, 3])).sum(Kind::Double)
            + (&out.joints * tensor(&gj, &[n as i64, 16, 3])).sum(Kind::Double);
        loss.backward();
        let want = values(&leaf.grad());
        let got = f.backward(&p, &gv, &gj);
        let scale = want.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let d = max_diff(&got, &want);
        assert!(
            d < 1e-10 * scale.max(1.0),
            "flat {flat}: gradients differ by {d:e} (scale {scale})"
        );
    }
}

#[test]
fn backward_matches_finite_differences() {
    let f = fused(true);
    let p = poses(1, 29);
    let nv = f.num_vertices();
    let gv: Vec<f64> = (0..nv * 3)
        .map(|i| ((i * 104729) % 17) as f64 / 17.0 - 0.5)
        .collect();
    let gj: Vec<f64> = (0..48).map(|i| (i as f64 * 0.37).sin()).collect();
    let loss = |q: &[f64]| {
        let (v, j) = f.forward::<f64>(q);
        v.iter().zip(&gv).map(|(a, b)| a * b).sum::<f64>()
            + j.iter().zip(&gj).map(|(a, b)| a * b).sum::<f64>()
    };
    let g = f.backward(&p, &gv, &gj);
    let h = 1e-6;
    for k in 0..51 {
        let (mut up, mut down) = (p.clone(), p.clone());
        up[k] += h;
        down[k] -= h;
        let fd = (loss(&up) - loss(&down)) / (2.0 * h);
        assert!(
            (fd - g[k]).abs() < 1e-6 * (1.0 + fd.abs()),
            "pose value {k}: analytic {} vs finite difference {fd}",
            g[k]
        );
    }
}

#[test]
fn many_poses_in_parallel_equal_each_pose_alone_bit_for_bit() {
    let f = fused(true);
    // 128 poses × 1300 vertices is past the parallel threshold.
    let n = 128;
    let p = poses(n, 5);
    let nv = f.num_vertices();
    let (v, j) = f.forward::<f64>(&p);
    let gv: Vec<f64> = v.iter().map(|x| x.sin()).collect();
    let gj: Vec<f64> = j.iter().map(|x| x.cos()).collect();
    let g = f.backward(&p, &gv, &gj);
    for i in [0, 63, 127] {
        let one = &p[i * 51..(i + 1) * 51];
        let (v1, j1) = f.forward::<f64>(one);
        assert_eq!(v1, v[i * nv * 3..(i + 1) * nv * 3]);
        assert_eq!(j1, j[i * 48..(i + 1) * 48]);
        let g1 = f.backward(
            one,
            &gv[i * nv * 3..(i + 1) * nv * 3],
            &gj[i * 48..(i + 1) * 48],
        );
        assert_eq!(g1, g[i * 51..(i + 1) * 51]);
    }
}

#[test]
fn the_deferred_backward_reaches_what_made_the_pose() {
    // pose = x·W with x a leaf; a nonlinear loss of the vertices and joints. The two-step
    // backward must give x the gradient one libtorch pass gives it.
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, true).expect("layer");
    let fused = layer
        .fused()
        .expect("a CPU layer of the open hand has the pass");
    let x0 = tensor(&poses(3, 17)[..3 * 51], &[3, 51]);
    let w = Tensor::eye(51, (Kind::Double, Device::Cpu)) * 0.9 + 0.01;
    let loss_of =
        |v: &Tensor, j: &Tensor| v.square().sum(Kind::Double) + (j * 20.0).sin().sum(Kind::Double);

    let x = x0.copy().set_requires_grad(true);
    let posed = layer.pose(&x.matmul(&w)).expect("pose");
    loss_of(&posed.vertices, &posed.joints).backward();
    let want = values(&x.grad());

    let x = x0.copy().set_requires_grad(true);
    let (v, j, deferred) = fused.pose(&x.matmul(&w), Kind::Double).expect("fused pose");
    assert!(v.requires_grad() && j.requires_grad());
    assert_eq!(v.size(), [3, fused.num_vertices() as i64, 3]);
    loss_of(&v, &j).backward();
    assert!(
        !x.grad().defined(),
        "nothing reaches x before the deferred step"
    );
    deferred.backward(fused).expect("deferred backward");
    let got = values(&x.grad());
    let d = max_diff(&got, &want);
    assert!(d < 1e-9, "x's gradients differ by {d:e}");
    assert!(
        want.iter().any(|g| g.abs() > 1e-3),
        "a loss with real gradients"
    );
}

#[test]
fn a_model_with_pose_blend_shapes_keeps_libtorchs_pass() {
    let mut m = open_hand().clone();
    m.posedirs = Some(vec![1e-4; m.num_vertices() * 3 * 135]);
    assert!(FusedHand::new(&m, true).expect("valid").is_none());
    let layer = HandLayer::new(&m, Device::Cpu, Kind::Float, true).expect("layer");
    assert!(layer.fused().is_none());
    let f = fused(true);
    let bad = Tensor::zeros([2, 50], (Kind::Float, Device::Cpu));
    let err = f
        .pose(&bad, Kind::Float)
        .err()
        .expect("a wrong shape is an error");
    assert!(err.to_string().contains("51"), "{err}");
}

#[test]
fn single_precision_outputs_are_the_double_ones_rounded() {
    let f = fused(true);
    let p = poses(3, 23);
    let (v64, j64) = f.forward::<f64>(&p);
    let (vertices, joints, _) = f.pose(&tensor(&p, &[3, 51]), Kind::Float).expect("pose");
    assert_eq!(vertices.kind(), Kind::Float);
    let v32: Vec<f32> = Vec::try_from(vertices.view([-1])).expect("f32");
    let j32: Vec<f32> = Vec::try_from(joints.view([-1])).expect("f32");
    assert_eq!(v32, v64.iter().map(|&x| x as f32).collect::<Vec<_>>());
    assert_eq!(j32, j64.iter().map(|&x| x as f32).collect::<Vec<_>>());
    // The backward reads f32 gradients: the same as f64 ones of equal value.
    let gv: Vec<f32> = v32.iter().map(|x| x.sin()).collect();
    let gj: Vec<f32> = j32.iter().map(|x| x.cos()).collect();
    let up = |x: &[f32]| x.iter().map(|&y| f64::from(y)).collect::<Vec<f64>>();
    assert_eq!(f.backward(&p, &gv, &gj), f.backward(&p, &up(&gv), &up(&gj)));
}

/// f(p) = sin(3x) + y·z + 0.5·x², row 1's values shifted by 1 (two rows, two "grids").
struct Analytic;

impl Analytic {
    fn at(p: &[f64], row: usize) -> (f64, [f64; 3]) {
        let (x, y, z) = (p[0], p[1], p[2]);
        let v = (3.0 * x).sin() + y * z + 0.5 * x * x + row as f64;
        (v, [3.0 * (3.0 * x).cos() + x, z, y])
    }
}

impl mano::fused::PointField for Analytic {
    fn eval_f32(&self, pts: &[f32], n: usize) -> Result<mano::fused::FieldValues<f32>, String> {
        let up: Vec<f64> = pts.iter().map(|&x| f64::from(x)).collect();
        let (v, g) = self.eval_f64(&up, n)?.ok_or("no f64 path")?;
        let down = |x: Vec<f64>| x.into_iter().map(|y| y as f32).collect();
        Ok(Some((down(v), down(g))))
    }
    fn eval_f64(&self, pts: &[f64], n: usize) -> Result<mano::fused::FieldValues<f64>, String> {
        let (mut v, mut g) = (Vec::new(), Vec::new());
        for (i, p) in pts.chunks_exact(3).enumerate() {
            let (a, b) = Analytic::at(p, i / n);
            v.push(a);
            g.extend_from_slice(&b);
        }
        Ok(Some((v, g)))
    }
}

#[test]
fn a_field_evaluated_inside_the_pass_backpropagates_as_libtorch_does() {
    // Two rows of 3 frames each; the loss uses the field's values, the vertices and the
    // joints, so all three leaves carry gradient back.
    let layer = HandLayer::new(open_hand(), Device::Cpu, Kind::Double, true).expect("layer");
    let fused = layer.fused().expect("the pass");
    let x0 = tensor(&poses(6, 37), &[2, 3, 51]);
    let loss_of = |d: &Tensor, v: &Tensor, j: &Tensor| {
        (d.square() * 0.3).sum(Kind::Double)
            + v.select(1, 2).square().sum(Kind::Double)
            + j.sin().sum(Kind::Double)
    };

    let x = x0.copy().set_requires_grad(true);
    let posed = layer.pose(&(&x * 1.1)).expect("pose");
    let v = &posed.vertices;
    let (px, py, pz) = (v.select(-1, 0), v.select(-1, 1), v.select(-1, 2));
    let row = Tensor::from_slice(&[0.0, 1.0]).view([2, 1, 1]);
    let d = (&px * 3.0).sin() + &py * &pz + px.square() * 0.5 + row;
    loss_of(&d, v, &posed.joints).backward();
    let want = values(&x.grad());

    let x = x0.copy().set_requires_grad(true);
    let (p, deferred) = fused
        .pose_in(&(&x * 1.1), Kind::Double, &Analytic)
        .expect("pass")
        .expect("the field evaluates here");
    assert_eq!(p.values.size(), [2, 3, fused.num_vertices() as i64]);
    let dv = max_diff(&values(&p.values), &values(&d));
    assert!(dv < 1e-12, "field values differ by {dv:e}");
    loss_of(&p.values, &p.vertices, &p.joints).backward();
    deferred.backward(fused).expect("deferred");
    let got = values(&x.grad());
    let diff = max_diff(&got, &want);
    let scale = want.iter().fold(0.0f64, |m, g| m.max(g.abs()));
    assert!(
        scale > 1e-3 && diff < 1e-9 * scale,
        "differ by {diff:e} (scale {scale})"
    );
}
