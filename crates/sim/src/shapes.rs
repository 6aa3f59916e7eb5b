//! Collision shapes: the object by convex decomposition, the hand by link hulls.

use rapier3d::parry::transformation::vhacd::VHACDParameters;
use rapier3d::prelude::*;

use crate::SimError;
use mesh::TriMesh;

/// An object's collision shape (a compound of convex parts, or one hull when convex).
#[derive(Clone)]
pub struct ObjectShape {
    /// The decomposition: a compound of convex polyhedra, or one.
    shape: SharedShape,
    /// What the physics collides: `shape` with its hulls' support search sped up
    /// ([`crate::hull::fast`], the same answers), made once here.
    collider: SharedShape,
    /// Number of convex parts.
    pub parts: usize,
    /// The mesh's enclosed volume, m³ (the lift test's mass is density × this).
    pub volume: f64,
    /// The corners of the mesh's bounding box in its own coordinates: how far the object
    /// moved is their mean displacement ([`mean_shift`]).
    pub corners: [[f64; 3]; 8],
}

impl ObjectShape {
    /// V-HACD decomposition with exact part hulls (`convex_hull_approximation: false`;
    /// the approximation makes slivers that rock). A convex mesh — its volume within
    /// 1 % of its hull's — becomes a single hull. Each piece keeps at most about
    /// `max_vertices` vertices ([`reduce_hull`]; 0: every hull exact) —
    /// `sim.hull_vertices`.
    pub fn new(m: &TriMesh, name: &str, max_vertices: usize) -> Result<Self, SimError> {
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
        let volume = m.signed_volume();
        let corners = m
            .bounds()
            .map_or([[0.0; 3]; 8], |(lo, hi)| mesh::vec3::box_corners(lo, hi));
        if volume >= 0.99 * hull_volume {
            let shape = reduce_hull(&hull, max_vertices);
            return Ok(Self {
                collider: crate::hull::fast(&shape),
                shape,
                parts: 1,
                volume,
                corners,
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
        let shape = reduce_hull(&shape, max_vertices);
        Ok(Self {
            collider: crate::hull::fast(&shape),
            shape,
            parts,
            volume,
            corners,
        })
    }

    /// The decomposition: a compound of convex polyhedra, or one (each piece exact or
    /// reduced as asked).
    pub fn shape(&self) -> &SharedShape {
        &self.shape
    }

    /// The collision shape the physics inserts: [`ObjectShape::shape`] with each hull
    /// wrapped in a [`crate::hull::FastHull`].
    pub fn collider(&self) -> &SharedShape {
        &self.collider
    }

    /// The same object colliding through rapier's own hulls: for checking that the
    /// faster support search changes nothing (it should step bit for bit the same).
    pub fn with_rapier_hulls(mut self) -> Self {
        self.collider = self.shape.clone();
        self
    }
}

/// `shape` with every convex piece of more than `max` vertices (each part of a compound)
/// replaced by the hull of its support points in directions spread evenly over the
/// sphere (a Fibonacci lattice; as many as keep at most `max` distinct points): a subset
/// of its own vertices, so the new hull lies inside the old one and has the same
/// extent in each of those directions.
/// Rapier visits every vertex of a hull for each support point and each step's bounding
/// box; a 4 cm ball's hull of 13 000 vertices keeps its shape within 0.35 mm at 512 (0.7 mm
/// at 256).
/// Every piece stays exact when `max` is 0 (or below 4).
pub fn reduce_hull(shape: &SharedShape, max: usize) -> SharedShape {
    let one = |s: &SharedShape| -> SharedShape {
        let Some(h) = s.as_convex_polyhedron() else {
            return s.clone();
        };
        let pts = h.points();
        if max < 4 || pts.len() <= max {
            return s.clone();
        }
        // A flat or elongated piece gives the same support point in many directions:
        // double the directions while the distinct points stay within `max`.
        let mut kept = support_points(pts, max);
        for k in [2, 4, 8, 16] {
            let more = support_points(pts, k * max);
            if more.len() > max {
                break;
            }
            kept = more;
        }
        SharedShape::convex_hull(&kept).unwrap_or_else(|| s.clone())
    };
    match shape.as_compound() {
        Some(c) => SharedShape::compound(c.shapes().iter().map(|(p, s)| (*p, one(s))).collect()),
        None => one(shape),
    }
}

/// The distinct support points of `pts` in `k` directions of a Fibonacci lattice on the
/// sphere (the first of equal maxima, as rapier's own search), in their order in `pts`.
fn support_points(pts: &[Vector], k: usize) -> Vec<Vector> {
    let mut keep = vec![false; pts.len()];
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..k {
        let z = 1.0 - (2 * i + 1) as f64 / k as f64;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = golden * i as f64;
        let u = Vector::new((r * phi.cos()) as f32, (r * phi.sin()) as f32, z as f32);
        let mut best = (f32::NEG_INFINITY, 0);
        for (j, p) in pts.iter().enumerate() {
            let d = u.dot(*p);
            if d > best.0 {
                best = (d, j);
            }
        }
        keep[best.1] = true;
    }
    pts.iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(p, _)| *p)
        .collect()
}

/// The mean distance the points move from one rigid pose of their body to another
/// (`Pose · x` for `x` in the body's coordinates), metres.
pub fn mean_shift(points: &[[f64; 3]], from: &Pose, to: &Pose) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let total: f64 = points
        .iter()
        .map(|p| {
            let x = Vector::new(p[0] as f32, p[1] as f32, p[2] as f32);
            f64::from((*to * x - *from * x).length())
        })
        .sum();
    total / points.len() as f64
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

#[cfg(test)]
mod tests {
    use super::*;
    use tpgp_config::SimConfig;

    const R: f64 = 0.025;
    const H: f64 = 0.12;

    #[test]
    fn the_shape_carries_the_meshs_exact_volume_and_box_and_the_lift_mass_follows() {
        let n = 48;
        let s = ObjectShape::new(
            &mesh::primitives::cylinder(R, H, n),
            "cylinder",
            SimConfig::default().hull_vertices,
        )
        .unwrap();
        // A prism on a regular 48-gon: area n/2 · R² · sin(2π/n).
        let exact = 0.5 * n as f64 * R * R * (std::f64::consts::TAU / n as f64).sin() * H;
        assert!((s.volume - exact).abs() < 1e-9, "{} vs {exact}", s.volume);
        let z: Vec<f64> = s.corners.iter().map(|c| c[2]).collect();
        assert_eq!(z.iter().filter(|&&z| z.abs() < 1e-12).count(), 4);
        assert_eq!(z.iter().filter(|&&z| (z - H).abs() < 1e-12).count(), 4);
        assert!(s.corners.iter().all(|c| (c[0].abs() - R).abs() < 1e-9));
        let cfg = SimConfig::default();
        assert!((crate::lift_mass(&s, &cfg) - 1000.0 * exact).abs() < 1e-9);
        let fixed = SimConfig {
            lift_density: 0.0,
            ..SimConfig::default()
        };
        assert_eq!(crate::lift_mass(&s, &fixed), fixed.object_mass);
        // Capped: the 0.24 kg cylinder at half that.
        let capped = SimConfig {
            lift_max_mass: 0.5 * 1000.0 * exact,
            ..SimConfig::default()
        };
        assert!((crate::lift_mass(&s, &capped) - 500.0 * exact).abs() < 1e-12);
    }

    #[test]
    fn the_shift_is_the_mean_corner_displacement_so_rolling_in_place_is_small() {
        use mesh::vec3::box_corners;
        let id = Pose::IDENTITY;
        let standing = box_corners([-R, -R, 0.0], [R, R, H]);
        // A translation moves every point by its length.
        let t = Pose::from_translation(Vector::new(0.01, 0.02, 0.02));
        assert!((mean_shift(&standing, &id, &t) - 0.03).abs() < 1e-6);
        // Tipped 30° about its bottom edge (the line x = R, z = 0, along y): a corner at
        // distance ρ from the edge moves 2ρ·sin 15°.
        let edge = Vector::new(R as f32, 0.0, 0.0);
        let rot = Pose::from_rotation(rapier3d::glamx::Quat::from_axis_angle(
            Vector::Y,
            30f32.to_radians(),
        ));
        let tip = Pose::from_translation(edge) * rot * Pose::from_translation(-edge);
        let rho = [0.0, H, 2.0 * R, (4.0 * R * R + H * H).sqrt()];
        let want = 2.0 * 15f64.to_radians().sin() * rho.iter().sum::<f64>() / 4.0;
        let got = mean_shift(&standing, &id, &tip);
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        assert!(got > SimConfig::default().knock_over_shift);
        // The same cylinder lying along x (axis at height R), rolled 40° about its axis:
        // every corner is R·√2 from the axis and moves 2·R·√2·sin 20°, under 3 cm though
        // the roll is past the old 30° tilt limit.
        let lying = box_corners([-0.5 * H, -R, 0.0], [0.5 * H, R, 2.0 * R]);
        let axis = Vector::new(0.0, 0.0, R as f32);
        let roll = Pose::from_translation(axis)
            * Pose::from_rotation(rapier3d::glamx::Quat::from_axis_angle(
                Vector::X,
                40f32.to_radians(),
            ))
            * Pose::from_translation(-axis);
        let want = 2.0 * R * 2f64.sqrt() * 20f64.to_radians().sin();
        let got = mean_shift(&lying, &id, &roll);
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        assert!(got < SimConfig::default().knock_over_shift);
    }
}
