//! TOCH's object-to-hand correspondence field, computed exactly (plain f64, no autograd).
//!
//! For an object surface point `p` with outward normal `n` and a posed hand mesh: if `p`
//! lies inside the hand (the first hand surface a ray from `p` along `n` meets faces
//! away from it), the ray is cast along `−n` instead (TOCH flips the normal of points
//! inside the hand). The first hand triangle the ray meets within `threshold` gives the
//! correspondence: the mask is set, the distance is the hit's (negative inside the hand)
//! and the hand point is the hit's barycentric point on the hand **at rest** (TOCH's
//! canonical template), centred and over `toch.canonical_scale`. As TOCH does, a hit
//! behind the object itself (the ray leaves the free side, or the object's inside, before
//! it meets the hand: a concave object) is none; here that is read from the signed
//! distance at three points along the ray instead of a second ray cast on the mesh.
//!
//! The ray cast walks a uniform grid of the posed hand's triangles (cells of
//! `CELL`), so a frame costs about the points near the hand times a few triangle
//! tests, not points × triangles.

use mano::HandLayer;
use rayon::prelude::*;
use refiners::RefinerError;
use sdf::GridSdf;
use tch::{Device, Kind, Tensor};

/// The grid cell of the ray cast (metres).
const CELL: f64 = 0.01;
/// The most cells along each axis of the ray cast's grid.
const MAX_CELLS: usize = 64;
/// A ray sample this far on the wrong side of the object's surface marks a concave hit.
const CONCAVE_TOLERANCE: f64 = 0.001;

/// The hand's triangles and its rest pose in TOCH's canonical frame.
pub struct HandGeometry {
    pub faces: Vec<[usize; 3]>,
    /// `[V]` rest vertices, centred on their centroid, over the canonical scale.
    pub canonical: Vec<[f64; 3]>,
    /// +1 when the faces wind counter-clockwise seen from outside, else −1.
    pub outward: f64,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn axpy(p: [f64; 3], t: f64, d: [f64; 3]) -> [f64; 3] {
    [p[0] + t * d[0], p[1] + t * d[1], p[2] + t * d[2]]
}

/// `[n, 3]` rows of a CPU tensor as f64 triples.
pub(crate) fn triples(t: &Tensor) -> Result<Vec<[f64; 3]>, RefinerError> {
    let v = Vec::<f64>::try_from(
        t.to_kind(Kind::Double)
            .to_device(Device::Cpu)
            .contiguous()
            .reshape([-1]),
    )?;
    Ok(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

impl HandGeometry {
    /// `layer`'s faces and its rest pose (all parameters zero), canonical coordinates in
    /// units of `scale` metres.
    pub fn new(layer: &HandLayer, scale: f64) -> Result<Self, RefinerError> {
        let _g = tch::no_grad_guard();
        let rest = refiners::train::hand_vertices(
            layer,
            &Tensor::zeros([1, 51], (layer.kind(), layer.device())),
        )?;
        let rest = triples(&rest)?;
        let f = Vec::<i64>::try_from(layer.faces().to_device(Device::Cpu).reshape([-1]))?;
        let faces: Vec<[usize; 3]> = f
            .chunks_exact(3)
            .map(|c| [c[0] as usize, c[1] as usize, c[2] as usize])
            .collect();
        if let Some(bad) = faces.iter().flatten().find(|&&i| i >= rest.len()) {
            return Err(RefinerError::Input(format!(
                "the hand's faces name vertex {bad} of {}",
                rest.len()
            )));
        }
        let n = rest.len().max(1) as f64;
        let c = rest.iter().fold([0.0; 3], |a, v| axpy(a, 1.0 / n, *v));
        // The signed volume of the rest mesh says how its faces wind.
        let vol: f64 = faces
            .iter()
            .map(|t| dot(rest[t[0]], cross(rest[t[1]], rest[t[2]])))
            .sum();
        Ok(Self {
            canonical: rest.iter().map(|v| sub(*v, c).map(|x| x / scale)).collect(),
            outward: if vol < 0.0 { -1.0 } else { 1.0 },
            faces,
        })
    }

    /// The canonical point of barycentric `w` on face `f`.
    pub fn canonical_point(&self, f: usize, w: [f64; 3]) -> [f64; 3] {
        let t = self.faces[f];
        let mut p = [0.0; 3];
        for k in 0..3 {
            p = axpy(p, w[k], self.canonical[t[k]]);
        }
        p
    }

    /// The nearest point of the canonical mesh to `q`: its face and barycentric
    /// coordinates (what the fitting pins to the object).
    pub fn nearest(&self, q: [f64; 3]) -> (usize, [f64; 3]) {
        let mut best = (f64::INFINITY, 0, [1.0, 0.0, 0.0]);
        for (i, t) in self.faces.iter().enumerate() {
            let (a, b, c) = (
                self.canonical[t[0]],
                self.canonical[t[1]],
                self.canonical[t[2]],
            );
            let w = closest_on_triangle(q, a, b, c);
            let p = axpy(axpy(a.map(|x| x * w[0]), w[1], b), w[2], c);
            let d = dot(sub(p, q), sub(p, q));
            if d < best.0 {
                best = (d, i, w);
            }
        }
        (best.1, best.2)
    }
}

/// Barycentric coordinates of the point of triangle `abc` nearest to `p` (Ericson,
/// Real-Time Collision Detection, 5.1.5).
pub fn closest_on_triangle(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    [1.0 - v - w, v, w]
}

/// A ray's first hit: distance along it, the face, barycentric coordinates, and
/// whether the face's outward side looks back along the ray (the ray enters the hand).
#[derive(Debug, Clone, Copy)]
struct Hit {
    t: f64,
    face: usize,
    bary: [f64; 3],
    entering: bool,
}

/// The posed hand's triangles bucketed into a uniform grid.
struct Buckets<'a> {
    verts: &'a [[f64; 3]],
    geom: &'a HandGeometry,
    lo: [f64; 3],
    dims: [usize; 3],
    cells: Vec<Vec<u32>>,
}

impl<'a> Buckets<'a> {
    /// Each triangle goes into every cell its bounds, grown by half a cell, touch: a ray
    /// sampled every half cell then meets each triangle it crosses in a sampled cell.
    fn new(verts: &'a [[f64; 3]], geom: &'a HandGeometry) -> Self {
        let grow = CELL / 2.0;
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for v in verts {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k] - grow);
                hi[k] = hi[k].max(v[k] + grow);
            }
        }
        // A hand spans about 25 cells; an absurd pose (a collapsed or exploded mesh) is
        // clamped to a bounded grid instead of an unbounded allocation (its far triangles
        // land in the edge cells, where rays may miss them).
        let dims =
            [0, 1, 2].map(|k| (((hi[k] - lo[k]) / CELL).ceil() as usize).clamp(1, MAX_CELLS));
        let mut cells = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
        let cell_of =
            |x: f64, k: usize| (((x - lo[k]) / CELL).floor().max(0.0) as usize).min(dims[k] - 1);
        for (i, t) in geom.faces.iter().enumerate() {
            let (mut a, mut b) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for &v in t {
                for k in 0..3 {
                    a[k] = a[k].min(verts[v][k] - grow);
                    b[k] = b[k].max(verts[v][k] + grow);
                }
            }
            let (a, b) = (
                [0, 1, 2].map(|k| cell_of(a[k], k)),
                [0, 1, 2].map(|k| cell_of(b[k], k)),
            );
            for x in a[0]..=b[0] {
                for y in a[1]..=b[1] {
                    for z in a[2]..=b[2] {
                        cells[(x * dims[1] + y) * dims[2] + z].push(i as u32);
                    }
                }
            }
        }
        Self {
            verts,
            geom,
            lo,
            dims,
            cells,
        }
    }

    fn cell(&self, p: [f64; 3]) -> Option<usize> {
        let mut idx = [0usize; 3];
        for k in 0..3 {
            let c = ((p[k] - self.lo[k]) / CELL).floor();
            if c < 0.0 || c >= self.dims[k] as f64 {
                return None;
            }
            idx[k] = c as usize;
        }
        Some((idx[0] * self.dims[1] + idx[1]) * self.dims[2] + idx[2])
    }

    /// The first hit of the ray `p + t d` (`d` unit) for 0 < t ≤ `max_t`.
    fn cast(&self, p: [f64; 3], d: [f64; 3], max_t: f64, seen: &mut Vec<u32>) -> Option<Hit> {
        seen.clear();
        let mut best: Option<Hit> = None;
        let step = CELL / 2.0;
        let mut s = 0.0;
        while s <= max_t + step {
            if best.is_some_and(|h| h.t <= s - step) {
                break;
            }
            if let Some(c) = self.cell(axpy(p, s, d)) {
                for &f in &self.cells[c] {
                    if seen.contains(&f) {
                        continue;
                    }
                    seen.push(f);
                    if let Some(h) = self.intersect(f as usize, p, d)
                        && h.t <= max_t
                        && best.is_none_or(|b| h.t < b.t)
                    {
                        best = Some(h);
                    }
                }
            }
            s += step;
        }
        best
    }

    /// Möller–Trumbore, both sides.
    fn intersect(&self, f: usize, p: [f64; 3], d: [f64; 3]) -> Option<Hit> {
        let t = self.geom.faces[f];
        let (a, b, c) = (self.verts[t[0]], self.verts[t[1]], self.verts[t[2]]);
        let (e1, e2) = (sub(b, a), sub(c, a));
        let h = cross(d, e2);
        let det = dot(e1, h);
        if det.abs() < 1e-14 {
            return None;
        }
        let inv = 1.0 / det;
        let s = sub(p, a);
        let u = dot(s, h) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let q = cross(s, e1);
        let v = dot(d, q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        let tt = dot(e2, q) * inv;
        if tt <= 1e-9 {
            return None;
        }
        let normal = cross(e1, e2).map(|x| x * self.geom.outward);
        Some(Hit {
            t: tt,
            face: f,
            bary: [1.0 - u - v, u, v],
            entering: dot(normal, d) < 0.0,
        })
    }
}

/// The correspondence of one object point: `None` when it has none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corr {
    /// Signed distance along the ray (negative: the point is inside the hand).
    pub dist: f64,
    /// The hand point at rest, canonical.
    pub hand: [f64; 3],
    /// The ray's direction (the normal, or its opposite inside the hand).
    pub dir: [f64; 3],
}

/// The correspondences of `points` with unit `normals` against one posed hand
/// (`verts`), before the concavity check.
pub fn frame_field(
    geom: &HandGeometry,
    verts: &[[f64; 3]],
    points: &[[f64; 3]],
    normals: &[[f64; 3]],
    threshold: f64,
) -> Vec<Option<Corr>> {
    let buckets = Buckets::new(verts, geom);
    let hi = [0, 1, 2].map(|k| buckets.lo[k] + buckets.dims[k] as f64 * CELL);
    let mut seen = Vec::new();
    points
        .iter()
        .zip(normals)
        .map(|(&p, &n)| {
            // Too far from the hand's bounds for any ray to reach it.
            let gap: f64 = (0..3)
                .map(|k| (buckets.lo[k] - p[k]).max(p[k] - hi[k]).max(0.0).powi(2))
                .sum::<f64>()
                .sqrt();
            if gap > threshold {
                return None;
            }
            let out = buckets.cast(p, n, threshold, &mut seen);
            let (hit, dir, sign) = match out {
                Some(h) if !h.entering => {
                    // Inside the hand: TOCH's flipped normal.
                    let back = n.map(|x| -x);
                    (buckets.cast(p, back, threshold, &mut seen)?, back, -1.0)
                }
                Some(h) => (h, n, 1.0),
                None => return None,
            };
            Some(Corr {
                dist: sign * hit.t,
                hand: geom.canonical_point(hit.face, hit.bary),
                dir,
            })
        })
        .collect()
}

/// TOCH's field of a batch of motions: `verts` `[B, T, V, 3]` posed hands, `points` and
/// `normals` `[B, N, 3]` on `field`'s rows (one per motion). Returns the mask `[B, T, N]`,
/// the canonical hand points `[B, T, N, 3]` (zero where the mask is not set) and the
/// signed distances `[B, T, N]` (likewise), f64 on the CPU.
pub fn correspondence(
    geom: &HandGeometry,
    verts: &Tensor,
    points: &Tensor,
    normals: &Tensor,
    field: &GridSdf,
    threshold: f64,
) -> Result<(Tensor, Tensor, Tensor), RefinerError> {
    let s = verts.size();
    let (b, t) = (s[0], s[1]);
    let n = points.size()[1];
    if s.len() != 4 || points.size() != [b, n, 3] || normals.size() != [b, n, 3] {
        return Err(RefinerError::Input(format!(
            "TOCH's field takes [B, T, V, 3] hands and [B, N, 3] points and normals; got {s:?}, {:?} and {:?}",
            points.size(),
            normals.size()
        )));
    }
    let vs = triples(verts)?;
    let (ps, ns) = (triples(points)?, triples(normals)?);
    let (bu, tu, nu, vu) = (b as usize, t as usize, n as usize, s[2] as usize);
    let per: Vec<Vec<Option<Corr>>> = (0..bu * tu)
        .into_par_iter()
        .map(|k| {
            let r = k / tu;
            frame_field(
                geom,
                &vs[k * vu..(k + 1) * vu],
                &ps[r * nu..(r + 1) * nu],
                &ns[r * nu..(r + 1) * nu],
                threshold,
            )
        })
        .collect();
    // The concavity check: three samples along each hit's ray, one lookup per row.
    let mut probes = vec![Vec::new(); bu];
    let mut owners = vec![Vec::new(); bu];
    for (k, frame) in per.iter().enumerate() {
        let r = k / tu;
        for (i, c) in frame.iter().enumerate() {
            if let Some(c) = c {
                let p = ps[r * nu + i];
                for q in 1..=3 {
                    probes[r].push(axpy(p, c.dist.abs() * q as f64 / 4.0, c.dir));
                }
                owners[r].push((k, i, c.dist < 0.0));
            }
        }
    }
    let most = probes.iter().map(Vec::len).max().unwrap_or(0).max(1);
    let mut flat = Vec::with_capacity(bu * most * 3);
    for r in &probes {
        for j in 0..most {
            flat.extend_from_slice(&r.get(j).copied().unwrap_or([0.0; 3]));
        }
    }
    let sd = Vec::<f64>::try_from(
        field
            .lookup(
                &Tensor::from_slice(&flat)
                    .view([b, most as i64, 3])
                    .to_kind(Kind::Double),
            )?
            .to_kind(Kind::Double)
            .to_device(Device::Cpu)
            .reshape([-1]),
    )?;
    let mut mask = vec![0.0f64; bu * tu * nu];
    let mut hand = vec![0.0f64; bu * tu * nu * 3];
    let mut dist = vec![0.0f64; bu * tu * nu];
    for (r, own) in owners.iter().enumerate() {
        for (j, &(k, i, inside)) in own.iter().enumerate() {
            let d = &sd[r * most + 3 * j..r * most + 3 * j + 3];
            // Outside the hand the ray crosses free space: entering the object means
            // the object hides the hand; inside, the ray runs in the object and leaving
            // it does.
            let concave = if inside {
                d.iter().any(|&x| x > CONCAVE_TOLERANCE)
            } else {
                d.iter().any(|&x| x < -CONCAVE_TOLERANCE)
            };
            if concave {
                continue;
            }
            let Some(c) = per[k][i] else { continue };
            let at = k * nu + i;
            mask[at] = 1.0;
            dist[at] = c.dist;
            hand[3 * at..3 * at + 3].copy_from_slice(&c.hand);
        }
    }
    Ok((
        Tensor::from_slice(&mask).view([b, t, n]),
        Tensor::from_slice(&hand).view([b, t, n, 3]),
        Tensor::from_slice(&dist).view([b, t, n]),
    ))
}
