//! Self-intersection count: pairs of faces that share no vertex yet cross each other.
//! Candidate pairs come from a uniform grid over face bounding boxes; each pair is decided
//! by the separating-axis test (face normals and edge cross products).

use std::collections::HashMap;

use crate::TriMesh;

use crate::vec3::{V3 as V, cross, dot, sub};

/// Do two triangles overlap with positive depth along every axis? Touching is not crossing.
pub fn triangles_intersect(t: [V; 3], u: [V; 3]) -> bool {
    let scale = [t, u]
        .iter()
        .flatten()
        .flat_map(|p| p.iter())
        .fold(0.0f64, |m, x| m.max(x.abs()))
        .max(1e-12);
    let eps = 1e-12 * scale;
    let separated = |axis: V| -> bool {
        let l = dot(axis, axis);
        if l < 1e-24 * scale * scale {
            return false;
        }
        let pt = t.map(|p| dot(p, axis));
        let pu = u.map(|p| dot(p, axis));
        let (t0, t1) = (
            pt.iter().copied().fold(f64::MAX, f64::min),
            pt.iter().copied().fold(f64::MIN, f64::max),
        );
        let (u0, u1) = (
            pu.iter().copied().fold(f64::MAX, f64::min),
            pu.iter().copied().fold(f64::MIN, f64::max),
        );
        let tol = eps * l.sqrt();
        t1 <= u0 + tol || u1 <= t0 + tol
    };
    let nt = cross(sub(t[1], t[0]), sub(t[2], t[0]));
    let nu = cross(sub(u[1], u[0]), sub(u[2], u[0]));
    if separated(nt) || separated(nu) {
        return false;
    }
    let et = [sub(t[1], t[0]), sub(t[2], t[1]), sub(t[0], t[2])];
    let eu = [sub(u[1], u[0]), sub(u[2], u[1]), sub(u[0], u[2])];
    for a in et {
        for b in eu {
            if separated(cross(a, b)) {
                return false;
            }
        }
    }
    // Coplanar triangles: also try the in-plane edge normals.
    if dot(cross(nt, nu), cross(nt, nu)) < 1e-18 * dot(nt, nt) * dot(nu, nu) {
        for e in et {
            if separated(cross(nt, e)) {
                return false;
            }
        }
        for e in eu {
            if separated(cross(nu, e)) {
                return false;
            }
        }
    }
    true
}

/// Number of intersecting face pairs that share no vertex.
pub fn self_intersections(m: &TriMesh) -> usize {
    let nf = m.faces.len();
    if nf < 2 {
        return 0;
    }
    let tri = |f: &[u32; 3]| f.map(|i| m.vertices[i as usize]);
    let boxes: Vec<(V, V)> = m
        .faces
        .iter()
        .map(|f| {
            let t = tri(f);
            let lo = [0, 1, 2].map(|k| t[0][k].min(t[1][k]).min(t[2][k]));
            let hi = [0, 1, 2].map(|k| t[0][k].max(t[1][k]).max(t[2][k]));
            (lo, hi)
        })
        .collect();
    // Cell size ≈ twice the mean face extent keeps each face in a few cells.
    let mean: f64 = boxes
        .iter()
        .map(|(lo, hi)| (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max))
        .sum::<f64>()
        / nf as f64;
    let cell = (2.0 * mean).max(1e-9);
    let key = |p: V| p.map(|x| (x / cell).floor() as i64);
    let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
    for (i, (lo, hi)) in boxes.iter().enumerate() {
        let (a, b) = (key(*lo), key(*hi));
        for x in a[0]..=b[0] {
            for y in a[1]..=b[1] {
                for z in a[2]..=b[2] {
                    grid.entry([x, y, z]).or_default().push(i as u32);
                }
            }
        }
    }
    let mut pairs = std::collections::HashSet::new();
    for faces in grid.values() {
        for (k, &i) in faces.iter().enumerate() {
            for &j in &faces[k + 1..] {
                let (fi, fj) = (m.faces[i as usize], m.faces[j as usize]);
                if fi.iter().any(|v| fj.contains(v)) {
                    continue;
                }
                let (a, b) = (&boxes[i as usize], &boxes[j as usize]);
                if (0..3).any(|c| a.1[c] < b.0[c] || b.1[c] < a.0[c]) {
                    continue;
                }
                let key = (i.min(j), i.max(j));
                if !pairs.contains(&key) && triangles_intersect(tri(&fi), tri(&fj)) {
                    pairs.insert(key);
                }
            }
        }
    }
    pairs.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing_and_separate_triangles() {
        let t = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let crossing = [[0.2, 0.2, -0.5], [0.2, 0.2, 0.5], [0.8, -0.5, 0.0]];
        let apart = [[0.2, 0.2, 0.1], [0.2, 0.6, 0.5], [0.8, 0.1, 0.3]];
        let touching = [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.0, 1.0]];
        assert!(triangles_intersect(t, crossing));
        assert!(!triangles_intersect(t, apart));
        assert!(!triangles_intersect(t, touching));
    }

    #[test]
    fn a_closed_cube_has_none_and_two_interpenetrating_cubes_do() {
        let c = crate::tests::cube();
        assert_eq!(self_intersections(&c), 0);
        let mut two = c.clone();
        let off = two.vertices.len() as u32;
        two.vertices.extend(
            c.vertices
                .iter()
                .map(|v| [v[0] + 0.5, v[1] + 0.5, v[2] + 0.5]),
        );
        two.faces.extend(c.faces.iter().map(|f| f.map(|i| i + off)));
        assert!(self_intersections(&two) > 0);
    }
}
