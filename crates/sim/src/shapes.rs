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

/// Point sets of the hand's rigid links, with their joint: vertex i belongs to the joint
/// carrying its largest skinning weight ([`mano::HandModel::dominant_joints`]). Links
/// with fewer than 4 points (no hull) are dropped.
pub fn link_points(model: &mano::HandModel, vertices: &[[f64; 3]]) -> Vec<(usize, Vec<[f64; 3]>)> {
    let mut links = vec![Vec::new(); mano::NUM_JOINTS];
    for (j, p) in model.dominant_joints().into_iter().zip(vertices) {
        links[j].push(*p);
    }
    links
        .into_iter()
        .enumerate()
        .filter(|(_, l)| l.len() >= 4)
        .collect()
}

/// Point sets of the hand's rigid links for a posed hand (see [`link_points`]).
pub fn hand_link_hulls(model: &mano::HandModel, posed: &[[f64; 3]]) -> Vec<Vec<[f64; 3]>> {
    link_points(model, posed)
        .into_iter()
        .map(|(_, l)| l)
        .collect()
}
