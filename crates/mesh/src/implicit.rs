//! Surfaces from implicit functions, and mesh simplification — how the open hand and the
//! procedural objects get closed, manifold surfaces by construction.

use crate::TriMesh;

/// Polygonises the zero level set of `f` (negative inside) over the box `[lo, hi]` with
/// surface nets on a grid of `cell` (same units as `lo`/`hi`). The box is padded so the
/// surface never touches it; the result is oriented outward (positive volume).
pub fn polygonise(f: impl Fn([f64; 3]) -> f64, lo: [f64; 3], hi: [f64; 3], cell: f64) -> TriMesh {
    use fast_surface_nets::ndshape::{RuntimeShape, Shape};
    use fast_surface_nets::{SurfaceNetsBuffer, surface_nets};

    let pad = 3.0 * cell;
    let origin = [lo[0] - pad, lo[1] - pad, lo[2] - pad];
    let n = [0, 1, 2].map(|k| (((hi[k] - lo[k]) + 2.0 * pad) / cell).ceil() as u32 + 1);
    let shape = RuntimeShape::<u32, 3>::new(n);
    let mut field = vec![0f32; shape.usize()];
    for (i, v) in field.iter_mut().enumerate() {
        let [x, y, z] = shape.delinearize(i as u32);
        *v = f([
            origin[0] + f64::from(x) * cell,
            origin[1] + f64::from(y) * cell,
            origin[2] + f64::from(z) * cell,
        ]) as f32;
    }
    let mut buf = SurfaceNetsBuffer::default();
    surface_nets(
        &field,
        &shape,
        [0; 3],
        [n[0] - 1, n[1] - 1, n[2] - 1],
        &mut buf,
    );
    let vertices = buf
        .positions
        .iter()
        .map(|p| [0, 1, 2].map(|k| origin[k] + f64::from(p[k]) * cell))
        .collect();
    let faces = buf
        .indices
        .chunks_exact(3)
        .map(|t| [t[0], t[1], t[2]])
        .collect();
    let mut m = TriMesh::new(vertices, faces);
    if m.signed_volume() < 0.0 {
        m.flip_orientation();
    }
    m
}

/// Per-vertex attributes that steer [`simplify`]: `values` holds `stride` floats per
/// vertex, each weighted by `weight` against geometric error.
pub struct Attributes<'a> {
    pub values: &'a [f32],
    pub stride: usize,
    pub weight: f32,
}

/// Reduces a closed mesh to about `target_vertices` with meshoptimizer's edge-collapse
/// simplifier, then drops unused vertices. The simplifier can (rarely, on thin parts)
/// fold a closed manifold into a non-manifold one; then the target is raised step by
/// step, and the input is returned unchanged if no step keeps it a closed manifold.
pub fn simplify(
    m: &TriMesh,
    target_vertices: usize,
    attributes: Option<Attributes<'_>>,
) -> TriMesh {
    let want_closed = m.topology().is_closed_manifold();
    for factor in [1.0, 1.1, 1.25, 1.5, 2.0] {
        let target = (target_vertices as f64 * factor) as usize;
        if target >= m.vertices.len() {
            break;
        }
        let s = simplify_once(m, target, attributes.as_ref());
        if !want_closed || s.topology().is_closed_manifold() {
            return s;
        }
    }
    m.clone()
}

fn simplify_once(
    m: &TriMesh,
    target_vertices: usize,
    attributes: Option<&Attributes<'_>>,
) -> TriMesh {
    let pos: Vec<[f32; 3]> = m.vertices.iter().map(|v| v.map(|x| x as f32)).collect();
    let indices: Vec<u32> = m.faces.iter().flatten().copied().collect();
    let Ok(adapter) = meshopt::VertexDataAdapter::new(meshopt::typed_to_bytes(&pos), 12, 0) else {
        return m.clone();
    };
    // A closed genus-0 surface has F = 2V − 4 triangles.
    let target_indices = (2 * target_vertices).saturating_sub(4) * 3;
    let out = match attributes {
        Some(a) => {
            let locks = vec![false; pos.len()];
            let weights = vec![a.weight; a.stride];
            meshopt::simplify_with_attributes_and_locks(
                &indices,
                &adapter,
                a.values,
                &weights,
                a.stride * 4,
                &locks,
                target_indices,
                1.0,
                meshopt::SimplifyOptions::Regularize,
                None,
            )
        }
        None => meshopt::simplify(
            &indices,
            &adapter,
            target_indices,
            1.0,
            meshopt::SimplifyOptions::Regularize,
            None,
        ),
    };
    let faces = out.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    let mut s = TriMesh::new(m.vertices.clone(), faces);
    s.remove_unused_vertices();
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_is_closed_with_the_analytic_volume() {
        let r = 0.05;
        let m = polygonise(
            |p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - r,
            [-r; 3],
            [r; 3],
            0.002,
        );
        assert!(m.topology().is_closed_manifold());
        let exact = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!(
            (m.signed_volume() / exact - 1.0).abs() < 0.01,
            "{}",
            m.signed_volume() / exact
        );
        let s = simplify(&m, 500, None);
        assert!(s.topology().is_closed_manifold());
        assert!(s.vertices.len() <= 520, "{}", s.vertices.len());
        assert!((s.signed_volume() / exact - 1.0).abs() < 0.03);
    }
}
