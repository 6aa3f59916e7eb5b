//! Triangle meshes, the common currency of the hand model, the objects and the metrics.
//!
//! - [`TriMesh`]: vertices (metres) and counter-clockwise triangles (outward normals).
//! - [`topology`]: is the surface closed, manifold and consistently oriented?
//! - [`mod@read`]: OBJ, PLY (ascii / binary) and STL readers that merge duplicate vertices.
//! - [`validate`]: is it a closed, outward, sensibly scaled solid? (errors vs warnings).
//! - [`mod@write`]: OBJ and binary PLY writers (atomic: temp file, then rename).
//! - [`implicit`]: surfaces from implicit functions (surface nets) and simplification.
//! - [`voxel`]: solid voxelisation on a shared grid (scanline parity) and overlap volume.
//!
//! This crate deliberately knows nothing about hands, objects or distance fields.

pub mod implicit;
pub mod intersect;
pub mod primitives;
pub mod read;
pub mod topology;
pub mod validate;
pub mod vec3;
pub mod voxel;
pub mod write;

pub use read::read;
pub use topology::Topology;

/// `points` thinned to the first of each cell of a grid of side `cell` (metres): an even
/// spread of [`TriMesh::surface_samples`] without the repeats on shared edges.
pub fn thin(points: impl IntoIterator<Item = [f64; 3]>, cell: f64) -> Vec<[f64; 3]> {
    let mut seen = std::collections::HashSet::new();
    points
        .into_iter()
        .filter(|p| seen.insert(p.map(|x| (x / cell).floor() as i64)))
        .collect()
}

/// An indexed triangle mesh. Faces are counter-clockwise seen from outside, so a closed,
/// correctly oriented mesh has positive [`TriMesh::signed_volume`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    pub vertices: Vec<[f64; 3]>,
    pub faces: Vec<[u32; 3]>,
}

use vec3::{cross, dot, sub};

impl TriMesh {
    pub fn new(vertices: Vec<[f64; 3]>, faces: Vec<[u32; 3]>) -> Self {
        Self { vertices, faces }
    }

    fn tri(&self, f: &[u32; 3]) -> [[f64; 3]; 3] {
        [
            self.vertices[f[0] as usize],
            self.vertices[f[1] as usize],
            self.vertices[f[2] as usize],
        ]
    }

    /// Every face index is below the vertex count.
    pub fn indices_in_range(&self) -> bool {
        let n = self.vertices.len() as u64;
        self.faces.iter().flatten().all(|&i| u64::from(i) < n)
    }

    /// Volume enclosed (divergence theorem); positive for a closed outward-oriented mesh.
    /// Meaningless (but finite) for an open mesh. Panics if an index is out of range.
    pub fn signed_volume(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = self.tri(f);
                dot(a, cross(b, c)) / 6.0
            })
            .sum()
    }

    /// Centre of mass of the enclosed solid at uniform density (divergence theorem over
    /// the tetrahedra to the origin); `None` when the enclosed volume is not positive.
    /// Panics if an index is out of range.
    pub fn volume_centroid(&self) -> Option<[f64; 3]> {
        let mut m = [0.0; 3];
        let mut vol = 0.0;
        for f in &self.faces {
            let [a, b, c] = self.tri(f);
            let v = dot(a, cross(b, c)) / 6.0;
            vol += v;
            for k in 0..3 {
                m[k] += v * (a[k] + b[k] + c[k]) / 4.0;
            }
        }
        (vol > 0.0).then(|| m.map(|x| x / vol))
    }

    /// Total triangle area.
    pub fn area(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = self.tri(f);
                let n = cross(sub(b, a), sub(c, a));
                0.5 * dot(n, n).sqrt()
            })
            .sum()
    }

    /// Axis-aligned bounds (min, max); `None` for a mesh without vertices.
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let first = *self.vertices.first()?;
        Some(self.vertices.iter().fold((first, first), |(lo, hi), v| {
            (
                [lo[0].min(v[0]), lo[1].min(v[1]), lo[2].min(v[2])],
                [hi[0].max(v[0]), hi[1].max(v[1]), hi[2].max(v[2])],
            )
        }))
    }

    /// Points on the surface, none farther than `spacing` from every surface point's
    /// nearest: the vertices, and on each triangle whose longest edge exceeds `spacing`
    /// the points of its barycentric grid with n = ⌈longest / spacing⌉ steps per edge
    /// (a grid cell's points are at most one step apart; points on shared edges repeat).
    /// Deterministic; a non-positive or non-finite `spacing` gives the vertices alone.
    pub fn surface_samples(&self, spacing: f64) -> Vec<[f64; 3]> {
        let mut out = self.vertices.clone();
        if !(spacing.is_finite() && spacing > 0.0) {
            return out;
        }
        for f in &self.faces {
            let [a, b, c] = self.tri(f);
            let longest = [sub(b, a), sub(c, b), sub(a, c)]
                .map(|e| dot(e, e).sqrt())
                .into_iter()
                .fold(0.0, f64::max);
            if longest.is_nan() || longest <= spacing {
                continue;
            }
            let n = (longest / spacing).ceil().min(1e4) as usize;
            for i in 0..=n {
                for j in 0..=(n - i) {
                    let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                    let w = 1.0 - u - v;
                    out.push([0, 1, 2].map(|k| w * a[k] + u * b[k] + v * c[k]));
                }
            }
        }
        out
    }

    /// Reverses every face (turns an inside-out mesh the right way round).
    pub fn flip_orientation(&mut self) {
        for f in &mut self.faces {
            f.swap(1, 2);
        }
    }

    /// Unit normal of each face (zero for a degenerate face).
    pub fn face_normals(&self) -> Vec<[f64; 3]> {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = self.tri(f);
                let n = cross(sub(b, a), sub(c, a));
                let l = dot(n, n).sqrt();
                if l > 0.0 {
                    [n[0] / l, n[1] / l, n[2] / l]
                } else {
                    [0.0; 3]
                }
            })
            .collect()
    }

    /// Drops vertices no face uses (keeping the others in their order) and renumbers
    /// faces; returns old → new index (or `None` for a dropped vertex).
    pub fn remove_unused_vertices(&mut self) -> Vec<Option<u32>> {
        let mut used = vec![false; self.vertices.len()];
        for &i in self.faces.iter().flatten() {
            used[i as usize] = true;
        }
        let mut map = vec![None; self.vertices.len()];
        let mut kept = Vec::with_capacity(self.vertices.len());
        for (i, v) in self.vertices.iter().enumerate() {
            if used[i] {
                map[i] = Some(kept.len() as u32);
                kept.push(*v);
            }
        }
        for f in &mut self.faces {
            for i in f.iter_mut() {
                *i = map[*i as usize].unwrap_or(0);
            }
        }
        self.vertices = kept;
        map
    }

    /// Topology report (closedness, manifoldness, orientation, components).
    pub fn topology(&self) -> Topology {
        topology::analyse(self)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn surface_samples_cover_a_box_within_the_spacing() {
        // Independent truth: random points on the box's faces, each within the spacing
        // of its nearest sample; every sample on the surface.
        let m = crate::primitives::cuboid([0.0; 3], [0.3, 0.2, 0.1]);
        let h = 0.02;
        let pts = m.surface_samples(h);
        for p in &pts {
            let on =
                (0..3).any(|k| p[k].abs() < 1e-12 || (p[k] - [0.3, 0.2, 0.1][k]).abs() < 1e-12);
            let inside = (0..3).all(|k| p[k] > -1e-12 && p[k] < [0.3, 0.2, 0.1][k] + 1e-12);
            assert!(on && inside, "{p:?}");
        }
        let mut rng = util::SplitMix(7);
        let mut worst: f64 = 0.0;
        for _ in 0..2000 {
            let axis = (rng.uniform() * 3.0) as usize % 3;
            let mut q = [
                rng.uniform() * 0.3,
                rng.uniform() * 0.2,
                rng.uniform() * 0.1,
            ];
            q[axis] = if rng.uniform() < 0.5 {
                0.0
            } else {
                [0.3, 0.2, 0.1][axis]
            };
            let d = pts
                .iter()
                .map(|p| dot(sub(*p, q), sub(*p, q)).sqrt())
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(d);
        }
        assert!(
            worst <= h,
            "a surface point {worst} m from its nearest sample"
        );
        assert!(worst > 0.3 * h, "the check is loose: {worst}");
        assert_eq!(m.surface_samples(0.0), m.vertices);
        assert_eq!(
            m.surface_samples(1.0),
            m.vertices,
            "no face is longer than 1 m"
        );
    }

    use super::*;

    /// Unit cube [0,1]³ with outward counter-clockwise faces.
    pub(crate) fn cube() -> TriMesh {
        let v = (0..8)
            .map(|i| [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64])
            .collect();
        let f = vec![
            [0, 2, 1],
            [1, 2, 3], // z = 0
            [4, 5, 6],
            [5, 7, 6], // z = 1
            [0, 1, 4],
            [1, 5, 4], // y = 0
            [2, 6, 3],
            [3, 6, 7], // y = 1
            [0, 4, 2],
            [2, 4, 6], // x = 0
            [1, 3, 5],
            [3, 7, 5], // x = 1
        ];
        TriMesh::new(v, f)
    }

    #[test]
    fn cube_volume_area_and_bounds() {
        let mut m = cube();
        assert!((m.signed_volume() - 1.0).abs() < 1e-15);
        assert!((m.area() - 6.0).abs() < 1e-15);
        assert_eq!(m.bounds(), Some(([0.0; 3], [1.0; 3])));
        m.flip_orientation();
        assert!((m.signed_volume() + 1.0).abs() < 1e-15);
    }

    #[test]
    fn volume_centroid_is_the_solid_centre_of_mass() {
        // Two disjoint boxes of volume 1 and 2, away from the origin: the volume-weighted
        // mean of their centres.
        let (a, b) = (
            primitives::cuboid([0.0, -1.0, 2.0], [1.0, 0.0, 3.0]),
            primitives::cuboid([2.0, -1.0, 2.0], [4.0, 0.0, 3.0]),
        );
        let n = a.vertices.len() as u32;
        let mut v = a.vertices.clone();
        v.extend(&b.vertices);
        let mut f = a.faces.clone();
        f.extend(b.faces.iter().map(|t| t.map(|i| i + n)));
        let c = TriMesh::new(v, f).volume_centroid().unwrap();
        let want = [(0.5 + 2.0 * 3.0) / 3.0, -0.5, 2.5];
        assert!((0..3).all(|k| (c[k] - want[k]).abs() < 1e-12), "{c:?}");
        // A tetrahedron's is the mean of its corners; an inverted mesh has none.
        let p = [
            [1.0, 2.0, 3.0],
            [2.0, 2.0, 3.0],
            [1.0, 3.0, 3.0],
            [1.0, 2.0, 4.0],
        ];
        let mut t = TriMesh::new(p.to_vec(), vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]);
        let c = t.volume_centroid().unwrap();
        assert!((0..3).all(|k| (c[k] - (0..4).map(|i| p[i][k]).sum::<f64>() / 4.0).abs() < 1e-12));
        t.flip_orientation();
        assert_eq!(t.volume_centroid(), None);
    }

    #[test]
    fn unused_vertices_are_dropped_and_faces_renumbered() {
        let mut m = cube();
        m.vertices.insert(0, [9.0, 9.0, 9.0]);
        for f in &mut m.faces {
            for i in f.iter_mut() {
                *i += 1;
            }
        }
        let map = m.remove_unused_vertices();
        assert_eq!(map[0], None);
        assert_eq!(m.vertices.len(), 8);
        assert!((m.signed_volume() - 1.0).abs() < 1e-15);
        assert!(m.topology().is_closed_manifold());
    }
}
