//! The object's collision shape: simplified hulls against the exact ones.

use rapier3d::prelude::*;
use sim::ObjectShape;

fn ball(r: f64) -> mesh::TriMesh {
    let c = [0.0, 0.0, r];
    mesh::implicit::polygonise(
        |p| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt() - r,
        [-r, -r, 0.0],
        [r, r, 2.0 * r],
        0.0015,
    )
}

fn points(s: &ObjectShape) -> Vec<Vector> {
    s.shape()
        .as_convex_polyhedron()
        .expect("a convex object is one hull")
        .points()
        .to_vec()
}

/// A hull as a closed triangle mesh (f64).
fn hull_mesh(s: &SharedShape) -> mesh::TriMesh {
    let (pts, faces) = s.as_convex_polyhedron().expect("a hull").to_trimesh();
    mesh::TriMesh::new(
        pts.iter()
            .map(|p| [f64::from(p.x), f64::from(p.y), f64::from(p.z)])
            .collect(),
        faces,
    )
}

fn volume(s: &SharedShape) -> f64 {
    hull_mesh(s).signed_volume()
}

/// How far `p` lies outside the convex hull `h` (0 inside): its largest distance
/// beyond the planes of the hull's faces.
fn outside(h: &mesh::TriMesh, p: [f64; 3]) -> f64 {
    use mesh::vec3::{cross, dot, normalize, sub};
    h.faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| h.vertices[i as usize]);
            let n = normalize(cross(sub(b, a), sub(c, a)));
            dot(n, sub(p, a))
        })
        .fold(0.0, f64::max)
}

#[test]
fn a_smooth_hull_keeps_its_own_vertices_within_a_fraction_of_a_millimetre() {
    let r = 0.04;
    let m = ball(r);
    let exact = ObjectShape::new(&m, "ball", 0).unwrap();
    let pe = points(&exact);
    assert!(
        pe.len() > 2000,
        "the exact hull keeps the mesh's vertices: {}",
        pe.len()
    );
    let ve = volume(exact.shape());
    let sphere = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    assert!(
        (ve / sphere - 1.0).abs() < 0.01,
        "exact hull {ve} vs sphere {sphere}"
    );
    // (max vertices, how far inside the exact hull the simplified one may lie, the
    // volume it may lose): the error falls as 1 / max.
    for (max, depth, loss) in [(256, 0.7e-3, 0.03), (512, 0.35e-3, 0.015)] {
        let small = ObjectShape::new(&m, "ball", max).unwrap();
        let ps = points(&small);
        assert!(
            (max * 9 / 10..=max).contains(&ps.len()),
            "{max}: {} vertices kept",
            ps.len()
        );
        // A subset of the exact hull's vertices, so the new hull lies inside the old one.
        for p in &ps {
            assert!(pe.contains(p), "{p:?} is not a vertex of the exact hull");
        }
        let h = hull_mesh(small.shape());
        let worst = pe
            .iter()
            .map(|p| outside(&h, [p.x, p.y, p.z].map(f64::from)))
            .fold(0.0, f64::max);
        assert!(
            worst < depth,
            "{max}: the simplified hull is {worst} m inside the exact one"
        );
        let vs = volume(small.shape());
        assert!(
            vs < ve && vs > (1.0 - loss) * ve,
            "{max}: {vs} m³ against {ve}"
        );
        // The lift test's mass comes from the mesh, not the collision hull.
        assert_eq!(exact.volume, small.volume);
    }
}

#[test]
fn each_part_of_a_decomposed_object_is_limited_and_none_is_lost() {
    // A bowl-like cup: concave, so V-HACD splits it into parts.
    let (ro, ri) = (0.05, 0.042);
    let m = mesh::implicit::polygonise(
        |p| {
            let rr = (p[0] * p[0] + p[1] * p[1]).sqrt();
            let outer = (rr - ro).max(-p[2]).max(p[2] - 0.06);
            let inner = (rr - ri).max(0.006 - p[2]);
            outer.max(-inner)
        },
        [-ro, -ro, 0.0],
        [ro, ro, 0.06],
        0.0015,
    );
    let exact = ObjectShape::new(&m, "cup", 0).unwrap();
    let small = ObjectShape::new(&m, "cup", 48).unwrap();
    assert!(exact.parts > 1, "the cup is concave");
    assert_eq!(exact.parts, small.parts);
    let parts = |s: &ObjectShape| -> Vec<(usize, f64)> {
        s.shape()
            .as_compound()
            .unwrap()
            .shapes()
            .iter()
            .map(|(_, p)| {
                (
                    p.as_convex_polyhedron().map_or(0, |h| h.points().len()),
                    volume(p),
                )
            })
            .collect()
    };
    let (pe, ps) = (parts(&exact), parts(&small));
    assert!(
        pe.iter().any(|(n, _)| *n > 48),
        "some exact part has more than 48 vertices: {pe:?}"
    );
    for ((ne, ve), (ns, vs)) in pe.iter().zip(&ps) {
        assert!(*ns <= (*ne).min(48), "{ns} vertices kept of {ne}");
        // (Exact hulls merge nearly coplanar faces: their triangulated volume is good to
        // a few parts in a thousand.)
        assert!(
            *vs < ve * 1.005 && *vs > 0.9 * ve,
            "part volume {vs} of {ve}"
        );
    }
    let (te, ts): (f64, f64) = (pe.iter().map(|p| p.1).sum(), ps.iter().map(|p| p.1).sum());
    assert!(ts > 0.97 * te, "the parts keep {ts} of {te} m³");
}
