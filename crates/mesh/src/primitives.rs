//! Exact polyhedral primitives (closed, outward) for tests with analytic answers.

use std::collections::HashMap;
use std::f64::consts::PI;

use crate::TriMesh;

/// Axis-aligned box `[lo, hi]`.
pub fn cuboid(lo: [f64; 3], hi: [f64; 3]) -> TriMesh {
    let v = (0..8)
        .map(|i| {
            [
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ]
        })
        .collect();
    let f = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    TriMesh::new(v, f)
}

/// Icosphere of radius `r` about `c`: an icosahedron subdivided `levels` times, vertices
/// on the sphere. Its faces lie inside the sphere by at most [`icosphere_sagitta`].
pub fn icosphere(c: [f64; 3], r: f64, levels: u32) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = vec![
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let unit = |p: [f64; 3]| {
        let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        [p[0] / l, p[1] / l, p[2] / l]
    };
    for p in &mut v {
        *p = unit(*p);
    }
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut nf = Vec::with_capacity(f.len() * 4);
        for tri in &f {
            let mut m = [0u32; 3];
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                m[k] = *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    let (pa, pb) = (v[a as usize], v[b as usize]);
                    v.push(unit([
                        (pa[0] + pb[0]) / 2.0,
                        (pa[1] + pb[1]) / 2.0,
                        (pa[2] + pb[2]) / 2.0,
                    ]));
                    (v.len() - 1) as u32
                });
            }
            nf.push([tri[0], m[0], m[2]]);
            nf.push([tri[1], m[1], m[0]]);
            nf.push([tri[2], m[2], m[1]]);
            nf.push([m[0], m[1], m[2]]);
        }
        f = nf;
    }
    let v = v
        .into_iter()
        .map(|p| [c[0] + r * p[0], c[1] + r * p[1], c[2] + r * p[2]])
        .collect();
    TriMesh::new(v, f)
}

/// How far inside the sphere the faces of `icosphere(_, r, _)` reach at worst: r minus the
/// smallest distance from the centre to a face (computed, not estimated).
pub fn icosphere_sagitta(m: &TriMesh, c: [f64; 3], r: f64) -> f64 {
    let mut dmin = f64::MAX;
    for f in &m.faces {
        let [a, b, cc] = f.map(|i| m.vertices[i as usize]);
        // Distance from c to the triangle's plane (the foot lies inside for these faces).
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let w = [cc[0] - a[0], cc[1] - a[1], cc[2] - a[2]];
        let n = [
            u[1] * w[2] - u[2] * w[1],
            u[2] * w[0] - u[0] * w[2],
            u[0] * w[1] - u[1] * w[0],
        ];
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let d = ((a[0] - c[0]) * n[0] + (a[1] - c[1]) * n[1] + (a[2] - c[2]) * n[2]).abs() / l;
        dmin = dmin.min(d);
    }
    r - dmin
}

/// Closed cylinder along z, radius `r`, from z = 0 to `h`, with `n` sides. Its sides lie
/// inside the round cylinder by at most r(1 − cos(π/n)).
pub fn cylinder(r: f64, h: f64, n: usize) -> TriMesh {
    let mut v = Vec::with_capacity(2 * n + 2);
    for z in [0.0, h] {
        for i in 0..n {
            let a = 2.0 * PI * i as f64 / n as f64;
            v.push([r * a.cos(), r * a.sin(), z]);
        }
    }
    v.push([0.0, 0.0, 0.0]);
    v.push([0.0, 0.0, h]);
    let (bc, tc) = ((2 * n) as u32, (2 * n + 1) as u32);
    let mut f = Vec::with_capacity(4 * n);
    for i in 0..n as u32 {
        let j = (i + 1) % n as u32;
        let (b0, b1, t0, t1) = (i, j, i + n as u32, j + n as u32);
        f.push([b0, b1, t1]);
        f.push([b0, t1, t0]);
        f.push([bc, b1, b0]);
        f.push([tc, t0, t1]);
    }
    TriMesh::new(v, f)
}

/// Torus about the z axis through `c`: tube radius `r` around a circle of radius `big_r`,
/// `n` segments around the ring and `m` around the tube.
pub fn torus(c: [f64; 3], big_r: f64, r: f64, n: usize, m: usize) -> TriMesh {
    let mut v = Vec::with_capacity(n * m);
    for i in 0..n {
        let u = 2.0 * PI * i as f64 / n as f64;
        for j in 0..m {
            let w = 2.0 * PI * j as f64 / m as f64;
            let rr = big_r + r * w.cos();
            v.push([c[0] + rr * u.cos(), c[1] + rr * u.sin(), c[2] + r * w.sin()]);
        }
    }
    let id = |i: usize, j: usize| ((i % n) * m + (j % m)) as u32;
    let mut f = Vec::with_capacity(2 * n * m);
    for i in 0..n {
        for j in 0..m {
            let (a, b, c2, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            f.push([a, b, c2]);
            f.push([a, c2, d]);
        }
    }
    TriMesh::new(v, f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_are_closed_outward_and_close_to_analytic_volumes() {
        let b = cuboid([0.0; 3], [0.1, 0.2, 0.3]);
        assert!(b.topology().is_closed_manifold());
        assert!((b.signed_volume() - 0.006).abs() < 1e-15);
        let s = icosphere([0.1, 0.0, 0.0], 0.05, 4);
        assert!(s.topology().is_closed_manifold() && s.topology().euler_characteristic == 2);
        let exact = 4.0 / 3.0 * PI * 0.05f64.powi(3);
        assert!((s.signed_volume() / exact - 1.0).abs() < 3e-3);
        let c = cylinder(0.03, 0.1, 128);
        assert!(c.topology().is_closed_manifold());
        assert!((c.signed_volume() / (PI * 0.03 * 0.03 * 0.1) - 1.0).abs() < 1e-3);
        let t = torus([0.0; 3], 0.05, 0.01, 96, 32);
        let tp = t.topology();
        assert!(
            tp.is_closed_manifold() && tp.euler_characteristic == 0,
            "{tp:?}"
        );
        assert!((t.signed_volume() / (2.0 * PI * PI * 0.05 * 0.0001) - 1.0).abs() < 1e-2);
    }
}
