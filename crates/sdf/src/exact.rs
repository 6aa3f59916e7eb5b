//! Exact signed distance to a closed triangle mesh.

use parry3d::math::Vector;
use parry3d::query::PointQuery;
use parry3d::shape::{TriMesh as ParryMesh, TriMeshFlags};
use rayon::prelude::*;

use crate::SdfError;
use mesh::TriMesh;

/// One query's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Query {
    /// Signed distance, metres (negative inside).
    pub distance: f64,
    /// Closest point on the surface.
    pub closest: [f64; 3],
    /// Unit gradient of the field at the point (outward); the face normal on the surface.
    pub normal: [f64; 3],
}

/// The exact field of one closed mesh.
pub struct ExactSdf {
    parry: ParryMesh,
    face_normals: Vec<[f64; 3]>,
    bounds: ([f64; 3], [f64; 3]),
}

impl ExactSdf {
    /// Builds the field. The mesh must be closed, consistently and outward oriented
    /// (check it with [`mesh::validate::check`] first for a full report); `name` is used
    /// in errors.
    pub fn new(m: &TriMesh, name: &str) -> Result<Self, SdfError> {
        let bad = |message: String| SdfError::BadMesh {
            name: name.to_owned(),
            message,
        };
        if m.faces.is_empty() || !m.indices_in_range() {
            return Err(bad("no usable triangles".into()));
        }
        if m.vertices.iter().flatten().any(|x| !x.is_finite()) {
            return Err(bad("NaN or infinite coordinates".into()));
        }
        let t = m.topology();
        if t.boundary_edges > 0 || t.misoriented_edges > 0 || t.nonmanifold_edges > 0 {
            return Err(bad(format!(
                "not a closed, consistently oriented surface ({} boundary, {} misoriented, {} non-manifold edges); \
                 inside and outside would be undefined",
                t.boundary_edges, t.misoriented_edges, t.nonmanifold_edges
            )));
        }
        let vol = m.signed_volume();
        if vol <= 0.0 {
            return Err(bad(format!(
                "inside out (signed volume {vol:.3e} m³); flip its faces"
            )));
        }
        let verts: Vec<Vector> = m
            .vertices
            .iter()
            .map(|v| Vector::new(v[0] as f32, v[1] as f32, v[2] as f32))
            .collect();
        let flags = TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES;
        let parry = ParryMesh::with_flags(verts, m.faces.clone(), flags)
            .map_err(|e| bad(format!("parry: {e:?}")))?;
        let bounds = m.bounds().ok_or_else(|| bad("no vertices".into()))?;
        Ok(Self {
            parry,
            face_normals: m.face_normals(),
            bounds,
        })
    }

    /// Axis-aligned bounds of the mesh.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        self.bounds
    }

    /// Distance, closest point and normal at `p`.
    pub fn query(&self, p: [f64; 3]) -> Query {
        let q = Vector::new(p[0] as f32, p[1] as f32, p[2] as f32);
        let proj = self.parry.project_local_point(q, false);
        let c = [
            f64::from(proj.point.x),
            f64::from(proj.point.y),
            f64::from(proj.point.z),
        ];
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let sign = if proj.is_inside { -1.0 } else { 1.0 };
        let normal = if len > 1e-9 {
            [sign * d[0] / len, sign * d[1] / len, sign * d[2] / len]
        } else {
            self.face_normals
                .get(proj.subshape as usize)
                .copied()
                .unwrap_or([0.0; 3])
        };
        Query {
            distance: sign * len,
            closest: c,
            normal,
        }
    }

    /// Signed distance only.
    pub fn distance(&self, p: [f64; 3]) -> f64 {
        self.query(p).distance
    }

    /// Many queries, in parallel.
    pub fn query_many(&self, pts: &[[f64; 3]]) -> Vec<Query> {
        pts.par_iter().map(|p| self.query(*p)).collect()
    }

    /// Many signed distances, in parallel.
    pub fn distance_many(&self, pts: &[[f64; 3]]) -> Vec<f64> {
        pts.par_iter().map(|p| self.distance(*p)).collect()
    }
}
