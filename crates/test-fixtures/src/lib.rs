//! A small planning problem for the planner crates' tests and benchmarks:
//! a ball on the table, the open hand starting low on one side and ending palm down just
//! above it, so the straight line sweeps the fingers through the ball. Built from the
//! embedded defaults only; it panics if they are broken, which their own tests catch.
//! [`node`]: the Node.js cross-checks' skip-or-require rule and the glTF validator.
//! [`grab`]: a raw GRAB file as h5py writes it.

pub mod grab;
pub mod node;

use mano::{HandLayer, HandModel, open_hand};
use sdf::grid::GridData;
use sdf::{ExactSdf, GridSdf};
use tch::{Device, Kind, Tensor};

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

impl Case {
    /// The ball's bounding-box centre.
    pub fn ball_centre(&self) -> [f64; 3] {
        let (lo, hi) = self.ball.bounds().expect("embedded defaults");
        [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]))
    }

    /// The smallest signed distance of the hand's vertices in pose `p` to the ball.
    pub fn closest(&self, p: &[f64; 51]) -> f64 {
        let t = Tensor::from_slice(p).view([1, 51]).to_kind(Kind::Float);
        let v = self
            .layer
            .forward_pose(&t)
            .expect("embedded defaults")
            .vertices;
        let v: Vec<f32> = Vec::try_from(v.view([-1])).expect("embedded defaults");
        v.chunks(3)
            .map(|x| self.grid.value_at([x[0], x[1], x[2]].map(f64::from)))
            .fold(f64::INFINITY, f64::min)
    }

    /// The target lowered in 0.5 mm steps until its closest vertex is within 1 mm of the
    /// ball: a palm-down pose touching its top.
    pub fn touching(&self) -> [f64; 51] {
        let mut p: [f64; 51] = std::array::from_fn(|k| self.target[k]);
        while self.closest(&p) > 0.001 {
            p[2] -= 0.0005;
        }
        p
    }

    /// Pose `p` turned by `phi` about the ball's vertical axis (orientation and root
    /// joint alike).
    pub fn turned(&self, p: &[f64; 51], phi: f64) -> [f64; 51] {
        let rz = mano::rotation_matrix([0.0, 0.0, phi]);
        let c = self.ball_centre();
        let j0 = open_hand().rest_joints()[0];
        let mut out = *p;
        let r = mesh::vec3::mat_mul(&rz, &mano::rotation_matrix([p[3], p[4], p[5]]));
        out[3..6].copy_from_slice(&mano::axis_angle(r));
        let root = [0, 1, 2].map(|k| p[k] + j0[k] - c[k]);
        for i in 0..3 {
            out[i] = (0..3).map(|k| rz[i][k] * root[k]).sum::<f64>() + c[i] - j0[i];
        }
        out
    }

    /// The ball's grid as a batch of `rows` rows.
    pub fn field(&self, rows: usize) -> GridSdf {
        let refs: Vec<&GridData> = (0..rows).map(|_| &self.grid).collect();
        GridSdf::new(&refs, Device::Cpu, Kind::Float).expect("embedded defaults")
    }

    /// Per pose of `p` (`[B, 51]`): the mean depth of the hand's vertices inside the
    /// ball (0 for those outside) and the closest vertex's signed distance, metres.
    pub fn contact(&self, p: &Tensor) -> Vec<(f64, f64)> {
        let v = self
            .layer
            .forward_pose(&p.to_kind(Kind::Float))
            .expect("a [B, 51] pose")
            .vertices;
        let n = p.size()[0];
        let d = self
            .field(n as usize)
            .lookup(&v)
            .expect("one grid per pose");
        (0..n)
            .map(|i| {
                let row = d.get(i);
                let depth = f64::try_from((-&row).clamp_min(0.0).mean(Kind::Double));
                let closest = f64::try_from(row.min());
                (depth.unwrap_or(f64::NAN), closest.unwrap_or(f64::NAN))
            })
            .collect()
    }
}

/// The case with its touching pose found once: grasps on the ball for the refiners'
/// tests.
pub struct Ball {
    pub case: Case,
    pub touching: [f64; 51],
}

impl Default for Ball {
    fn default() -> Self {
        let case = case();
        Self {
            touching: case.touching(),
            case,
        }
    }
}

impl Ball {
    pub fn layer(&self) -> &HandLayer {
        &self.case.layer
    }

    /// The touching pose turned by `phi` about the ball's vertical axis.
    pub fn turned(&self, phi: f64) -> [f64; 51] {
        self.case.turned(&self.touching, phi)
    }

    /// `n` touching grasps turned by equal steps round the ball.
    pub fn turns(&self, n: usize) -> Vec<[f64; 51]> {
        (0..n)
            .map(|k| self.turned(std::f64::consts::TAU * k as f64 / n as f64))
            .collect()
    }
}
