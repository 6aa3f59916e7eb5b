//! Generalised winding number (Jacobson et al. 2013): the sum of signed solid angles of
//! the faces seen from a point, over 4π. ≈ 1 inside a closed outward mesh, ≈ 0 outside,
//! and robust to self-intersections — an independent check on the SDF's sign.

use mesh::TriMesh;

/// Winding number of `m` at `p` (O(faces); for tests and validation, not inner loops).
pub fn winding_number(m: &TriMesh, p: [f64; 3]) -> f64 {
    let mut total = 0.0;
    for f in &m.faces {
        let [a, b, c] = f.map(|i| {
            let v = m.vertices[i as usize];
            [v[0] - p[0], v[1] - p[1], v[2] - p[2]]
        });
        let la = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let lb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
        let lc = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let det = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
            + a[2] * (b[0] * c[1] - b[1] * c[0]);
        let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
        let den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
        // Van Oosterom–Strackee: tan(Ω/2) = det / den.
        total += 2.0 * det.atan2(den);
    }
    total / (4.0 * std::f64::consts::PI)
}
