//! Signed distance fields of object meshes — how every cost and metric reads the object.
//!
//! - [`ExactSdf`]: exact signed distance, closest point and normal from parry's BVH over
//!   the triangles (sign from its pseudo-normal inside test), parallel over points.
//! - [`GridSdf`]: the exact field sampled on a regular grid, queried by trilinear
//!   interpolation through libtorch's `grid_sample`, so gradients flow to the query
//!   points; outside the grid, distance to the grid box plus the boundary value. One
//!   `GridSdf` can hold several objects of equal grid dims for batched planning. Cached on
//!   disk (HDF5) by mesh hash and resolution.
//! - [`objects`]: the embedded default object set — procedural household objects.
//! - [`winding`]: generalised winding numbers, an independent inside test.
//!
//! Signs: negative inside. Units: metres. **Invariant:** this crate knows nothing about
//! hands. Meshes are validated ([`mesh::validate`]) before a field is built: an open or
//! inverted mesh is an error, never a silently wrong sign.

pub mod exact;
pub mod grid;
pub mod objects;
pub mod winding;

pub use exact::{ExactSdf, Query};
pub use grid::GridSdf;

use std::path::PathBuf;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum SdfError {
    #[error("{name}: cannot build a signed distance field: {message}")]
    BadMesh { name: String, message: String },
    #[error("grid SDF: {0}")]
    Grid(String),
    #[error("SDF cache {path}: {message}")]
    Cache { path: PathBuf, message: String },
}

impl From<util::FileError> for SdfError {
    fn from(e: util::FileError) -> Self {
        Self::Cache {
            path: e.path,
            message: e.message,
        }
    }
}

/// FNV-1a over the mesh's coordinates and indices: a stable key for caches.
pub fn mesh_hash(m: &mesh::TriMesh) -> u64 {
    let mut h = util::Fnv::new();
    h.bytes(&(m.vertices.len() as u64).to_le_bytes());
    for v in &m.vertices {
        h.f64s(v);
    }
    for f in &m.faces {
        h.u32s(f);
    }
    h.value()
}
