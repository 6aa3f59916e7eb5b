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

/// FNV-1a over the mesh's coordinates and indices: a stable key for caches.
pub fn mesh_hash(m: &mesh::TriMesh) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(&(m.vertices.len() as u64).to_le_bytes());
    for v in &m.vertices {
        for c in v {
            eat(&c.to_le_bytes());
        }
    }
    for f in &m.faces {
        for i in f {
            eat(&i.to_le_bytes());
        }
    }
    h
}

/// A small deterministic generator (splitmix64) for sampling test and report points.
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// A standard normal draw (Box–Muller).
    pub fn gaussian(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
    /// Uniform point in the box.
    pub fn in_box(&mut self, lo: [f64; 3], hi: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|k| lo[k] + (hi[k] - lo[k]) * self.uniform())
    }
}
