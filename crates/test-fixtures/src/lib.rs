//! A small planning problem for the planner crates' tests and benchmarks:
//! a ball on the table, the open hand starting low on one side and ending palm down just
//! above it, so the straight line sweeps the fingers through the ball. Built from the
//! embedded defaults only; it panics if they are broken, which their own tests catch.

use mano::{HandLayer, HandModel, open_hand};
use sdf::ExactSdf;
use sdf::grid::GridData;
use tch::{Device, Kind};

/// A planning problem with its object.
pub struct Case {
    pub layer: HandLayer,
    pub grid: GridData,
    pub ball: mesh::TriMesh,
    pub start: Vec<f64>,
    pub target: Vec<f64>,
}

/// A ball on the table; the hand starts low on one side and ends, palm down, just above
/// it: the straight line sweeps the fingers through the ball.
pub fn case() -> Case {
    let h = open_hand();
    let ball = sdf::objects::default_set(0).remove(3).mesh;
    let exact = ExactSdf::new(&ball, "ball").expect("embedded defaults");
    let grid = GridData::sample(&exact, 0.003, 0.15, None).expect("embedded defaults");
    let j = h.rest_joints();
    let (c, n) = HandModel::palm_of(&j);
    let a0 = [0, 1, 2].map(|k| j[4][k] - j[0][k]);
    let d = (0..3).map(|k| a0[k] * n[k]).sum::<f64>();
    let a = mesh::vec3::normalize([0, 1, 2].map(|k| a0[k] - d * n[k]));
    let b = mesh::vec3::cross(a, n);
    // World: fingers +x, palm facing −z (down), a × n → +y.
    let (wa, wn, wb) = ([1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]);
    let mut rot = [[0.0; 3]; 3];
    for r in 0..3 {
        for col in 0..3 {
            rot[r][col] = wa[r] * a[col] + wn[r] * n[col] + wb[r] * b[col];
        }
    }
    let orient = mano::axis_angle(rot);
    let place = |p: [f64; 3]| {
        let rc = [0, 1, 2].map(|i| (0..3).map(|k| rot[i][k] * (c[k] - j[0][k])).sum::<f64>());
        [0, 1, 2].map(|k| p[k] - j[0][k] - rc[k])
    };
    let (lo, hi) = ball.bounds().expect("embedded defaults");
    let top = hi[2];
    let cx = 0.5 * (lo[0] + hi[0]);
    // Palm centre 2.5 cm above the ball's top, 4 cm behind its centre (fingers over it).
    let tgt = place([cx - 0.04, 0.0, top + 0.025]);
    let st = place([cx - 0.16, 0.0, 0.0]);
    let mut target = vec![0.0; 51];
    let mut start = vec![0.0; 51];
    target[..3].copy_from_slice(&tgt);
    start[..3].copy_from_slice(&st);
    target[3..6].copy_from_slice(&orient);
    start[3..6].copy_from_slice(&orient);
    Case {
        layer: HandLayer::new(h, Device::Cpu, Kind::Float, true).expect("embedded defaults"),
        grid,
        ball,
        start,
        target,
    }
}
