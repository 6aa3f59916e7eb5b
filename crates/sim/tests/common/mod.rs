//! A power grasp of a standing cylinder by the open hand, built without any planner:
//! the palm is placed against the cylinder and each finger closes along the fist until
//! it presses 2 mm in. Shared by the tests and the benchmark.
#![allow(dead_code)]

use mano::{Finger, HandLayer, HandModel, HandParams, open_hand};
use sim::{HandFrame, HandRig, ObjectShape, lift_test};
use tch::{Device, Kind, Tensor};
use tpgp_config::SimConfig;

pub const R: f64 = 0.025; // cylinder radius
pub const H: f64 = 0.12;

pub fn cyl_sdf(p: [f64; 3]) -> f64 {
    let rad = (p[0] * p[0] + p[1] * p[1]).sqrt() - R;
    let ax = (p[2] - H / 2.0).abs() - H / 2.0;
    (rad.max(0.0).powi(2) + ax.max(0.0).powi(2)).sqrt() + rad.max(ax).min(0.0)
}

pub struct Setup {
    pub layer: HandLayer,
    pub orient: [f64; 3],
    /// Translation that puts the rest palm centre at the origin of the palm target.
    pub base: [f64; 3],
    pub palm_offset: f64,
}

fn mul(r: &mano::Mat3, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| (0..3).map(|k| r[i][k] * v[k]).sum())
}

pub fn setup() -> Setup {
    let h = open_hand();
    let j = h.rest_joints();
    let (c, n) = HandModel::palm_of(&j);
    // Anatomical rest basis (no assumption about the model's axes): fingers, palm normal.
    let a0 = [0, 1, 2].map(|k| j[4][k] - j[0][k]);
    let d = (0..3).map(|k| a0[k] * n[k]).sum::<f64>();
    let a = {
        let v = [0, 1, 2].map(|k| a0[k] - d * n[k]);
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|x| x / l)
    };
    let b = [
        a[1] * n[2] - a[2] * n[1],
        a[2] * n[0] - a[0] * n[2],
        a[0] * n[1] - a[1] * n[0],
    ];
    // World: palm faces −x (toward the cylinder at the origin), fingers along +y, thumb up.
    let (wa, wn, wb) = ([0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
    let mut rot = [[0.0; 3]; 3];
    for r in 0..3 {
        for col in 0..3 {
            rot[r][col] = wa[r] * a[col] + wn[r] * n[col] + wb[r] * b[col];
        }
    }
    let orient = mano::axis_angle(rot);
    // x_world = R (x − J0) + J0 + transl; with transl = base + P the palm centre lands on P.
    let rc = mul(&rot, [0, 1, 2].map(|k| c[k] - j[0][k]));
    let base = [0, 1, 2].map(|k| -j[0][k] - rc[k]);
    // Palm surface: how far palm vertices near the centre stand out along the normal.
    let palm_offset = h
        .v_template
        .iter()
        .zip(h.part_labels())
        .filter(|(v, p)| {
            *p == mano::Part::Palm
                && (0..3).map(|k| (v[k] - c[k]).powi(2)).sum::<f64>().sqrt() < 0.03
        })
        .map(|(v, _)| (0..3).map(|k| (v[k] - c[k]) * n[k]).sum::<f64>())
        .fold(0.0, f64::max);
    Setup {
        layer: HandLayer::new(h, Device::Cpu, Kind::Double, true).unwrap(),
        orient,
        base,
        palm_offset,
    }
}

pub fn forward(s: &Setup, transl: [f64; 3], hp: &[f64; 45]) -> (Vec<[f64; 3]>, HandFrame) {
    let t = Tensor::from_slice(&[0, 1, 2].map(|k| s.base[k] + transl[k]));
    let o = s
        .layer
        .forward(&HandParams {
            transl: &t,
            global_orient: &Tensor::from_slice(&s.orient),
            hand_pose: &Tensor::from_slice(hp),
            betas: None,
        })
        .unwrap();
    let v: Vec<f64> = Vec::try_from(o.vertices.flatten(0, -1)).unwrap();
    let r: Vec<f64> = Vec::try_from(o.joint_rotations.flatten(0, -1)).unwrap();
    let tr: Vec<f64> = Vec::try_from(o.joint_translations.flatten(0, -1)).unwrap();
    let frame = sim::hand_frames(&r, &tr, mano::NUM_JOINTS)
        .unwrap()
        .remove(0);
    (v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(), frame)
}

/// Closes each finger along the fist until it presses 2 mm into the cylinder.
pub fn grasp(s: &Setup, palm: [f64; 3]) -> [f64; 45] {
    let h = open_hand();
    let fist = mano::pose::fist(h);
    let labels = h.part_labels();
    let mut hp = [0.0; 45];
    for f in Finger::ALL {
        let idx: Vec<usize> = f
            .joints()
            .iter()
            .flat_map(|&j| (3 * (j - 1))..(3 * j))
            .collect();
        let verts: Vec<usize> = (0..h.num_vertices())
            .filter(|&i| labels[i] == mano::Part::Finger(f))
            .collect();
        let depth = |scale: f64| {
            let mut p = hp;
            for &i in &idx {
                p[i] = fist[i] * scale;
            }
            let (v, _) = forward(s, palm, &p);
            -verts
                .iter()
                .map(|&i| cyl_sdf(v[i]))
                .fold(f64::INFINITY, f64::min)
        };
        let (mut lo, mut hi) = (0.0, 1.3);
        if depth(hi) < 0.002 {
            lo = hi;
        } else {
            for _ in 0..30 {
                let m = 0.5 * (lo + hi);
                if depth(m) < 0.002 { lo = m } else { hi = m }
            }
        }
        for &i in &idx {
            hp[i] = fist[i] * lo;
        }
    }
    hp
}

pub fn episode(s: &Setup, palm: [f64; 3], hp: &[f64; 45], cfg: &SimConfig) -> sim::LiftResult {
    episode_recorded(s, palm, hp, cfg, false)
}

pub fn episode_recorded(
    s: &Setup,
    palm: [f64; 3],
    hp: &[f64; 45],
    cfg: &SimConfig,
    record: bool,
) -> sim::LiftResult {
    episode_on(s, palm, hp, cfg, record, &cylinder())
}

/// The power-grasp episode of [`episode`] on `obj` (placed as the cylinder is).
pub fn episode_on(
    s: &Setup,
    palm: [f64; 3],
    hp: &[f64; 45],
    cfg: &SimConfig,
    record: bool,
    obj: &ObjectShape,
) -> sim::LiftResult {
    let frames = 30;
    let start = [palm[0] + 0.10, palm[1], palm[2]];
    // Reach with an open hand in 20 frames, then close the fingers in 10.
    let approach: Vec<HandFrame> = (0..=frames)
        .map(|i| {
            let t = (i as f64 / 20.0).min(1.0);
            let c = ((i as f64 - 20.0) / 10.0).clamp(0.0, 1.0);
            let p = [0, 1, 2].map(|k| start[k] + (palm[k] - start[k]) * t);
            let q: [f64; 45] = std::array::from_fn(|k| hp[k] * c);
            forward(s, p, &q).1
        })
        .collect();
    lift_test(
        &HandRig::new(open_hand()),
        &approach,
        obj,
        30.0,
        cfg,
        record,
    )
    .unwrap()
}

/// The palm target of the good grasp.
pub fn palm_target(s: &Setup) -> [f64; 3] {
    [R + s.palm_offset - 0.002, -0.01, 0.06]
}

/// The cylinder's collision shape.
pub fn cylinder() -> ObjectShape {
    ObjectShape::new(
        &mesh::primitives::cylinder(R, H, 48),
        "cylinder",
        SimConfig::default().hull_vertices,
    )
    .unwrap()
}
