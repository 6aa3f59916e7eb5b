//! The grasp synthesiser.
//!
//! Per object, candidates are built from approach directions in the upper
//! hemisphere (a table lies under the object), a roll about the approach and a grasp
//! type, each pre-shaped and placed with its palm a small gap off the surface; some come
//! from above, rolled about the object's long horizontal axis (lying and flat objects),
//! and precision pre-shapes open to one of three apertures that fit the object's
//! thinnest extent; antipodal pinches put the thumb and index pads on two opposing
//! surface points whose line passes near the centre of mass. They are optimised in
//! rounds, each a share of every kind in one batch (Adam through the differentiable
//! hand layer and the object's grid SDF), on wrist translation, wrist rotation and the
//! finger joints' anatomical flexion and abduction, bounded by [`mano::joint_ranges`]:
//!
//! E = w₀·Σ_v max(−d(v), 0) + w₁·Σ_r |min_{v∈r} d(v)| + w₂·Σ_v max(c − z(v), 0) + w₃·Σ abd²
//!
//! (distances in mm): penetration of every vertex, attraction of each contact region
//! r (palm and the five fingertips for a power grasp; thumb, index and middle tips for a
//! precision grasp; the thumb tip and the radial side of the index's middle phalanx for
//! a lateral key pinch, placed across the object's top edge toward the hand — a rim) to
//! the surface, clearance c above the table, a small pull of abduction toward zero, and
//! (precision, lateral) an antipodal term: the surface normal under each pinching part
//! points away from its partner along the line between them. A
//! candidate is accepted only when, checked exactly in f64 (exact SDF, voxels, physics),
//! its deepest vertex is within `max_depth`, its GPV within `max_gpv_cm3`, the thumb and
//! the index or middle fingertip or the index's side touch the surface (opposition), no
//! vertex is below the table, and the lift test succeeds after the ground-truth approach
//! from the start pose. An object stops after the round in which it has as many
//! accepted grasps as the benchmark keeps of it. The accepted grasp's type is what
//! touches, not what the candidate aimed for: power when the palm region touches, else
//! precision when a fingertip opposes the thumb, else lateral.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use benchmark::{DIM, GraspType, Object, Pose51, motion};
use judge::{GraspQuality, Judge, ObjectContext};
use mano::{Finger, HandLayer, HandModel, Part};
use mesh::vec3::{cross, dot, mat_vec, unit};
use rayon::prelude::*;
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;

use crate::SynthError;

/// An accepted grasp with what was measured on it.
#[derive(Debug, Clone)]
pub struct Grasp {
    pub kind: GraspType,
    /// The grasp, object coordinates: translation, global orient, θp (flat-hand).
    pub pose: Pose51,
    /// Unit direction from the object centre toward the hand it was sampled from.
    pub approach_dir: [f64; 3],
    pub start: Pose51,
    /// The ground-truth approach, `approach_frames + 1` poses from start to grasp.
    pub approach: Vec<Pose51>,
    pub gpv_cm3: f64,
    pub max_depth_mm: f64,
    /// The lift test's height gain, cm.
    pub lift_cm: f64,
}

/// The outcome of one object.
#[derive(Debug, Clone)]
pub struct ObjectReport {
    pub object: String,
    pub candidates: usize,
    pub accepted: Vec<Grasp>,
    /// Why candidates were rejected, with counts.
    pub rejected: BTreeMap<String, usize>,
    /// Every candidate that passed the geometric checks (contact, depth, GPV, table),
    /// whether or not it lifted: plausible grasping hand shapes for the pose corpus.
    pub plausible: Vec<Pose51>,
    pub seconds: f64,
    /// Where the time went, seconds: placing the candidates (with the grid SDF),
    /// optimising them, the exact checks, the approaches and the lift tests.
    pub phases: [f64; 5],
}

/// The names of [`ObjectReport::phases`].
pub const PHASES: [&str; 5] = [
    "placement",
    "optimisation",
    "exact checks",
    "approaches",
    "lift tests",
];

/// Indices into the synthesiser's contact regions: the palm, the five fingertips (thumb
/// first, so the index tip is 2), and the index's radial side.
const PALM: usize = 0;
/// Precision pre-shapes, widest first: index and middle flexion, thumb flexion (degrees,
/// per joint from the knuckle).
const PINCH_APERTURES: [([f64; 3], [f64; 3]); 5] = [
    ([0.0, 5.0, 0.0], [-20.0, 0.0, 0.0]),
    ([5.0, 10.0, 5.0], [0.0, 5.0, 0.0]),
    ([20.0, 15.0, 5.0], [20.0, 10.0, 5.0]),
    ([45.0, 40.0, 15.0], [20.0, 10.0, 5.0]),
    ([55.0, 50.0, 20.0], [30.0, 20.0, 10.0]),
];
/// The widest pre-shapes (tips about 13 and 11 cm apart) serve antipodal candidates
/// only, which know the object's width between their points.
const WIDE_APERTURES: usize = 2;
const OPP: f64 = 0.8;
/// The lowest contact height a fingertip pad reaches above the table (its radius plus
/// the table clearance, about).
const PAD_HEIGHT: f64 = 0.008;
/// How far a pad's vertex centroid lies inside its skin (the open hand's distal pads are
/// about 8 mm thick): an antipodal candidate draws the centroid this far out of its
/// surface point.
const PAD_OFFSET: f64 = 0.004;
const THUMB: usize = 1;
const INDEX: usize = 2;
const MIDDLE: usize = 3;
const RING: usize = 4;
const LITTLE: usize = 5;
const INDEX_SIDE: usize = 6;

/// Σ max(x, 0) over the last axis: `[B, N]` → `[B]` (the penetration terms of E).
fn relu_sum(x: &Tensor) -> Tensor {
    x.relu().sum_dim_intlist(&[-1i64][..], false, x.kind())
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    kind: GraspType,
    dir: [f64; 3],
    rot: mano::Mat3,
    transl: [f64; 3],
    flex: [f64; 15],
    abd: [f64; 15],
    /// Where the thumb's and the index's pad centres are drawn to (antipodal
    /// candidates: just outside their surface points), instead of the nearest surface.
    targets: Option<[[f64; 3]; 2]>,
}

/// The object's long horizontal axis: the principal direction of its vertices' x–y
/// spread (x for a mesh with no spread).
fn principal_axis(mesh: &mesh::TriMesh) -> [f64; 3] {
    let n = mesh.vertices.len().max(1) as f64;
    let m = mesh
        .vertices
        .iter()
        .fold([0.0; 2], |a, v| [a[0] + v[0] / n, a[1] + v[1] / n]);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for v in &mesh.vertices {
        let (x, y) = (v[0] - m[0], v[1] - m[1]);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
    }
    let a = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    if sxx + syy > 0.0 {
        [a.cos(), a.sin(), 0.0]
    } else {
        [1.0, 0.0, 0.0]
    }
}

/// The synthesiser for one hand model and configuration.
pub struct Synthesiser<'a> {
    model: &'a HandModel,
    cfg: &'a Config,
    fast: HandLayer,
    /// Poses hands exactly and judges them as the evaluation does.
    judge: Judge<'a>,
    /// Start poses and ground-truth approaches.
    reach: motion::Reach<'a>,
    palm_c: [f64; 3],
    /// Rest basis: finger direction, palm normal, their cross product.
    basis: [[f64; 3]; 3],
    flex_axes: Tensor,
    abd_axes: Tensor,
    lo: Tensor,
    span: Tensor,
    /// Contact regions: palm, the five fingertips (thumb first), the index's radial side.
    regions: Vec<Vec<u32>>,
    palm_vertices: Vec<usize>,
    /// Precision pre-shapes, per aperture: the midpoint of the thumb and index tips from
    /// the rest palm centre (rest coordinates), the gap between the tips and its unit
    /// direction (thumb minus index).
    pinch: Vec<([f64; 3], f64, [f64; 3])>,
    /// The same for the lateral pre-shape: thumb tip and the index's radial side.
    lateral_pinch: [f64; 3],
    /// The palmar vertices of the thumb's and the index's last phalanges (their pads).
    pads: [Vec<i64>; 2],
    cache: Option<std::path::PathBuf>,
}

impl<'a> Synthesiser<'a> {
    /// `cache`: where object grid SDFs are kept between runs (`None`: always rebuilt).
    pub fn new(
        model: &'a HandModel,
        cfg: &'a Config,
        cache: Option<&Path>,
    ) -> Result<Self, SynthError> {
        let fast = HandLayer::new(model, Device::Cpu, Kind::Float, true)?;
        let judge = Judge::new(model, cfg)?;
        let j = model.rest_joints();
        let (c, n) = HandModel::palm_of(&j);
        // Finger direction: wrist → middle MCP, made orthogonal to the palm normal.
        let a0 = [0, 1, 2].map(|k| j[4][k] - j[0][k]);
        let a = unit([0, 1, 2].map(|k| a0[k] - dot(a0, n) * n[k]));
        let basis = [a, n, cross(a, n)];
        let frames = model.rest_frames();
        let axes = |f: fn(&mano::RestFrame) -> [f64; 3]| {
            let v: Vec<f64> = frames.iter().flat_map(f).collect();
            Tensor::from_slice(&v).view([15, 3]).to_kind(Kind::Float)
        };
        let ranges = mano::joint_ranges();
        let lo: Vec<f64> = ranges
            .iter()
            .map(|r| r.flexion[0])
            .chain(ranges.iter().map(|r| r.abduction[0]))
            .collect();
        let span: Vec<f64> = ranges
            .iter()
            .map(|r| r.flexion[1] - r.flexion[0])
            .chain(ranges.iter().map(|r| r.abduction[1] - r.abduction[0]))
            .collect();
        let labels = model.part_labels();
        // The palm's inner face near its centre: what rests on an object in a power grasp.
        let palm_vertices: Vec<usize> = (0..model.num_vertices())
            .filter(|&i| {
                let d = [0, 1, 2].map(|k| model.v_template[i][k] - c[k]);
                labels[i] == Part::Palm && dot(d, d).sqrt() < 0.035 && dot(d, n) > 0.0
            })
            .collect();
        if palm_vertices.is_empty() {
            return Err(SynthError::Input(format!(
                "hand model `{}`: no palm vertices on the palm side near its centre",
                model.name
            )));
        }
        let mut regions: Vec<Vec<u32>> = vec![palm_vertices.iter().map(|&i| i as u32).collect()];
        for f in Finger::ALL {
            regions.push(model.fingertip_vertices(&[f]));
        }
        // The index's middle phalanx, its radial (thumb-side) band: the flexion axis
        // points radially for a right hand.
        let mid = Finger::Index.joints()[1];
        let owner = model.dominant_joints();
        let axis = model.rest_frames()[mid - 1].flexion_axis;
        let radial = |i: usize| dot([0, 1, 2].map(|k| model.v_template[i][k] - j[mid][k]), axis);
        let phalanx: Vec<usize> = (0..model.num_vertices())
            .filter(|&i| owner[i] == mid && labels[i] == Part::Finger(Finger::Index))
            .collect();
        let widest = phalanx.iter().map(|&i| radial(i)).fold(0.0, f64::max);
        let side: Vec<u32> = phalanx
            .iter()
            .filter(|&&i| radial(i) > 0.6 * widest)
            .map(|&i| i as u32)
            .collect();
        if side.is_empty() {
            return Err(SynthError::Input(format!(
                "hand model `{}`: no radial vertices on the index finger's middle phalanx",
                model.name
            )));
        }
        regions.push(side);
        // θp in the optimisation's parameterisation: per joint flexion·(flexion axis) +
        // abduction·(abduction axis).
        let rf = model.rest_frames();
        let midpoint = |kind: GraspType,
                        level: usize,
                        a: usize,
                        b: usize|
         -> Result<([f64; 3], f64, [f64; 3]), SynthError> {
            let (pf, pa) = Self::preshape(kind, level);
            let pre: [f64; 45] = std::array::from_fn(|i| {
                let (j, k) = (i / 3, i % 3);
                pf[j] * rf[j].flexion_axis[k] + pa[j] * rf[j].abduction_axis[k]
            });
            let mut pre51 = [0.0; DIM];
            pre51[6..].copy_from_slice(&pre);
            let pv: Vec<f64> = judge
                .pose_one(&[pre51])?
                .last()
                .iter()
                .flatten()
                .copied()
                .collect();
            let centroid = |r: &[u32]| {
                let mut m = [0.0; 3];
                for &i in r {
                    for k in 0..3 {
                        m[k] += pv[3 * i as usize + k] / r.len() as f64;
                    }
                }
                m
            };
            let (ta, tb) = (centroid(&regions[a]), centroid(&regions[b]));
            let gap = [0, 1, 2].map(|k| ta[k] - tb[k]);
            Ok((
                [0, 1, 2].map(|k| 0.5 * (ta[k] + tb[k]) - c[k]),
                dot(gap, gap).sqrt(),
                unit(gap),
            ))
        };
        let pinch = (0..PINCH_APERTURES.len())
            .map(|l| midpoint(GraspType::Precision, l, THUMB, INDEX))
            .collect::<Result<Vec<_>, _>>()?;
        let lateral_pinch = midpoint(GraspType::Lateral, 0, THUMB, INDEX_SIDE)?.0;

        let pad = |f: Finger| -> Result<Vec<i64>, SynthError> {
            let v = model.palmar_vertices(&[f], true);
            if v.is_empty() {
                return Err(SynthError::Input(format!(
                    "hand model `{}`: no palmar vertices on the {f:?}'s last phalanx",
                    model.name
                )));
            }
            Ok(v.into_iter().map(i64::from).collect())
        };
        let pads = [pad(Finger::Thumb)?, pad(Finger::Index)?];
        Ok(Self {
            model,
            cfg,
            fast,
            judge,
            reach: motion::Reach::new(model, &cfg.data),
            palm_c: c,
            basis,
            flex_axes: axes(|f| f.flexion_axis),
            abd_axes: axes(|f| f.abduction_axis),
            lo: Tensor::from_slice(&lo).to_kind(Kind::Float),
            span: Tensor::from_slice(&span).to_kind(Kind::Float),
            regions,
            palm_vertices,
            pinch,
            lateral_pinch,
            pads,
            cache: cache.map(Path::to_owned),
        })
    }

    /// The contact regions a grasp type must touch (indices into the region list).
    fn regions_of(kind: GraspType) -> &'static [usize] {
        match kind {
            GraspType::Power => &[PALM, THUMB, INDEX, MIDDLE, RING, LITTLE],
            GraspType::Precision => &[THUMB, INDEX, MIDDLE],
            GraspType::Lateral => &[THUMB, INDEX_SIDE],
        }
    }

    /// Pre-shape (flexion, abduction) per joint (index 0 = joint 1), radians.
    fn preshape(kind: GraspType, level: usize) -> ([f64; 15], [f64; 15]) {
        let mut f = [0.0; 15];
        let mut abd = [0.0; 15];
        let set = |f: &mut [f64; 15], finger: Finger, deg: [f64; 3]| {
            for (k, j) in finger.joints().into_iter().enumerate() {
                f[j - 1] = deg[k].to_radians();
            }
        };
        match kind {
            GraspType::Power => {
                for g in [Finger::Index, Finger::Middle, Finger::Ring, Finger::Little] {
                    set(&mut f, g, [25.0, 30.0, 15.0]);
                }
                set(&mut f, Finger::Thumb, [10.0, 15.0, 15.0]);
            }
            GraspType::Precision => {
                // Five apertures (thumb–index tip gaps of about 13, 11, 9, 5 and 3 cm on
                // the open hand; the two widest for antipodal candidates only), so that
                // thin objects start between the tips.
                let (index, thumb) = PINCH_APERTURES[level.min(PINCH_APERTURES.len() - 1)];
                for g in [Finger::Index, Finger::Middle] {
                    set(&mut f, g, index);
                }
                for g in [Finger::Ring, Finger::Little] {
                    set(&mut f, g, [70.0, 90.0, 50.0]);
                }
                // The thumb turned out of the palm plane (CMC abduction) opposes the
                // index in front of the palm.
                set(&mut f, Finger::Thumb, thumb);
                abd[Finger::Thumb.joints()[0] - 1] = 30f64.to_radians();
            }
            GraspType::Lateral => {
                // The index curled so its middle phalanx faces the thumb, the others
                // tucked; the thumb alongside, its tip over that phalanx.
                set(&mut f, Finger::Index, [40.0, 60.0, 30.0]);
                for g in [Finger::Middle, Finger::Ring, Finger::Little] {
                    set(&mut f, g, [70.0, 90.0, 50.0]);
                }
                set(&mut f, Finger::Thumb, [10.0, 20.0, 10.0]);
            }
        }
        (f, abd)
    }

    /// Rotation taking the rest basis (fingers, palm normal, side) to the world's.
    fn orientation(basis: &[[f64; 3]; 3], normal: [f64; 3], fingers: [f64; 3]) -> mano::Mat3 {
        let w = [fingers, normal, cross(fingers, normal)];
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = (0..3).map(|k| w[k][i] * basis[k][j]).sum();
            }
        }
        r
    }

    /// Candidates: stratified approach directions, alternating grasp types and rolls,
    /// each placed (flat hand) with its palm `palm_gap` off the surface; directions whose
    /// flat hand would reach below the table are raised toward the top.
    fn candidates(&self, obj: &Object, exact: &sdf::ExactSdf, seed: u64) -> Vec<Candidate> {
        let s = &self.cfg.synth;
        let n = s.candidates_per_object;
        let total = n + s.lateral_candidates + s.top_candidates;
        let axis = principal_axis(&obj.mesh);
        // The object's thinnest extent (across its long axis, or its height): the
        // precision pre-shapes whose tips open at least 1 cm wider than it are used, in
        // turn.
        let across = [-axis[1], axis[0], 0.0];
        let extent = |d: [f64; 3]| {
            let (lo, hi) = obj
                .mesh
                .vertices
                .iter()
                .fold((f64::MAX, f64::MIN), |(lo, hi), v| {
                    let x = dot(*v, d);
                    (lo.min(x), hi.max(x))
                });
            hi - lo
        };
        let thin = extent(across).min(extent([0.0, 0.0, 1.0]));
        let mut apertures: Vec<usize> = (WIDE_APERTURES..self.pinch.len())
            .filter(|&l| self.pinch[l].1 >= thin + 0.01)
            .collect();
        if apertures.is_empty() {
            apertures.push(WIDE_APERTURES);
        }
        let mut rng = util::SplitMix(seed ^ util::hash_str(&obj.name));
        let centre = obj.centre();
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let phase = 2.0 * std::f64::consts::PI * rng.uniform();
        // The object's top layer (within 1 cm of its highest point): where a key pinch
        // takes its edge.
        let top = obj
            .mesh
            .vertices
            .iter()
            .map(|v| v[2])
            .fold(f64::NEG_INFINITY, f64::max);
        let top_layer: Vec<[f64; 3]> = obj
            .mesh
            .vertices
            .iter()
            .filter(|v| v[2] >= top - 0.01)
            .copied()
            .collect();
        // The random draws in candidate order, then the (independent) placements in
        // parallel.
        // Plain data only cross threads (the synthesiser holds tensors).
        let (model, palm_c, basis, palm_vertices) =
            (self.model, self.palm_c, &self.basis, &self.palm_vertices);
        let (pinch, lateral_pinch, reach) = (&self.pinch, self.lateral_pinch, &self.reach);
        let draws: Vec<(f64, f64)> = (0..total)
            .map(|_| {
                let u = rng.uniform();
                (u, rng.uniform())
            })
            .collect();
        let mut out: Vec<Candidate> = (0..total)
            .into_par_iter()
            .map(|i| {
                let top = i >= n + s.lateral_candidates;
                let (kind, rank, count) = if top {
                    let r = i - n - s.lateral_candidates;
                    let k = if r.is_multiple_of(2) {
                        GraspType::Power
                    } else {
                        GraspType::Precision
                    };
                    (k, r, s.top_candidates)
                } else if i >= n {
                    (GraspType::Lateral, i - n, s.lateral_candidates)
                } else if i % 2 == 0 {
                    (GraspType::Power, i, n)
                } else {
                    (GraspType::Precision, i, n)
                };
                let (draw_u, draw_roll) = draws[i];
                let u = (rank as f64 + draw_u) / count as f64;
                let range = if top {
                    s.top_elevation_deg
                } else {
                    s.elevation_deg
                };
                let mut el = range[0] + (range[1] - range[0]) * u;
                let az = phase + golden * i as f64;
                // Rolls: fingers across the approach (0) or flipped (π), with jitter; from
                // above, a quarter turn apart about the object's long axis (fingers
                // across it, along it).
                let roll = if top {
                    std::f64::consts::FRAC_PI_2 * ((rank / 2) % 4) as f64 + 0.3 * (draw_roll - 0.5)
                } else if (i / 2) % 2 == 0 {
                    0.5 * (draw_roll - 0.5)
                } else {
                    std::f64::consts::PI + 0.5 * (draw_roll - 0.5)
                };
                let level = apertures[(rank / 2) % apertures.len()];
                let (flex, abd) = Self::preshape(kind, level);
                let gap = s.palm_gap[usize::from(kind != GraspType::Power)];
                loop {
                    let (e, a) = (el.to_radians(), az);
                    let dir = [e.cos() * a.cos(), e.cos() * a.sin(), e.sin()];
                    let along = [0, 1, 2].map(|k| axis[k] - dot(axis, dir) * dir[k]);
                    let e1 = if top && dot(along, along) > 1e-6 {
                        unit(along)
                    } else if dir[2].abs() > 0.99 {
                        [1.0, 0.0, 0.0]
                    } else {
                        unit(cross([0.0, 0.0, 1.0], dir))
                    };
                    let e2 = cross(dir, e1);
                    let fingers = [0, 1, 2].map(|k| roll.cos() * e1[k] + roll.sin() * e2[k]);
                    let rot = Self::orientation(basis, dir.map(|x| -x), fingers);
                    let place = |dist: f64| -> (f64, f64) {
                        let p = [0, 1, 2].map(|k| centre[k] + dir[k] * dist);
                        let pts: Vec<[f64; 3]> = palm_vertices
                            .iter()
                            .map(|&v| {
                                let d = [0, 1, 2].map(|k| model.v_template[v][k] - palm_c[k]);
                                let x = mat_vec(&rot, d);
                                [0, 1, 2].map(|k| x[k] + p[k])
                            })
                            .collect();
                        let m = exact
                            .distance_many(&pts)
                            .into_iter()
                            .fold(f64::INFINITY, f64::min);
                        (m, p[2])
                    };
                    // Bisection on the distance from the centre (the palm's clearance
                    // grows with it along an outward ray).
                    let (mut a0, mut b0) = (0.0, 0.5);
                    for _ in 0..40 {
                        let m = 0.5 * (a0 + b0);
                        if place(m).0 < gap { a0 = m } else { b0 = m }
                    }
                    let p = match kind {
                        GraspType::Power => [0, 1, 2].map(|k| centre[k] + dir[k] * b0),
                        // The pinch midpoint on the object centre: the tips straddle it.
                        GraspType::Precision => {
                            let q = mat_vec(&rot, pinch[level].0);
                            [0, 1, 2].map(|k| centre[k] - q[k])
                        }
                        // The key pinch takes the object's top edge toward the hand (a
                        // rim, a lid's edge): thumb on one side, the index's side on the
                        // other, 5 mm below the edge.
                        GraspType::Lateral => {
                            let edge = top_layer
                                .iter()
                                .max_by(|a, b| {
                                    let h = |v: &&[f64; 3]| v[0] * dir[0] + v[1] * dir[1];
                                    h(a).total_cmp(&h(b))
                                })
                                .copied()
                                .unwrap_or(centre);
                            let q = mat_vec(&rot, lateral_pinch);
                            [0, 1, 2].map(|k| edge[k] - q[k] - if k == 2 { 0.005 } else { 0.0 })
                        }
                    };
                    // Lowest flat-hand vertex: the rest mesh rotated about the palm centre.
                    let low = self
                        .model
                        .v_template
                        .iter()
                        .map(|v| {
                            let d = [0, 1, 2].map(|k| v[k] - palm_c[k]);
                            mat_vec(&rot, d)[2] + p[2]
                        })
                        .fold(f64::INFINITY, f64::min);
                    if low >= 0.0 || el >= 89.0 {
                        return Candidate {
                            targets: None,
                            kind,
                            dir,
                            rot,
                            transl: reach.transl_for(&rot, p),
                            flex,
                            abd,
                        };
                    }
                    el = (el + 10.0).min(89.0);
                }
            })
            .collect();
        out.extend(self.antipodal(obj, exact, seed));
        out
    }

    /// Precision candidates on antipodal surface points: a surface point, the opposite
    /// surface found by marching the exact SDF along the inward normal, kept when the
    /// two normals oppose (cosine below −0.8), both points lie at least [`PAD_HEIGHT`]
    /// above the table and the object between them fits the widest pre-shape less 1 cm.
    /// Of up to four times as many such pairs as wanted, those whose line passes nearest
    /// the centre of mass (uniform density) are taken first, skipping a pair whose
    /// midpoint is within 1 cm of one taken with an axis within 30° of it. The thumb pad
    /// goes on one point and the index pad on the other (sides alternate; the
    /// optimisation draws the pads' centres there, [`PAD_OFFSET`] out), the palm facing
    /// down — or, for a pinch axis within 45° of vertical (a plate's rim, a handle from
    /// above and below), facing the centre of mass from the side — tilted up to 40°
    /// about the pinch axis, at the narrowest pre-shape whose tips open 1.5 cm wider than
    /// the object there. Drawn from their own stream, so the other candidates do not
    /// change with their number.
    fn antipodal(&self, obj: &Object, exact: &sdf::ExactSdf, seed: u64) -> Vec<Candidate> {
        let count = self.cfg.synth.antipodal_candidates;
        let verts = &obj.mesh.vertices;
        if count == 0 || verts.is_empty() {
            return Vec::new();
        }
        let mut rng =
            util::SplitMix(seed ^ util::hash_str(&obj.name).rotate_left(29) ^ 0xA7C0_D1A5);
        let widest = self.pinch.iter().map(|p| p.1).fold(0.0, f64::max);
        let at = |p: [f64; 3], d: [f64; 3], s: f64| [0, 1, 2].map(|k| p[k] + d[k] * s);
        // Two point contacts cannot resist a torque about the line through them, so a
        // pinch holds when that line passes near the centre of mass: pairs are drawn
        // first, then taken nearest that line first.
        let com = obj.mesh.volume_centroid().unwrap_or_else(|| obj.centre());
        struct Pair {
            /// Distance from the centre of mass to the line through the points.
            off: f64,
            points: [[f64; 3]; 2],
            normals: [[f64; 3]; 2],
            axis: [f64; 3],
            width: f64,
        }
        let mut pairs: Vec<Pair> = Vec::new();
        for _ in 0..count * 40 {
            if pairs.len() == count * 4 {
                break;
            }
            let v = verts[((rng.uniform() * verts.len() as f64) as usize).min(verts.len() - 1)];
            let q = exact.query(v);
            let (p1, n1) = (q.closest, q.normal);
            let inward = n1.map(|x| -x);
            // March through the object to where the field turns positive again.
            let step = 0.001;
            let (mut s, mut inside, mut exit) = (step, false, None);
            while s < widest {
                if exact.distance(at(p1, inward, s)) < 0.0 {
                    inside = true;
                } else if inside {
                    exit = Some(s);
                    break;
                }
                s += step;
            }
            let Some(mut hi) = exit else {
                continue;
            };
            let mut lo = hi - step;
            for _ in 0..20 {
                let m = 0.5 * (lo + hi);
                if exact.distance(at(p1, inward, m)) < 0.0 {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            let p2 = at(p1, inward, hi);
            let n2 = exact.query(p2).normal;
            // Both points high enough for a fingertip pad above the table.
            let low = p1[2].min(p2[2]) < PAD_HEIGHT;
            if low || dot(n1, n2) > -0.8 || hi + 0.01 > widest {
                continue;
            }
            let axis = unit([0, 1, 2].map(|k| p2[k] - p1[k]));
            let off = cross([0, 1, 2].map(|k| com[k] - p1[k]), axis);
            pairs.push(Pair {
                off: dot(off, off).sqrt(),
                points: [p1, p2],
                // The first point's own normal: at a mesh vertex it can differ from the
                // one the march started along.
                normals: [exact.query(p1).normal, n2],
                axis,
                width: hi,
            });
        }
        pairs.sort_by(|a, b| a.off.total_cmp(&b.off));
        let mut out: Vec<Candidate> = Vec::new();
        let mut taken: Vec<([f64; 3], [f64; 3])> = Vec::new();
        for Pair {
            points: [p1, p2],
            normals: [n1, n2],
            axis,
            width,
            ..
        } in pairs
        {
            if out.len() == count {
                break;
            }
            let mid = [0, 1, 2].map(|k| 0.5 * (p1[k] + p2[k]));
            // Distinct: a centre 1 cm from those taken, or an axis turned 30°.
            if taken.iter().any(|(m, a)| {
                let d = [0, 1, 2].map(|k| m[k] - mid[k]);
                dot(d, d) < 0.01 * 0.01 && dot(*a, axis).abs() > 0.866
            }) {
                continue;
            }
            let level = (0..self.pinch.len())
                .rev()
                .find(|&l| self.pinch[l].1 >= width + 0.015)
                .unwrap_or(0);
            let ((thumb, nt), (index, ni)) = if out.len().is_multiple_of(2) {
                ((p1, n1), (p2, n2))
            } else {
                ((p2, n2), (p1, n1))
            };
            let w = unit([0, 1, 2].map(|k| thumb[k] - index[k]));
            // The palm faces down (or, across a near-vertical pinch, toward the centre
            // of mass from the side), tilted about the pinch axis.
            let toward = [com[0] - mid[0], com[1] - mid[1], 0.0];
            let facing = if w[2].abs() <= 0.7 {
                [0.0, 0.0, -1.0]
            } else if dot(toward, toward) > 1e-8 {
                unit(toward)
            } else {
                [1.0, 0.0, 0.0]
            };
            let side = unit(cross(w, facing));
            let psi = (rng.uniform() - 0.5) * 80f64.to_radians();
            let m0 = [0, 1, 2].map(|k| psi.cos() * facing[k] + psi.sin() * side[k]);
            // Rotation taking the rest pinch axis to w and the rest palm normal as near
            // to m0 as that allows.
            let frame = |a: [f64; 3], b: [f64; 3]| {
                let b2 = unit([0, 1, 2].map(|k| b[k] - dot(b, a) * a[k]));
                [a, b2, cross(a, b2)]
            };
            let (g, normal) = (self.pinch[level].2, self.basis[1]);
            let (ra, wa) = (frame(g, normal), frame(w, m0));
            let rot: mano::Mat3 = std::array::from_fn(|i| {
                std::array::from_fn(|j| (0..3).map(|k| wa[k][i] * ra[k][j]).sum())
            });
            let q = mat_vec(&rot, self.pinch[level].0);
            let palm = [0, 1, 2].map(|k| mid[k] - q[k]);
            let (flex, abd) = Self::preshape(GraspType::Precision, level);
            taken.push((mid, axis));
            out.push(Candidate {
                targets: Some([at(thumb, nt, PAD_OFFSET), at(index, ni, PAD_OFFSET)]),
                kind: GraspType::Precision,
                dir: mat_vec(&rot, normal).map(|x| -x),
                rot,
                transl: self.reach.transl_for(&rot, palm),
                flex,
                abd,
            });
        }
        out
    }

    /// Hand parameters `[B, 51]` from the optimisation variables `[B, 36]`.
    fn decode(&self, u: &Tensor, t0: &Tensor, r0: &Tensor) -> Tensor {
        let b = u.size()[0];
        let transl = t0 + u.narrow(1, 0, 3) * 0.01;
        let orient = r0 + u.narrow(1, 3, 3) * 0.2;
        let ang = &self.lo + u.narrow(1, 6, 30).sigmoid() * &self.span;
        let (flex, abd) = (ang.narrow(1, 0, 15), ang.narrow(1, 15, 15));
        let hp = (flex.unsqueeze(-1) * &self.flex_axes + abd.unsqueeze(-1) * &self.abd_axes)
            .reshape([b, 45]);
        Tensor::cat(&[transl, orient, hp], 1)
    }

    fn forward(layer: &HandLayer, p: &Tensor) -> Result<mano::HandOutput, SynthError> {
        Ok(layer.forward_pose(p)?)
    }

    /// Unit outward normals of the grid SDF at points `[B, K, 3]` (central differences,
    /// differentiable in the points).
    fn normals(&self, grid: &sdf::GridSdf, p: &Tensor) -> Result<Tensor, SynthError> {
        let (b, k) = (p.size()[0], p.size()[1]);
        let h = self.cfg.grid.cell;
        let mut g = Vec::new();
        for axis in 0..3 {
            let mut e = [0f32; 3];
            e[axis] = h as f32;
            let e = Tensor::from_slice(&e).view([1, 1, 3]);
            let at = |q: Tensor| -> Result<Tensor, SynthError> {
                Ok(grid.lookup(&q.reshape([1, -1, 3]))?.reshape([b, k]))
            };
            g.push((at(p + &e)? - at(p - &e)?) / (2.0 * h));
        }
        let g = Tensor::stack(&g, -1);
        Ok(&g / (g.square().sum_dim_intlist(&[-1i64][..], true, Kind::Float) + 1e-12).sqrt())
    }

    /// Optimises the candidates as one batch; returns their poses.
    fn optimise(
        &self,
        cands: &[Candidate],
        grid: &sdf::GridSdf,
    ) -> Result<Vec<Pose51>, SynthError> {
        let s = &self.cfg.synth;
        let b = cands.len() as i64;
        let f = |v: Vec<f64>, w: i64| Tensor::from_slice(&v).view([b, w]).to_kind(Kind::Float);
        let t0 = f(cands.iter().flat_map(|c| c.transl).collect(), 3);
        let r0 = f(
            cands.iter().flat_map(|c| mano::axis_angle(c.rot)).collect(),
            3,
        );
        let ranges = mano::joint_ranges();
        let logit = |x: f64, r: [f64; 2]| {
            let q = ((x - r[0]) / (r[1] - r[0])).clamp(1e-3, 1.0 - 1e-3);
            (q / (1.0 - q)).ln()
        };
        let init: Vec<f64> = cands
            .iter()
            .flat_map(|c| {
                let mut v = vec![0.0; 36];
                for j in 0..15 {
                    v[6 + j] = logit(c.flex[j], ranges[j].flexion);
                    v[21 + j] = logit(c.abd[j], ranges[j].abduction);
                }
                v
            })
            .collect();
        let mut u = f(init, 36);
        // Which contact regions each candidate attracts.
        let mut mask = vec![0f64; cands.len() * self.regions.len()];
        for (i, c) in cands.iter().enumerate() {
            for &r in Self::regions_of(c.kind) {
                mask[i * self.regions.len() + r] = 1.0;
            }
        }
        let mask = f(mask, self.regions.len() as i64);
        // Antipodal candidates: the thumb and index pads are drawn to their points.
        let nr = self.regions.len();
        let mut tmask = vec![0f64; cands.len() * nr];
        let mut tpts = vec![0f64; cands.len() * 6];
        for (i, c) in cands.iter().enumerate() {
            if let Some(t) = c.targets {
                tmask[i * nr + THUMB] = 1.0;
                tmask[i * nr + INDEX] = 1.0;
                tpts[i * 6..i * 6 + 3].copy_from_slice(&t[0]);
                tpts[i * 6 + 3..i * 6 + 6].copy_from_slice(&t[1]);
            }
        }
        let tmask = f(tmask, nr as i64);
        let tpts = f(tpts, 6).view([b, 2, 3]);
        let of_kind = |k: GraspType| {
            f(
                cands
                    .iter()
                    .map(|c| f64::from(u8::from(c.kind == k)))
                    .collect(),
                1,
            )
            .view([b])
        };
        let (precision, lateral) = (of_kind(GraspType::Precision), of_kind(GraspType::Lateral));
        let regions: Vec<Tensor> = self
            .regions
            .iter()
            .map(|r| Tensor::from_slice(&r.iter().map(|&x| i64::from(x)).collect::<Vec<_>>()))
            .collect();
        let pads = self.pads.each_ref().map(|p| Tensor::from_slice(p));
        let mut adam = tensors::Adam::new(&u, s.lr);
        let all = Tensor::ones([b], (Kind::Bool, Device::Cpu));
        let w = s.weights;
        for _ in 0..s.iterations {
            let p = u.detach().set_requires_grad(true);
            let pose = self.decode(&p, &t0, &r0);
            let out = Self::forward(&self.fast, &pose)?;
            let v = &out.vertices; // [B, V, 3]
            let d = grid.lookup(&v.reshape([1, -1, 3]))?.reshape([b, -1]) * 1000.0;
            let pen = relu_sum(&-&d);
            let near: Vec<(Tensor, Tensor)> = regions
                .iter()
                .map(|r| d.index_select(1, r).min_dim(1, false))
                .collect();
            let att: Vec<Tensor> = near.iter().map(|(m, _)| m.abs()).collect();
            // Opposition (precision grasps): the surface normals under the thumb and
            // under the index / middle tips should face each other.
            let contact = |r: usize| {
                let pts = v.index_select(1, &regions[r]);
                let idx = near[r].1.view([b, 1, 1]).expand([b, 1, 3], false);
                pts.gather(1, &idx, false).view([b, 3])
            };
            // Thumb, index, middle tips and the index's radial side: [B, 4, 3].
            let tips = Tensor::stack(
                &[
                    contact(THUMB),
                    contact(INDEX),
                    contact(MIDDLE),
                    contact(INDEX_SIDE),
                ],
                1,
            );
            let normal = self.normals(grid, &tips)?;
            // Antipodal pinch: each pinching contact's outward normal points away from
            // its partner along the line between them (inside a friction cone), so the
            // squeeze presses the object between them instead of off one side.
            let axis = |k: i64| {
                let e = tips.select(1, k) - tips.select(1, 0);
                &e / (e.square().sum_dim_intlist(&[-1i64][..], true, Kind::Float) + 1e-12).sqrt()
            };
            let dotk =
                |a: &Tensor, b: &Tensor| (a * b).sum_dim_intlist(&[-1i64][..], false, Kind::Float);
            let pair = |k: i64| {
                let e = axis(k);
                (-dotk(&normal.select(1, 0), &e) - OPP).neg().relu()
                    + (dotk(&normal.select(1, k), &e) - OPP).neg().relu()
            };
            let opp = (pair(1) + pair(2)) * &precision + pair(3) * &lateral;
            // Distance (mm) from each targeted pad's centroid to its point.
            let to_target = |pad: &Tensor, k: i64| {
                let c = v
                    .index_select(1, pad)
                    .mean_dim(&[1i64][..], false, Kind::Float);
                let d = (c - tpts.select(1, k)).square().sum_dim_intlist(
                    &[-1i64][..],
                    false,
                    Kind::Float,
                );
                (d + 1e-12).sqrt() * 1000.0
            };
            let mut att = Tensor::stack(&att, 1);
            let zeros = Tensor::zeros([b], (Kind::Float, Device::Cpu));
            let tgt: Vec<Tensor> = (0..nr)
                .map(|r| match r {
                    THUMB => to_target(&pads[0], 0),
                    INDEX => to_target(&pads[1], 1),
                    _ => zeros.shallow_clone(),
                })
                .collect();
            att = &att * (1.0 - &tmask) + Tensor::stack(&tgt, 1) * &tmask;
            let att = (att * &mask).sum_dim_intlist(&[1i64][..], false, Kind::Float);
            let z = v.select(2, 2) * 1000.0;
            let table = relu_sum(&(-(z - s.table_clearance * 1000.0)));
            let abd = p.narrow(1, 21, 15);
            let ang = &self.lo.narrow(0, 15, 15) + abd.sigmoid() * &self.span.narrow(0, 15, 15);
            let prior = ang
                .square()
                .sum_dim_intlist(&[1i64][..], false, Kind::Float);
            let cost = pen * w[0] + att * w[1] + table * w[2] + prior * w[3] + opp * w[4];
            cost.sum(Kind::Float).backward();
            let g = p.grad().nan_to_num(0.0, 0.0, 0.0);
            u = adam.step(&u, &g, &all);
        }
        let pose = self.decode(&u, &t0, &r0).to_kind(Kind::Double);
        let flat: Vec<f64> = Vec::try_from(pose.flatten(0, -1))?;
        Ok(flat
            .chunks(DIM)
            .map(|c| std::array::from_fn(|k| c[k]))
            .collect())
    }

    /// Measures grasps on an object the way the benchmark does: GPV, contact (CR's test)
    /// and depth of the pose itself, and the lift test after the ground-truth reach
    /// ([`motion::Reach::approach`]) from `start` to it. `cases`: (start, grasp) pairs.
    pub fn evaluate(
        &self,
        mesh: &mesh::TriMesh,
        name: &str,
        cases: &[(Pose51, Pose51)],
    ) -> Result<Vec<GraspQuality>, SynthError> {
        let ctx = ObjectContext::new(mesh, name, self.cfg)?;
        let centre = benchmark::objects::bbox_centre(mesh);
        let approaches = cases
            .iter()
            .map(|(start, pose)| {
                self.judge.pose_one(&self.reach.approach(
                    start,
                    pose,
                    self.cfg.synth.approach_frames,
                    centre,
                ))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(self.judge.grasps(&ctx, &approaches)?)
    }

    /// Start poses and ground-truth approaches for this synthesiser's hand.
    pub fn reach(&self) -> &motion::Reach<'a> {
        &self.reach
    }

    /// Whether a start pose leaves room: every vertex above the table's clearance and at
    /// least 1 cm from the object (exact).
    fn clear_start(&self, ctx: &ObjectContext, pose: &Pose51) -> bool {
        let Ok(p) = self.judge.pose_one(&[*pose]) else {
            return false;
        };
        let v = p.last();
        v.iter().all(|x| x[2] >= self.cfg.synth.table_clearance)
            && ctx.exact.distance_many(v).iter().all(|d| *d >= 0.01)
    }

    /// Which round ([`tpgp_config::SynthConfig::rounds`]) each candidate belongs to: the
    /// j-th of its kind (power/precision, lateral, from above, antipodal) goes to round
    /// j mod `rounds`, so that every round holds a share of every kind, its elevations
    /// and rolls spread as in the whole set.
    fn rounds_of(&self, count: usize) -> Vec<usize> {
        let s = &self.cfg.synth;
        let starts = [
            0,
            s.candidates_per_object,
            s.candidates_per_object + s.lateral_candidates,
            s.candidates_per_object + s.lateral_candidates + s.top_candidates,
        ];
        (0..count)
            .map(|i| {
                let group = starts.iter().rposition(|&g| i >= g).unwrap_or(0);
                (i - starts[group]) % s.rounds.max(1)
            })
            .collect()
    }

    /// Synthesises grasps of one object: the candidates optimised and checked round by
    /// round ([`tpgp_config::SynthConfig::rounds`]), stopping after the round in which
    /// `enough` grasps have been accepted (0: every round); the accepted ones in round
    /// order, candidate order within a round. An object still short of
    /// [`tpgp_config::SynthConfig::min_grasps`] then gets up to
    /// [`tpgp_config::SynthConfig::redraws`] fresh candidate sets ([`redraw_seed`]),
    /// each in its rounds, until a round reaches `min_grasps`. `candidates` counts those
    /// tried.
    pub fn object(
        &self,
        obj: &Object,
        seed: u64,
        enough: usize,
    ) -> Result<ObjectReport, SynthError> {
        let clock = Instant::now();
        let mut phases = [0.0; 5];
        let mut lap = Instant::now();
        let mut mark = |k: usize| {
            phases[k] += lap.elapsed().as_secs_f64();
            lap = Instant::now();
        };
        let ctx = ObjectContext::new(&obj.mesh, &obj.name, self.cfg)?;
        let grid_data =
            sdf::grid::planner_grid(&obj.mesh, &obj.name, &self.cfg.grid, self.cache.as_deref())?;
        let grid = sdf::GridSdf::new(&[&grid_data], Device::Cpu, Kind::Float)?;
        let s = &self.cfg.synth;
        let mut out = RoundOutcome::default();
        let mut tried = 0;
        'draws: for draw in 0..=s.redraws {
            // The first set is drawn from the run's seed; a short object's further sets
            // from seeds derived from it.
            let stop = if draw == 0 {
                enough
            } else if out.accepted.len() < s.min_grasps {
                s.min_grasps
            } else {
                break;
            };
            let seed = redraw_seed(seed, draw);
            let cands = self.candidates(obj, &ctx.exact, seed);
            let round_of = self.rounds_of(cands.len());
            mark(0);
            for r in 0..s.rounds.max(1) {
                let ids: Vec<usize> = (0..cands.len()).filter(|&i| round_of[i] == r).collect();
                if ids.is_empty() {
                    continue;
                }
                self.round(obj, seed, &ctx, &grid, &cands, &ids, &mut mark, &mut out)?;
                tried += ids.len();
                if stop > 0 && out.accepted.len() >= stop {
                    break 'draws;
                }
            }
        }
        Ok(ObjectReport {
            object: obj.name.clone(),
            candidates: tried,
            plausible: out.plausible,
            accepted: out.accepted,
            rejected: out.rejected,
            seconds: clock.elapsed().as_secs_f64(),
            phases,
        })
    }

    /// One round of [`Self::object`]: candidates `ids` of `cands` optimised as one batch,
    /// checked, and lift-tested along their approaches; the results added to `out`.
    #[allow(clippy::too_many_arguments)]
    fn round(
        &self,
        obj: &Object,
        seed: u64,
        ctx: &ObjectContext,
        grid: &sdf::GridSdf,
        cands: &[Candidate],
        ids: &[usize],
        mark: &mut impl FnMut(usize),
        out: &mut RoundOutcome,
    ) -> Result<(), SynthError> {
        let oerr = |message: String| SynthError::Object {
            object: obj.name.clone(),
            message,
        };
        let batch: Vec<Candidate> = ids.iter().map(|&i| cands[i]).collect();
        let poses = self.optimise(&batch, grid)?;
        mark(1);
        let verts = self.judge.pose_one(&poses)?.vertices;
        let s = &self.cfg.synth;
        let centre = obj.centre();

        // Geometric checks first (cheap), physics only for the survivors. (The closures
        // see plain data only: tensors cannot cross threads.)
        let (regions, scorer) = (&self.regions, self.judge.scorer());
        let checked: Vec<Result<(f64, f64, GraspType), String>> = verts
            .par_iter()
            .map(|v| {
                if v.iter().flatten().any(|x| !x.is_finite()) {
                    return Err("non-finite pose".to_owned());
                }
                let d = ctx.exact.distance_many(v);
                let depth = (-d.iter().copied().fold(f64::INFINITY, f64::min)).max(0.0);
                if depth > s.max_depth {
                    return Err("penetration too deep".into());
                }
                let touches: Vec<bool> = regions
                    .iter()
                    .map(|r| {
                        r.iter()
                            .map(|&i| d[i as usize])
                            .fold(f64::INFINITY, f64::min)
                            <= s.contact_distance
                    })
                    .collect();
                // Opposition at least: the thumb and the index or middle tip, or the
                // index's side. What else touches decides the grasp's type, whatever the
                // candidate aimed for.
                if !touches[THUMB] {
                    return Err("no contact: thumb".into());
                }
                let tip = touches[INDEX] || touches[MIDDLE];
                if !(tip || touches[INDEX_SIDE]) {
                    return Err("no contact: index or middle".into());
                }
                let kind = if touches[PALM] {
                    GraspType::Power
                } else if tip {
                    GraspType::Precision
                } else {
                    GraspType::Lateral
                };
                if v.iter().any(|p| p[2] < 0.0) {
                    return Err("below the table".into());
                }
                let gpv = scorer.gpv_cm3(ctx, v);
                if gpv > s.max_gpv_cm3 {
                    return Err("GPV too large".into());
                }
                Ok((gpv, depth, kind))
            })
            .collect();
        let mut survivors = Vec::new();
        for (j, r) in checked.into_iter().enumerate() {
            match r {
                Ok(m) => survivors.push((j, m)),
                Err(why) => {
                    *out.rejected
                        .entry(format!("{}: {why}", batch[j].kind.name()))
                        .or_insert(0) += 1
                }
            }
        }
        mark(2);
        // The ground-truth approach of each survivor, then the lift test along it. The
        // start's draw depends on the candidate's index in the whole set, not on its
        // round.
        let mut plans = Vec::new();
        for &(j, _) in &survivors {
            let mut rng = util::SplitMix(
                seed ^ util::hash_str(&obj.name).rotate_left(13)
                    ^ (ids[j] as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let start = self
                .reach
                .start(&poses[j], centre, &self.cfg.data, &mut rng, |p| {
                    self.clear_start(ctx, p)
                });
            let app = self
                .reach
                .approach(&start, &poses[j], s.approach_frames, centre);
            let posed = self.judge.pose_one(&app)?;
            plans.push((start, app, posed));
        }
        mark(3);
        ctx.shape()?;
        let lifts: Vec<Result<_, judge::JudgeError>> = plans
            .par_iter()
            .map(|(_, _, posed)| scorer.lift(ctx, posed))
            .collect();
        mark(4);
        for ((&(j, (gpv, depth, kind)), (start, app, _)), lift) in
            survivors.iter().zip(plans).zip(lifts)
        {
            out.plausible.push(poses[j]);
            let lift = lift.map_err(|e| oerr(format!("lift test: {e}")))?;
            if !lift.success {
                *out.rejected
                    .entry(format!("{}: lift {:?}", kind.name(), lift.outcome))
                    .or_insert(0) += 1;
                continue;
            }
            out.accepted.push(Grasp {
                kind,
                pose: poses[j],
                approach_dir: batch[j].dir,
                start,
                approach: app,
                gpv_cm3: gpv,
                max_depth_mm: depth * 1000.0,
                lift_cm: lift.height_gain_cm,
            });
        }
        Ok(())
    }
}

/// The seed of an object's `draw`-th candidate set: the run's seed for the first (0),
/// then seeds derived from it, so that a redraw's candidates and starts are new draws,
/// not those of another run's seed.
pub fn redraw_seed(seed: u64, draw: usize) -> u64 {
    if draw == 0 {
        seed
    } else {
        util::SplitMix(seed ^ (draw as u64).wrapping_mul(0xD1B5_4A32_D192_ED03)).next_u64()
    }
}

/// What the rounds of one object have found so far.
#[derive(Default)]
struct RoundOutcome {
    accepted: Vec<Grasp>,
    rejected: BTreeMap<String, usize>,
    plausible: Vec<Pose51>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The candidate's pre-shaped hand as a pose (what the optimisation starts from).
    fn pose_of(model: &HandModel, c: &Candidate) -> Pose51 {
        let rf = model.rest_frames();
        let mut p = [0.0; DIM];
        p[..3].copy_from_slice(&c.transl);
        p[3..6].copy_from_slice(&mano::axis_angle(c.rot));
        for j in 0..15 {
            for k in 0..3 {
                p[6 + 3 * j + k] =
                    c.flex[j] * rf[j].flexion_axis[k] + c.abd[j] * rf[j].abduction_axis[k];
            }
        }
        p
    }

    /// The first procedural object of a family (seed 0), with its exact SDF.
    fn first_of(family: &str) -> (Object, sdf::ExactSdf) {
        let obj = benchmark::objects::procedural(0, 1)
            .into_iter()
            .find(|o| o.family == family)
            .unwrap();
        let exact = sdf::ExactSdf::new(&obj.mesh, &obj.name).unwrap();
        (obj, exact)
    }

    #[test]
    fn every_round_takes_a_stratified_share_of_every_kind() {
        let cfg = Config::default();
        let syn = Synthesiser::new(mano::open_hand(), &cfg, None).unwrap();
        let s = &cfg.synth;
        let groups = [
            s.candidates_per_object,
            s.lateral_candidates,
            s.top_candidates,
            s.antipodal_candidates,
        ];
        let total: usize = groups.iter().sum();
        let rounds = syn.rounds_of(total);
        let mut first = 0;
        for g in groups {
            let of_group = &rounds[first..first + g];
            // The j-th of a kind in round j mod 3: 0, 1, 2, 0, 1, 2, …
            for (j, &r) in of_group.iter().enumerate() {
                assert_eq!(r, j % s.rounds, "candidate {j} of the group at {first}");
            }
            first += g;
        }
    }

    #[test]
    fn antipodal_candidates_straddle_a_lying_marker_with_thumb_and_index() {
        let cfg = Config::default();
        let model = mano::open_hand();
        let syn = Synthesiser::new(model, &cfg, None).unwrap();
        let (obj, exact) = first_of("marker");
        let cands = syn.antipodal(&obj, &exact, 0);
        // Midpoints 1.5 cm apart along a marker's length: fewer than asked for.
        assert!(
            (4..=cfg.synth.antipodal_candidates).contains(&cands.len()),
            "{} candidates",
            cands.len()
        );
        let tip = |v: &[[f64; 3]], f: Finger| {
            let r = model.fingertip_vertices(&[f]);
            let mut m = [0.0; 3];
            for &i in &r {
                for k in 0..3 {
                    m[k] += v[i as usize][k] / r.len() as f64;
                }
            }
            m
        };
        for c in &cands {
            assert_eq!(c.kind, GraspType::Precision);
            let posed = syn.judge.pose_one(&[pose_of(model, c)]).unwrap();
            let v = posed.last();
            let (t, i) = (tip(v, Finger::Thumb), tip(v, Finger::Index));
            // The object lies between the tips: their midpoint is inside it, each tip
            // outside, the line between them within about 45° of horizontal, and the
            // palm faces down.
            let mid = [0, 1, 2].map(|k| 0.5 * (t[k] + i[k]));
            assert!(exact.distance(mid) < 0.0, "midpoint {mid:?} outside");
            assert!(exact.distance(t) > 0.0 && exact.distance(i) > 0.0);
            let e = unit([0, 1, 2].map(|k| t[k] - i[k]));
            assert!(e[2].abs() < 0.75, "pinch axis {e:?}");
            let palm = mat_vec(&c.rot, syn.basis[1]);
            assert!(palm[2] < 0.0, "palm normal {palm:?}");
            // The pads are drawn to points on opposite sides, high enough above the
            // table, just outside the surface.
            let [pt, pi] = c.targets.unwrap();
            for p in [pt, pi] {
                let d = exact.distance(p);
                assert!((d - PAD_OFFSET).abs() < 1e-3, "{p:?} is {d} m out");
                assert!(p[2] >= PAD_HEIGHT - PAD_OFFSET, "{p:?} too low");
            }
        }
        // Pairs whose line passes nearest the centre of mass come first: on the marker
        // (centred on the origin, lying along x) the first pinch crosses it within 1 cm
        // of the middle, and the lines get no closer further down the list.
        let com = obj.mesh.volume_centroid().unwrap();
        let off: Vec<f64> = cands
            .iter()
            .map(|c| {
                let [a, b] = c.targets.unwrap();
                let e = unit([0, 1, 2].map(|k| b[k] - a[k]));
                let r = [0, 1, 2].map(|k| com[k] - a[k]);
                let x = cross(r, e);
                dot(x, x).sqrt()
            })
            .collect();
        assert!(off[0] < 0.01, "{off:?}");
        assert!(off.windows(2).all(|w| w[1] >= w[0] - 0.005), "{off:?}");
    }

    #[test]
    fn antipodal_candidates_pinch_a_plates_overhang_from_above_and_below() {
        let cfg = Config::default();
        let syn = Synthesiser::new(mano::open_hand(), &cfg, None).unwrap();
        let (obj, exact) = first_of("plate");
        let outer = obj
            .mesh
            .vertices
            .iter()
            .map(|v| v[0].hypot(v[1]))
            .fold(0.0, f64::max);
        let cands = syn.antipodal(&obj, &exact, 0);
        let vertical: Vec<_> = cands
            .iter()
            .filter(|c| {
                let [a, b] = c.targets.unwrap();
                unit([0, 1, 2].map(|k| b[k] - a[k]))[2].abs() > 0.7
            })
            .collect();
        // Most pairs cross the rim radially (their line passes nearer the centre of
        // mass); some pinch it from above and below.
        assert!(!vertical.is_empty(), "none of {} vertical", cands.len());
        for c in vertical {
            // One pad above the dish, the other under it, both beyond the foot (half
            // the radius) where the underside stands clear of the table.
            let [a, b] = c.targets.unwrap();
            for p in [a, b] {
                assert!(p[0].hypot(p[1]) > 0.5 * outer, "{p:?} of {outer}");
                assert!(p[2] >= PAD_HEIGHT - PAD_OFFSET, "{p:?} too low");
            }
            // The palm's horizontal part faces the plate's centre (within 60°: the
            // 40° tilt about a pinch axis up to 45° from vertical). Its vertical part
            // is the pre-shape's: the thumb's tip lies in front of the palm.
            let palm = mat_vec(&c.rot, syn.basis[1]);
            let mid = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
            let inward = [-mid[0], -mid[1]].map(|x| x / mid[0].hypot(mid[1]));
            let along = (palm[0] * inward[0] + palm[1] * inward[1]) / palm[0].hypot(palm[1]);
            assert!(along > 0.5, "palm normal {palm:?}, inward {inward:?}");
        }
    }
}
