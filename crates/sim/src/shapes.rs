//! Collision shapes: the object by convex decomposition, the hand by link hulls.

use rapier3d::parry::transformation::vhacd::VHACDParameters;
use rapier3d::prelude::*;

use crate::SimError;
use mesh::TriMesh;

/// An object's collision shape (a compound of convex parts, or one hull when convex).
#[derive(Clone)]
pub struct ObjectShape {
    pub shape: SharedShape,
    /// Number of convex parts.
    pub parts: usize,
}

impl ObjectShape {
    /// V-HACD decomposition with exact part hulls (`convex_hull_approximation: false`;
    /// the approximation makes slivers that rock). A convex mesh — its volume within
    /// 1 % of its hull's — becomes a single hull.
    pub fn new(m: &TriMesh, name: &str) -> Result<Self, SimError> {
        if m.faces.is_empty() || m.vertices.iter().flatten().any(|x| !x.is_finite()) {
            return Err(SimError::Input(format!("{name}: no usable triangles")));
        }
        let pts: Vec<Vector> = m
            .vertices
            .iter()
            .map(|p| Vector::new(p[0] as f32, p[1] as f32, p[2] as f32))
            .collect();
        let hull = SharedShape::convex_hull(&pts)
            .ok_or_else(|| SimError::Input(format!("{name}: degenerate (flat) mesh")))?;
        let hull_volume = f64::from(hull.mass_properties(1.0).mass());
        if m.signed_volume() >= 0.99 * hull_volume {
            return Ok(Self {
                shape: hull,
                parts: 1,
            });
        }
        let params = VHACDParameters {
            convex_hull_approximation: false,
            resolution: 64,
            concavity: 0.005,
            max_convex_hulls: 32,
            ..VHACDParameters::default()
        };
        let shape = SharedShape::convex_decomposition_with_params(&pts, &m.faces, &params);
        let parts = shape.as_compound().map_or(1, |c| c.shapes().len());
        Ok(Self { shape, parts })
    }
}

/// Convex pieces the palm is split into: one hull would fill its cupped palmar side and
/// reach several millimetres into whatever the palm touches.
pub const PALM_PIECES: usize = 8;

/// Vertex indices of each convex piece of the hand, with its joint: vertex i belongs to
/// the joint carrying its largest skinning weight ([`mano::HandModel::dominant_joints`]);
/// the palm's vertices are further split into [`PALM_PIECES`] by k-means on the rest
/// positions (farthest-point start, deterministic). Pieces with fewer than 4 vertices
/// (no hull) are dropped.
pub fn link_pieces(model: &mano::HandModel) -> Vec<(usize, Vec<usize>)> {
    let mut links = vec![Vec::new(); mano::NUM_JOINTS];
    for (i, j) in model.dominant_joints().into_iter().enumerate() {
        links[j].push(i);
    }
    let mut out = Vec::new();
    for (j, idx) in links.into_iter().enumerate() {
        if j == 0 && idx.len() >= 4 * PALM_PIECES {
            out.extend(
                kmeans(&model.v_template, &idx, PALM_PIECES)
                    .into_iter()
                    .map(|c| (0, c)),
            );
        } else {
            out.push((j, idx));
        }
    }
    out.retain(|(_, c)| c.len() >= 4);
    out
}

fn d2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum()
}

/// `k` clusters of the points `idx` of `v` (10 Lloyd iterations).
fn kmeans(v: &[[f64; 3]], idx: &[usize], k: usize) -> Vec<Vec<usize>> {
    let mut centres = vec![v[idx[0]]];
    while centres.len() < k {
        let far = idx
            .iter()
            .map(|&i| {
                let d = centres
                    .iter()
                    .map(|c| d2(v[i], *c))
                    .fold(f64::INFINITY, f64::min);
                (d, i)
            })
            .fold(
                (f64::NEG_INFINITY, idx[0]),
                |a, b| if b.0 > a.0 { b } else { a },
            );
        centres.push(v[far.1]);
    }
    let mut groups = vec![Vec::new(); k];
    for _ in 0..10 {
        groups = vec![Vec::new(); k];
        for &i in idx {
            let best = (0..k)
                .min_by(|&a, &b| d2(v[i], centres[a]).total_cmp(&d2(v[i], centres[b])))
                .unwrap_or(0);
            groups[best].push(i);
        }
        for (c, g) in centres.iter_mut().zip(&groups) {
            if !g.is_empty() {
                *c = [0, 1, 2].map(|a| g.iter().map(|&i| v[i][a]).sum::<f64>() / g.len() as f64);
            }
        }
    }
    groups
}

/// Point sets of the hand's convex pieces ([`link_pieces`]) at `vertices` (the rest or
/// a posed hand), with their joint; a joint may have several.
pub fn link_points(model: &mano::HandModel, vertices: &[[f64; 3]]) -> Vec<(usize, Vec<[f64; 3]>)> {
    link_pieces(model)
        .into_iter()
        .map(|(j, c)| (j, c.into_iter().map(|i| vertices[i]).collect()))
        .collect()
}

/// Point sets of the hand's convex pieces for a posed hand (see [`link_points`]).
pub fn hand_link_hulls(model: &mano::HandModel, posed: &[[f64; 3]]) -> Vec<Vec<[f64; 3]>> {
    link_points(model, posed)
        .into_iter()
        .map(|(_, l)| l)
        .collect()
}
