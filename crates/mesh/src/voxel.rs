//! Solid voxelisation on grids aligned to a global lattice (voxel centres at
//! `(i + ½)·h` on every axis), so that two meshes voxelised separately share voxels.
//!
//! A voxel is inside when its centre is: rays along +x through each column of centres
//! collect signed crossings (face orientation), and a centre is inside where the running
//! winding number is positive. That is scanline parity made robust to self-intersecting
//! scans (the union is taken) — a few hundred times faster than a point-in-mesh test per
//! voxel and equal to it on closed meshes (checked against parry in `sdf`'s tests).
//!
//! Volumes count voxel centres, so on a sphere of radius r the error is O(h·r²): state
//! the voxel size with every number.

use crate::TriMesh;

/// A block of the global lattice with voxel edge `h`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Index of the first voxel on each axis (its centre is at `(first + ½)·h`).
    pub first: [i64; 3],
    pub dims: [usize; 3],
    pub h: f64,
}

impl Grid {
    /// The smallest lattice block whose voxel centres cover `[lo, hi]`.
    pub fn covering(lo: [f64; 3], hi: [f64; 3], h: f64) -> Self {
        let first = lo.map(|x| (x / h - 0.5).floor() as i64);
        let last: Vec<i64> = hi.iter().map(|x| (x / h - 0.5).ceil() as i64).collect();
        let dims = [0, 1, 2].map(|k| (last[k] - first[k] + 1).max(0) as usize);
        Self { first, dims, h }
    }

    /// The block shared by two grids of the same `h` (`None` if they do not overlap).
    pub fn intersect(&self, other: &Grid) -> Option<Grid> {
        let mut first = [0; 3];
        let mut dims = [0; 3];
        for k in 0..3 {
            let a = self.first[k].max(other.first[k]);
            let b =
                (self.first[k] + self.dims[k] as i64).min(other.first[k] + other.dims[k] as i64);
            if b <= a {
                return None;
            }
            first[k] = a;
            dims[k] = (b - a) as usize;
        }
        Some(Grid {
            first,
            dims,
            h: self.h,
        })
    }

    pub fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Centre of voxel `(i, j, k)` of this block.
    pub fn centre(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        let idx = [i, j, k];
        [0, 1, 2].map(|a| (self.first[a] + idx[a] as i64) as f64 * self.h + 0.5 * self.h)
    }

    /// Linear index, x fastest.
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }
}

/// Occupancy of every voxel of `grid` by the solid `mesh` (x fastest).
pub fn voxelise(mesh: &TriMesh, grid: &Grid) -> Vec<bool> {
    let [nx, ny, nz] = grid.dims;
    let mut out = vec![false; grid.len()];
    if out.is_empty() {
        return out;
    }
    let h = grid.h;
    // Crossings per (y, z) column: (x, +1 | −1).
    let mut columns: Vec<Vec<(f64, i32)>> = vec![Vec::new(); ny * nz];
    // A tiny irrational offset keeps rays off edges and vertices of lattice-aligned meshes.
    let (dy, dz) = (1.234_567_9e-7 * h, 2.718_281_8e-7 * h);
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| mesh.vertices[i as usize]);
        let (ylo, yhi) = (a[1].min(b[1]).min(c[1]), a[1].max(b[1]).max(c[1]));
        let (zlo, zhi) = (a[2].min(b[2]).min(c[2]), a[2].max(b[2]).max(c[2]));
        let j0 = ((ylo / h - 0.5).ceil() as i64 - grid.first[1]).max(0);
        let j1 = ((yhi / h - 0.5).floor() as i64 - grid.first[1]).min(ny as i64 - 1);
        let k0 = ((zlo / h - 0.5).ceil() as i64 - grid.first[2]).max(0);
        let k1 = ((zhi / h - 0.5).floor() as i64 - grid.first[2]).min(nz as i64 - 1);
        if j1 < j0 || k1 < k0 {
            continue;
        }
        // Signed area of the projection on (y, z): its sign is the crossing direction.
        let area = (b[1] - a[1]) * (c[2] - a[2]) - (c[1] - a[1]) * (b[2] - a[2]);
        if area == 0.0 {
            continue;
        }
        for k in k0..=k1 {
            let z = (grid.first[2] + k) as f64 * h + 0.5 * h + dz;
            for j in j0..=j1 {
                let y = (grid.first[1] + j) as f64 * h + 0.5 * h + dy;
                // Barycentric coordinates of (y, z) in the projected triangle.
                let w0 = ((b[1] - y) * (c[2] - z) - (c[1] - y) * (b[2] - z)) / area;
                let w1 = ((c[1] - y) * (a[2] - z) - (a[1] - y) * (c[2] - z)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let x = w0 * a[0] + w1 * b[0] + w2 * c[0];
                // Outward normal's x-component has the sign of `area`: leaving the solid.
                columns[j as usize + ny * k as usize].push((x, if area > 0.0 { -1 } else { 1 }));
            }
        }
    }
    for k in 0..nz {
        for j in 0..ny {
            let col = &mut columns[j + ny * k];
            if col.is_empty() {
                continue;
            }
            col.sort_by(|p, q| p.0.total_cmp(&q.0));
            let mut winding = 0;
            let mut next = 0;
            for i in 0..nx {
                let x = (grid.first[0] + i as i64) as f64 * h + 0.5 * h;
                while next < col.len() && col[next].0 <= x {
                    winding += col[next].1;
                    next += 1;
                }
                if winding > 0 {
                    out[grid.index(i, j, k)] = true;
                }
            }
        }
    }
    out
}

/// The voxels of `grid` the surface of `mesh` passes through (x fastest), found as
/// trimesh's `voxelized` finds them (GraspTTA's penetration volume uses it): every
/// triangle is sampled with spacing at most h/2 along its edges and each sample marks the
/// voxel that contains it. Samples outside `grid` are ignored.
pub fn surface_voxels(mesh: &TriMesh, grid: &Grid) -> Vec<bool> {
    let mut out = vec![false; grid.len()];
    if out.is_empty() {
        return out;
    }
    let h = grid.h;
    let cell = |p: [f64; 3]| -> Option<usize> {
        let mut idx = [0usize; 3];
        for k in 0..3 {
            let i = (p[k] / h).floor() as i64 - grid.first[k];
            if i < 0 || i >= grid.dims[k] as i64 {
                return None;
            }
            idx[k] = i as usize;
        }
        Some(grid.index(idx[0], idx[1], idx[2]))
    };
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| mesh.vertices[i as usize]);
        let len = |p: [f64; 3], q: [f64; 3]| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        };
        let longest = len(a, b).max(len(b, c)).max(len(c, a));
        let n = ((2.0 * longest / h).ceil() as usize).max(1);
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                let w = 1.0 - u - v;
                let p = [0, 1, 2].map(|k| w * a[k] + u * b[k] + v * c[k]);
                if let Some(x) = cell(p) {
                    out[x] = true;
                }
            }
        }
    }
    out
}

/// The lattice block covering `mesh`'s bounding box.
pub fn grid_of(mesh: &TriMesh, h: f64) -> Option<Grid> {
    mesh.bounds().map(|(lo, hi)| Grid::covering(lo, hi, h))
}

/// Solid volume by voxel counting (m³ for a mesh in metres).
pub fn solid_volume(mesh: &TriMesh, h: f64) -> f64 {
    let Some(g) = grid_of(mesh, h) else {
        return 0.0;
    };
    voxelise(mesh, &g).iter().filter(|v| **v).count() as f64 * h.powi(3)
}

/// Volume of the intersection of two solids: voxels of the shared lattice whose centres
/// are inside both (m³).
pub fn overlap_volume(a: &TriMesh, b: &TriMesh, h: f64) -> f64 {
    let (Some(ga), Some(gb)) = (grid_of(a, h), grid_of(b, h)) else {
        return 0.0;
    };
    let Some(g) = ga.intersect(&gb) else {
        return 0.0;
    };
    let (va, vb) = (voxelise(a, &g), voxelise(b, &g));
    va.iter().zip(&vb).filter(|(x, y)| **x && **y).count() as f64 * h.powi(3)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::cube;

    fn shifted(m: &TriMesh, d: [f64; 3], s: f64) -> TriMesh {
        TriMesh::new(
            m.vertices
                .iter()
                .map(|v| [0, 1, 2].map(|k| v[k] * s + d[k]))
                .collect(),
            m.faces.clone(),
        )
    }

    #[test]
    fn box_volumes_and_overlaps_are_exact_on_the_lattice() {
        // A 10 cm cube at the lattice: 20³ voxels of 5 mm.
        let a = shifted(&cube(), [0.0; 3], 0.1);
        assert!((solid_volume(&a, 0.005) - 1e-3).abs() < 1e-12);
        // Overlap with a copy shifted by (2.5, 5, 0) cm: 7.5 × 5 × 10 cm³ = 375 cm³.
        let b = shifted(&cube(), [0.025, 0.05, 0.0], 0.1);
        assert!((overlap_volume(&a, &b, 0.005) - 375e-6).abs() < 1e-12);
        // Apart: nothing.
        let c = shifted(&cube(), [0.2, 0.0, 0.0], 0.1);
        assert_eq!(overlap_volume(&a, &c, 0.005), 0.0);
        // Inside-out meshes contribute nothing (winding ≤ 0).
        let mut inv = a.clone();
        inv.flip_orientation();
        assert_eq!(solid_volume(&inv, 0.005), 0.0);
    }

    #[test]
    fn surface_voxels_of_an_offset_box_are_its_shell() {
        // A 10 cm cube moved a quarter voxel off the lattice spans cells 0..=20 on each
        // axis; its faces lie inside the outer layer of cells: the 21³ − 19³ shell.
        let h = 0.005;
        let a = shifted(&cube(), [0.25 * h; 3], 0.1);
        let g = grid_of(&a, h).unwrap();
        let s = surface_voxels(&a, &g);
        let mut want = 0;
        for k in 0..g.dims[2] {
            for j in 0..g.dims[1] {
                for i in 0..g.dims[0] {
                    let idx = [i, j, k].map(|x| x as i64);
                    let abs = [0, 1, 2].map(|c| g.first[c] + idx[c]);
                    let in_block = abs.iter().all(|&x| (0..=20).contains(&x));
                    let on_shell = in_block && abs.iter().any(|&x| x == 0 || x == 20);
                    assert_eq!(s[g.index(i, j, k)], on_shell, "cell {abs:?}");
                    want += usize::from(on_shell);
                }
            }
        }
        assert_eq!(want, 21 * 21 * 21 - 19 * 19 * 19);
    }

    #[test]
    fn a_self_overlapping_union_is_counted_once() {
        let a = shifted(&cube(), [0.0; 3], 0.1);
        let b = shifted(&cube(), [0.05, 0.0, 0.0], 0.1);
        let mut u = a.clone();
        let off = u.vertices.len() as u32;
        u.vertices.extend(b.vertices);
        u.faces.extend(b.faces.iter().map(|f| f.map(|i| i + off)));
        assert!((solid_volume(&u, 0.005) - 1.5e-3).abs() < 1e-12);
    }
}
