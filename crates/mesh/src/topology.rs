//! Closedness, manifoldness and orientation of a triangle mesh.

use std::collections::HashMap;

use crate::TriMesh;

/// What [`analyse`] found. A watertight solid has no boundary, non-manifold or
/// misoriented edges, no non-manifold vertices and no degenerate faces.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Topology {
    /// Edges used by one face only (holes).
    pub boundary_edges: usize,
    /// Edges used by three or more faces.
    pub nonmanifold_edges: usize,
    /// Edges whose two faces traverse it in the same direction (orientation flips).
    pub misoriented_edges: usize,
    /// Vertices whose faces do not form a single fan (e.g. two cones touching at a tip).
    pub nonmanifold_vertices: usize,
    /// Faces with a repeated vertex index.
    pub degenerate_faces: usize,
    /// Connected components (through shared edges).
    pub components: usize,
    /// V − E + F (2 for each closed genus-0 component).
    pub euler_characteristic: i64,
}

impl Topology {
    /// Closed, edge- and vertex-manifold, consistently oriented, no degenerate faces.
    pub fn is_closed_manifold(&self) -> bool {
        self.boundary_edges == 0
            && self.nonmanifold_edges == 0
            && self.misoriented_edges == 0
            && self.nonmanifold_vertices == 0
            && self.degenerate_faces == 0
    }
}

/// Analyses `mesh`. Faces with out-of-range indices must have been rejected before.
pub fn analyse(mesh: &TriMesh) -> Topology {
    let mut t = Topology::default();
    // Undirected edge -> (uses in direction lo→hi, uses in direction hi→lo).
    let mut edges: HashMap<(u32, u32), (u32, u32)> = HashMap::with_capacity(mesh.faces.len() * 2);
    for f in &mesh.faces {
        if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
            t.degenerate_faces += 1;
            continue;
        }
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            let e = edges.entry((a.min(b), a.max(b))).or_default();
            if a < b {
                e.0 += 1;
            } else {
                e.1 += 1;
            }
        }
    }
    for &(fwd, bwd) in edges.values() {
        match fwd + bwd {
            1 => t.boundary_edges += 1,
            2 => {
                if fwd != 1 {
                    t.misoriented_edges += 1;
                }
            }
            _ => t.nonmanifold_edges += 1,
        }
    }
    let used: usize = {
        let mut seen = vec![false; mesh.vertices.len()];
        for f in &mesh.faces {
            for &i in f {
                seen[i as usize] = true;
            }
        }
        seen.iter().filter(|s| **s).count()
    };
    t.euler_characteristic =
        used as i64 - edges.len() as i64 + (mesh.faces.len() - t.degenerate_faces) as i64;
    t.components = components(mesh);
    t.nonmanifold_vertices = nonmanifold_vertices(mesh);
    t
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

fn components(mesh: &TriMesh) -> usize {
    let mut parent: Vec<usize> = (0..mesh.vertices.len()).collect();
    let mut used = vec![false; mesh.vertices.len()];
    for f in &mesh.faces {
        for k in 0..3 {
            used[f[k] as usize] = true;
            let (a, b) = (
                find(&mut parent, f[k] as usize),
                find(&mut parent, f[(k + 1) % 3] as usize),
            );
            if a != b {
                parent[a] = b;
            }
        }
    }
    (0..parent.len())
        .filter(|&i| used[i] && find(&mut parent, i) == i)
        .count()
}

/// Counts vertices whose incident faces split into more than one edge-connected fan.
fn nonmanifold_vertices(mesh: &TriMesh) -> usize {
    let mut incident: Vec<Vec<u32>> = vec![Vec::new(); mesh.vertices.len()];
    for (fi, f) in mesh.faces.iter().enumerate() {
        if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
            continue;
        }
        for &v in f {
            incident[v as usize].push(fi as u32);
        }
    }
    let mut bad = 0;
    for (v, faces) in incident.iter().enumerate() {
        if faces.len() < 2 {
            continue;
        }
        // Faces around v are linked when they share an edge through v.
        let mut parent: Vec<usize> = (0..faces.len()).collect();
        let mut by_other: HashMap<u32, usize> = HashMap::new();
        for (k, &fi) in faces.iter().enumerate() {
            for &w in &mesh.faces[fi as usize] {
                if w as usize == v {
                    continue;
                }
                if let Some(&j) = by_other.get(&w) {
                    let (a, b) = (find(&mut parent, k), find(&mut parent, j));
                    if a != b {
                        parent[a] = b;
                    }
                } else {
                    by_other.insert(w, k);
                }
            }
        }
        let fans = (0..faces.len())
            .filter(|&k| find(&mut parent, k) == k)
            .count();
        if fans > 1 {
            bad += 1;
        }
    }
    bad
}

#[cfg(test)]
mod tests {
    use crate::tests::cube;

    #[test]
    fn cube_is_a_closed_genus_zero_manifold() {
        let t = cube().topology();
        assert!(t.is_closed_manifold(), "{t:?}");
        assert_eq!(t.components, 1);
        assert_eq!(t.euler_characteristic, 2);
    }

    #[test]
    fn a_missing_face_leaves_three_boundary_edges() {
        let mut m = cube();
        m.faces.pop();
        let t = m.topology();
        assert_eq!(t.boundary_edges, 3);
        assert!(!t.is_closed_manifold());
    }

    #[test]
    fn one_flipped_face_is_misoriented() {
        let mut m = cube();
        m.faces[0].swap(1, 2);
        assert_eq!(m.topology().misoriented_edges, 3);
    }

    #[test]
    fn two_cubes_touching_at_a_corner_have_a_nonmanifold_vertex() {
        let a = cube();
        let mut m = a.clone();
        // Second cube shifted by (1,1,1) shares vertex 7 of the first with its vertex 0.
        let off = m.vertices.len() as u32;
        m.vertices.extend(
            a.vertices
                .iter()
                .skip(1)
                .map(|v| [v[0] + 1.0, v[1] + 1.0, v[2] + 1.0]),
        );
        for f in &a.faces {
            m.faces
                .push(f.map(|i| if i == 0 { 7 } else { i - 1 + off }));
        }
        let t = m.topology();
        assert_eq!(t.nonmanifold_vertices, 1, "{t:?}");
        assert_eq!(
            t.boundary_edges + t.nonmanifold_edges + t.misoriented_edges,
            0
        );
        assert_eq!(t.components, 1);
    }
}
