//! The open hand: an anatomically proportioned adult right hand built entirely in code,
//! with MANO's joint tree and ordering, so that anyone can run the pipeline without the
//! licensed MANO model.
//!
//! How it is made (deterministic, no randomness, no downloaded asset):
//! 1. A skeleton in centimetres (converted to metres at the end): wrist at the origin,
//!    fingers along +x, the palm facing −y, the thumb on the −z side. Bone lengths and
//!    radii follow adult anthropometry (wrist to middle tip 18.5 cm, palm 8.4 cm wide, as `tpgp hand info` reports).
//! 2. An implicit surface: tapered capsules with a flattened (elliptic) cross-section
//!    for every phalanx, the four metacarpals, the wrist, the thenar and hypothenar pads;
//!    the palm parts are joined with a smooth minimum, each finger is blended into the
//!    palm on its own (so neighbouring fingers never web together), fingers are unioned.
//! 3. Polygonised with surface nets on a 1.25 mm grid and simplified with meshoptimizer
//!    to ~1300 vertices (skinning weights steer where detail stays): a closed, manifold, outward-oriented genus-0 surface.
//! 4. Skinning weights blend smoothly across each joint (a smoothstep over a band around
//!    the joint plane, wider at the knuckles), with each vertex softly assigned to the
//!    finger whose surface it lies on. The joint regressor reproduces the skeleton's
//!    joints exactly from rings of nearby vertices.
//!
//! Shape space: one basis vector, uniform scaling about the wrist (β₀ = 1 → 10 % larger),
//! padded with zero vectors to MANO's 10 so code written for MANO runs unchanged. No pose
//! blend shapes.

use std::sync::OnceLock;

use crate::{Finger, HAND_POSE_DIM, HandModel, NUM_JOINTS};
use mesh::vec3::normalize;

/// Number of shape coefficients (β) of the open hand; only β₀ (scale) is non-zero.
pub const NUM_BETAS: usize = 10;
/// Grid cell of the polygonisation, cm.
const CELL: f64 = 0.125;
/// Target vertex count after simplification.
const TARGET_VERTICES: usize = 1300;
/// Importance of skinning weights against geometry in the simplification.
const ATTRIBUTE_WEIGHT: f32 = 3.0;

#[cfg(test)]
use mesh::vec3::cross;
use mesh::vec3::{V3, add, dot, norm, scale, sub};

/// Direction from yaw (toward +z, the little-finger side) and pitch (toward +y, the back
/// of the hand), degrees.
fn dir(yaw: f64, pitch: f64) -> V3 {
    let (y, p) = (yaw.to_radians(), pitch.to_radians());
    [p.cos() * y.cos(), p.sin(), p.cos() * y.sin()]
}

/// A capsule whose radius tapers linearly from `ra` at `a` to `rb` at `b`, with an
/// elliptic cross-section: `flat` < 1 shrinks it along the palm normal (y).
#[derive(Debug, Clone, Copy)]
struct Capsule {
    a: V3,
    b: V3,
    ra: f64,
    rb: f64,
    flat: f64,
}

impl Capsule {
    fn new(a: V3, b: V3, ra: f64, rb: f64, flat: f64) -> Self {
        Self { a, b, ra, rb, flat }
    }

    /// Approximate signed distance (exact for round, untapered capsules).
    fn sdf(&self, p: V3) -> f64 {
        let ab = sub(self.b, self.a);
        let t = (dot(sub(p, self.a), ab) / dot(ab, ab)).clamp(0.0, 1.0);
        let c = add(self.a, scale(ab, t));
        let mut d = sub(p, c);
        d[1] /= self.flat;
        (norm(d) - (self.ra + (self.rb - self.ra) * t)) * self.flat
    }
}

/// Polynomial smooth minimum (blend radius `k`).
fn smin(a: f64, b: f64, k: f64) -> f64 {
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    b + (a - b) * h - k * h * (1.0 - h)
}

/// The skeleton in centimetres.
#[derive(Debug, Clone)]
pub(crate) struct Skeleton {
    /// The 16 joints in MANO order.
    pub joints: [V3; NUM_JOINTS],
    /// End of each distal bone's axis (thumb, index, middle, ring, little); the surface
    /// ends one tip radius beyond it.
    pub tips: [V3; 5],
    /// Capsule radius at each joint (wrist: unused) and at each tip.
    pub radius: [f64; NUM_JOINTS],
    pub tip_radius: [f64; 5],
}

struct FingerSpec {
    finger: Finger,
    base: V3,
    /// (yaw, pitch) of each bone, degrees.
    angles: [(f64, f64); 3],
    lengths: [f64; 3],
    radii: [f64; 4],
}

fn finger_specs() -> [FingerSpec; 5] {
    [
        FingerSpec {
            finger: Finger::Thumb,
            base: [2.2, -1.0, -2.0],
            angles: [(-42.0, -10.0), (-32.0, -5.0), (-25.0, 0.0)],
            lengths: [4.0, 3.1, 1.9],
            radii: [1.3, 1.1, 0.98, 0.86],
        },
        FingerSpec {
            finger: Finger::Index,
            base: [8.9, 0.15, -2.45],
            angles: [(-7.0, 0.0); 3],
            lengths: [3.9, 2.3, 1.55],
            radii: [0.92, 0.80, 0.70, 0.64],
        },
        FingerSpec {
            finger: Finger::Middle,
            base: [9.2, 0.25, -0.55],
            angles: [(-1.0, 0.0); 3],
            lengths: [4.3, 2.7, 1.65],
            radii: [0.95, 0.83, 0.72, 0.66],
        },
        FingerSpec {
            finger: Finger::Ring,
            base: [8.8, 0.15, 1.30],
            angles: [(5.0, 0.0); 3],
            lengths: [4.0, 2.6, 1.6],
            radii: [0.88, 0.78, 0.68, 0.62],
        },
        FingerSpec {
            finger: Finger::Little,
            base: [8.0, -0.05, 2.95],
            angles: [(12.0, 0.0); 3],
            lengths: [3.2, 1.9, 1.45],
            radii: [0.78, 0.68, 0.60, 0.55],
        },
    ]
}

pub(crate) fn skeleton() -> Skeleton {
    let mut s = Skeleton {
        joints: [[0.0; 3]; NUM_JOINTS],
        tips: [[0.0; 3]; 5],
        radius: [0.0; NUM_JOINTS],
        tip_radius: [0.0; 5],
    };
    s.radius[0] = 2.4;
    for f in finger_specs() {
        let js = f.finger.joints();
        let mut p = f.base;
        for k in 0..3 {
            s.joints[js[k]] = p;
            s.radius[js[k]] = f.radii[k];
            let (yaw, pitch) = f.angles[k];
            p = add(p, scale(dir(yaw, pitch), f.lengths[k]));
        }
        s.tips[f.finger.tip_slot()] = p;
        s.tip_radius[f.finger.tip_slot()] = f.radii[3];
    }
    s
}

/// The implicit hand: palm parts, and one capsule chain per finger.
struct Implicit {
    palm: Vec<(Capsule, f64)>, // (part, blend radius into what came before)
    fingers: Vec<(Vec<Capsule>, f64)>,
}

impl Implicit {
    fn new(s: &Skeleton) -> Self {
        let mut palm = vec![
            // Forearm stump, closed by its rounded end.
            (
                Capsule::new([-0.9, 0.0, 0.1], [1.2, 0.0, 0.1], 2.1, 2.25, 0.62),
                0.0,
            ),
        ];
        // Metacarpals: wrist → each finger's knuckle, fused into one palm.
        let bases = [
            [1.0, 0.0, -1.5],
            [1.0, 0.0, -0.5],
            [1.0, 0.0, 0.55],
            [1.0, 0.0, 1.5],
        ];
        for (k, f) in [Finger::Index, Finger::Middle, Finger::Ring, Finger::Little]
            .into_iter()
            .enumerate()
        {
            let mcp = s.joints[f.joints()[0]];
            let r = s.radius[f.joints()[0]];
            let a = add(bases[k], [0.0, -0.2, 0.0]);
            palm.push((
                Capsule::new(a, add(mcp, [-0.2, -0.2, 0.0]), 1.25, r * 1.12, 0.95),
                1.6,
            ));
        }
        // Thenar eminence (over the thumb's metacarpal) and hypothenar pad.
        palm.push((
            Capsule::new([1.6, -0.8, -1.4], [4.4, -1.3, -3.3], 1.45, 1.15, 0.85),
            1.3,
        ));
        palm.push((
            Capsule::new([1.5, -0.6, 2.1], [6.6, -0.55, 3.15], 1.15, 0.95, 0.85),
            1.2,
        ));

        let mut fingers = Vec::new();
        for f in Finger::ALL {
            let js = f.joints();
            let mut chain = Vec::new();
            let pts = [
                s.joints[js[0]],
                s.joints[js[1]],
                s.joints[js[2]],
                s.tips[f.tip_slot()],
            ];
            let rs = [
                s.radius[js[0]],
                s.radius[js[1]],
                s.radius[js[2]],
                s.tip_radius[f.tip_slot()],
            ];
            for k in 0..3 {
                chain.push(Capsule::new(pts[k], pts[k + 1], rs[k], rs[k + 1], 0.88));
            }
            let blend = if f == Finger::Thumb { 1.3 } else { 1.0 };
            fingers.push((chain, blend));
        }
        Self { palm, fingers }
    }

    fn palm_sdf(&self, p: V3) -> f64 {
        let mut d = f64::INFINITY;
        for (c, k) in &self.palm {
            let x = c.sdf(p);
            d = if d.is_infinite() { x } else { smin(d, x, *k) };
        }
        d
    }

    fn sdf(&self, p: V3) -> f64 {
        let palm = self.palm_sdf(p);
        let mut d = palm;
        for (chain, k) in &self.fingers {
            let f = imp_chain(chain, p);
            d = d.min(smin(palm, f, *k));
        }
        d
    }

    fn bounds(&self) -> (V3, V3) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let caps = self
            .palm
            .iter()
            .map(|(c, _)| c)
            .chain(self.fingers.iter().flat_map(|(c, _)| c));
        for c in caps {
            let r = c.ra.max(c.rb);
            for p in [c.a, c.b] {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k] - r);
                    hi[k] = hi[k].max(p[k] + r);
                }
            }
        }
        (lo, hi)
    }
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Skinning weights `V × 16`.
fn skin(vertices: &[V3], s: &Skeleton, imp: &Implicit) -> Vec<f64> {
    // Soft assignment to the palm or a finger: Gaussian in the distance to each part's
    // own surface, relative to the nearest part (so it never underflows).
    const TAU: f64 = 0.08;
    let mut out = vec![0.0; vertices.len() * NUM_JOINTS];
    for (vi, &p) in vertices.iter().enumerate() {
        let row = &mut out[vi * NUM_JOINTS..(vi + 1) * NUM_JOINTS];
        let palm_gap = imp.palm_sdf(p).max(0.0);
        let gaps: Vec<f64> = imp
            .fingers
            .iter()
            .map(|(c, _)| imp_chain(c, p).max(0.0))
            .collect();
        let min_gap = gaps.iter().copied().fold(palm_gap, f64::min);
        let aff = |g: f64| (-0.5 * (g * g - min_gap * min_gap) / (TAU * TAU)).exp();
        let c_palm = aff(palm_gap);
        row[0] += c_palm;
        let mut total = c_palm;
        for (f, &gap) in Finger::ALL.iter().zip(&gaps) {
            let c = aff(gap);
            if c < 1e-9 {
                continue;
            }
            total += c;
            let js = f.joints();
            let pts = [
                s.joints[js[0]],
                s.joints[js[1]],
                s.joints[js[2]],
                s.tips[f.tip_slot()],
            ];
            // s_k: how far p is past joint k's plane, blended over ±w (wider at the knuckle).
            let mut past = [0.0; 3];
            for k in 0..3 {
                let out_dir = normalize(sub(pts[k + 1], pts[k]));
                let in_dir = if k == 0 {
                    out_dir
                } else {
                    normalize(sub(pts[k], pts[k - 1]))
                };
                let axis = normalize(add(in_dir, out_dir));
                let w = match (k, *f) {
                    (0, Finger::Thumb) => 1.6,
                    (0, _) => 1.1,
                    // At least one ring of the ~6 mm mesh falls inside every band.
                    _ => 0.75,
                };
                past[k] = smoothstep((dot(sub(p, pts[k]), axis) + w) / (2.0 * w));
            }
            row[0] += c * (1.0 - past[0]);
            row[js[0]] += c * past[0] * (1.0 - past[1]);
            row[js[1]] += c * past[1] * (1.0 - past[2]);
            row[js[2]] += c * past[2];
        }
        // Normalise, drop negligible influences (as MANO's weights are sparse), renormalise.
        for w in row.iter_mut() {
            *w /= total;
            if *w < 1e-3 {
                *w = 0.0;
            }
        }
        let sum: f64 = row.iter().sum();
        for w in row.iter_mut() {
            *w /= sum;
        }
    }
    out
}

/// Signed distance to one finger's capsule chain.
fn imp_chain(chain: &[Capsule], p: V3) -> f64 {
    chain[1..]
        .iter()
        .fold(chain[0].sdf(p), |a, c| smin(a, c.sdf(p), 0.25))
}

/// A joint regressor `16 × V` with J_regressor · v = the skeleton's joints exactly: for
/// each joint, the minimum-norm deviation from uniform weights over a ring of nearby
/// vertices subject to Σw = 1 and Σw·v = joint.
fn regressor(vertices: &[V3], weights: &[f64], s: &Skeleton) -> Vec<f64> {
    let n = vertices.len();
    let mut out = vec![0.0; NUM_JOINTS * n];
    for j in 0..NUM_JOINTS {
        let jp = s.joints[j];
        // Candidate vertices: carrying weight of this joint or its parent, near the joint.
        let mut cand: Vec<(usize, f64)> = (0..n)
            .map(|i| (i, norm(sub(vertices[i], jp))))
            .filter(|&(i, _)| {
                let w = &weights[i * NUM_JOINTS..(i + 1) * NUM_JOINTS];
                let parent = crate::HandModel::parent(j).unwrap_or(0);
                j == 0 || w[j] + w[parent] > 0.2
            })
            .collect();
        cand.sort_by(|a, b| a.1.total_cmp(&b.1));
        cand.truncate(24);
        let idx: Vec<usize> = cand.iter().map(|c| c.0).collect();
        let k = idx.len();
        let w0 = 1.0 / k as f64;
        // A: 4 × k rows [x; y; z; 1]; b = [joint; 1]. w = w0 + Aᵀ (A Aᵀ)⁻¹ (b − A w0).
        let a: Vec<[f64; 4]> = idx
            .iter()
            .map(|&i| [vertices[i][0], vertices[i][1], vertices[i][2], 1.0])
            .collect();
        let mut aat = [[0.0; 4]; 4];
        let mut r = [jp[0], jp[1], jp[2], 1.0];
        for col in &a {
            for x in 0..4 {
                r[x] -= col[x] * w0;
                for y in 0..4 {
                    aat[x][y] += col[x] * col[y];
                }
            }
        }
        let lam = solve4(aat, r);
        for (c, &i) in a.iter().zip(&idx) {
            out[j * n + i] = w0 + (0..4).map(|x| c[x] * lam[x]).sum::<f64>();
        }
    }
    out
}

/// Solves a symmetric positive-definite 4 × 4 system by Gaussian elimination with pivoting.
fn solve4(mut m: [[f64; 4]; 4], mut b: [f64; 4]) -> [f64; 4] {
    for c in 0..4 {
        let p = (c..4)
            .max_by(|&x, &y| m[x][c].abs().total_cmp(&m[y][c].abs()))
            .unwrap_or(c);
        m.swap(c, p);
        b.swap(c, p);
        for r in 0..4 {
            if r != c && m[c][c] != 0.0 {
                let f = m[r][c] / m[c][c];
                for k in 0..4 {
                    m[r][k] -= f * m[c][k];
                }
                b[r] -= f * b[c];
            }
        }
    }
    [0, 1, 2, 3].map(|i| if m[i][i] != 0.0 { b[i] / m[i][i] } else { 0.0 })
}

/// Fingertip vertices: per finger, the vertex furthest along its distal bone among
/// those the distal joint carries most.
fn tip_ids(vertices: &[V3], weights: &[f64], s: &Skeleton) -> [u32; 5] {
    Finger::ALL.map(|f| {
        let dj = f.joints()[2];
        let base = s.joints[dj];
        let d = normalize(sub(s.tips[f.tip_slot()], base));
        let mut best = (f64::NEG_INFINITY, 0u32);
        for (i, &v) in vertices.iter().enumerate() {
            if weights[i * NUM_JOINTS + dj] > 0.5 {
                let t = dot(sub(v, base), d);
                if t > best.0 {
                    best = (t, i as u32);
                }
            }
        }
        best.1
    })
}

/// Builds the open hand afresh (what [`open_hand`] caches).
pub fn build() -> HandModel {
    let s = skeleton();
    let imp = Implicit::new(&s);
    let (lo, hi) = imp.bounds();
    let dense = mesh::implicit::polygonise(|p| imp.sdf(p), lo, hi, CELL);
    let dense_weights: Vec<f32> = skin(&dense.vertices, &s, &imp)
        .iter()
        .map(|&w| w as f32)
        .collect();
    // Skinning weights ride along as attributes, so edges stay short where weights
    // change (across the joints) and long where they do not.
    let attrs = mesh::implicit::Attributes {
        values: &dense_weights,
        stride: NUM_JOINTS,
        weight: ATTRIBUTE_WEIGHT,
    };
    let mesh = mesh::implicit::simplify(&dense, TARGET_VERTICES, Some(attrs));
    let weights = skin(&mesh.vertices, &s, &imp);
    let j_regressor = regressor(&mesh.vertices, &weights, &s);
    let tip_ids = tip_ids(&mesh.vertices, &weights, &s);
    const M: f64 = 0.01; // cm → m
    let v_template: Vec<V3> = mesh.vertices.iter().map(|v| scale(*v, M)).collect();
    // β₀: uniform scaling about the wrist joint (the origin), 10 % per unit.
    let mut shapedirs = vec![0.0; v_template.len() * 3 * NUM_BETAS];
    for (i, v) in v_template.iter().enumerate() {
        for c in 0..3 {
            shapedirs[(i * 3 + c) * NUM_BETAS] = 0.1 * v[c];
        }
    }
    HandModel {
        name: "open-hand".into(),
        v_template,
        faces: mesh.faces,
        weights,
        j_regressor,
        shapedirs,
        num_betas: NUM_BETAS,
        posedirs: None,
        hands_components: None,
        hands_mean: [0.0; HAND_POSE_DIM],
        tip_ids,
        wrist_ring: Vec::new(),
    }
}

/// The open hand (built once per process, ~0.1 s, then shared).
pub fn open_hand() -> &'static HandModel {
    static HAND: OnceLock<HandModel> = OnceLock::new();
    HAND.get_or_init(build)
}

/// The skeleton's joints in metres (what the regressor reproduces), for tests.
pub fn skeleton_joints() -> [[f64; 3]; NUM_JOINTS] {
    skeleton().joints.map(|j| scale(j, 0.01))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flexion_axis_helper_matches_cross_convention() {
        // The skeleton puts the palm on −y: (index − wrist) × (little − wrist) must agree.
        let s = skeleton();
        let n = cross(sub(s.joints[1], s.joints[0]), sub(s.joints[7], s.joints[0]));
        assert!(n[1] < 0.0, "{n:?}");
    }

    #[test]
    fn solve4_solves() {
        let m = [
            [4.0, 1.0, 0.0, 0.5],
            [1.0, 3.0, 0.2, 0.0],
            [0.0, 0.2, 2.0, 0.1],
            [0.5, 0.0, 0.1, 1.0],
        ];
        let x = [1.0, -2.0, 0.5, 3.0];
        let b = [0, 1, 2, 3].map(|r| (0..4).map(|c| m[r][c] * x[c]).sum::<f64>());
        let y = solve4(m, b);
        for k in 0..4 {
            assert!((y[k] - x[k]).abs() < 1e-12);
        }
    }
}
