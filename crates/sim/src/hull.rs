//! Convex hulls with a faster support-point search and the same answers.
//!
//! Rapier finds a convex polyhedron's support point (the vertex farthest along a
//! direction) by visiting every vertex in order, scalar. GJK and EPA ask for it several
//! times per contact pair and step, and the objects' exact hulls carry thousands of
//! vertices (a 4 cm ball's: 13 000), so in the lift test this one loop was the largest
//! cost (profiled: a quarter of an evaluation's time). [`FastHull`] wraps the same
//! [`ConvexPolyhedron`] and answers the support query from the points laid out per
//! coordinate, in blocks the compiler vectorises, skipping blocks whose bounding sphere
//! cannot reach the best point found so far (a hull of fewer than 512 vertices, such as
//! a hand link's, in one vectorised pass: there the scan was cheap already). The answer is the same vertex as rapier's:
//! each dot product is computed with rapier's operations in rapier's order (so rounded
//! identically), and among equal maxima the one with the lowest index wins, as in its
//! strict-greater scan. Its world bounding box (asked for every moving collider every
//! step) transforms the points eight at a time with the operations of rapier's
//! `pose * point` in their order, so it is rapier's box to the bit. Everything else
//! (contact features, mass, queries) is the wrapped polyhedron's own, so a world built
//! from these shapes steps bit for bit as one built from the originals.

use rapier3d::parry::bounding_volume::{Aabb, BoundingSphere};
use rapier3d::parry::mass_properties::MassProperties;
use rapier3d::parry::math::{Pose, Real, Vector};
use rapier3d::parry::query::{PointProjection, PointQuery, Ray, RayCast, RayIntersection};
use rapier3d::parry::shape::{
    ConvexPolyhedron, FeatureId, PolygonalFeature, PolygonalFeatureMap, Shape, ShapeType,
    SharedShape, SubShapeId, SupportMap, TypedShape,
};

/// Points per block: a block is skipped or scanned whole.
const BLOCK: usize = 32;
/// Lanes of the vectorised scans.
const LANES: usize = 8;
/// Hulls of fewer points are scanned whole, in one flat pass: blocks pay off above.
const BLOCKED: usize = 512;

/// A [`ConvexPolyhedron`] whose support point and world bounding box are computed
/// faster with the same results (see the module's docs); every other query is the
/// polyhedron's.
#[derive(Clone, Debug)]
pub struct FastHull {
    inner: ConvexPolyhedron,
    /// The points' coordinates, block after block: blocks are the leaves of a median
    /// split along the longest axis, so each is compact; the last is padded by
    /// repeating its first point.
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    /// Each slot's vertex index in the polyhedron (empty for a hull kept flat: then the
    /// slots are the vertices in order, padded with vertex 0).
    ids: Vec<i32>,
    /// Per block (one entry each; none for a hull kept flat): its points' centroid and
    /// the largest distance from it, inflated so that `c·d + r·|d|` bounds every rounded
    /// dot product in the block from above.
    cx: Vec<f32>,
    cy: Vec<f32>,
    cz: Vec<f32>,
    radius: Vec<f32>,
}

/// Orders `ids` so that every run of [`BLOCK`] is a leaf of a median split along the
/// longest axis of the points it holds.
fn split(pts: &[Vector], ids: &mut [i32]) {
    if ids.len() <= BLOCK {
        return;
    }
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for &i in ids.iter() {
        let p = pts[i as usize];
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let axis = (0..3)
        .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
        .unwrap_or(0);
    // Split at a multiple of BLOCK, so only the last leaf is short.
    let mid = (ids.len() / BLOCK).div_ceil(2) * BLOCK;
    ids.select_nth_unstable_by(mid, |&a, &b| {
        pts[a as usize][axis].total_cmp(&pts[b as usize][axis])
    });
    let (left, right) = ids.split_at_mut(mid);
    split(pts, left);
    split(pts, right);
}

impl FastHull {
    /// Wraps `hull`; its points are copied once.
    pub fn new(hull: ConvexPolyhedron) -> Self {
        let pts = hull.points();
        if pts.len() < BLOCKED {
            // Few points: one flat pass, in the polyhedron's order, padded with vertex 0.
            let at = |i: usize| pts.get(i).unwrap_or(&pts[0]);
            let cap = pts.len().div_ceil(LANES) * LANES;
            return Self {
                xs: (0..cap).map(|i| at(i).x).collect(),
                ys: (0..cap).map(|i| at(i).y).collect(),
                zs: (0..cap).map(|i| at(i).z).collect(),
                ids: Vec::new(),
                cx: Vec::new(),
                cy: Vec::new(),
                cz: Vec::new(),
                radius: Vec::new(),
                inner: hull,
            };
        }
        let mut order: Vec<i32> = (0..pts.len() as i32).collect();
        split(pts, &mut order);
        let blocks = pts.len().div_ceil(BLOCK);
        let cap = blocks * BLOCK;
        let (mut xs, mut ys, mut zs, mut ids) = (
            Vec::with_capacity(cap),
            Vec::with_capacity(cap),
            Vec::with_capacity(cap),
            Vec::with_capacity(cap),
        );
        let (mut cx, mut cy, mut cz, mut radius) = (
            Vec::with_capacity(blocks),
            Vec::with_capacity(blocks),
            Vec::with_capacity(blocks),
            Vec::with_capacity(blocks),
        );
        for run in order.chunks(BLOCK) {
            for k in 0..BLOCK {
                let i = *run.get(k).unwrap_or(&run[0]);
                let p = pts[i as usize];
                xs.push(p.x);
                ys.push(p.y);
                zs.push(p.z);
                ids.push(i);
            }
            let n = run.len() as f64;
            let at = |i: i32, a: usize| f64::from(pts[i as usize][a]);
            let c = [0, 1, 2].map(|a| run.iter().map(|&i| at(i, a)).sum::<f64>() / n);
            let r = run
                .iter()
                .map(|&i| {
                    (0..3)
                        .map(|a| (at(i, a) - c[a]).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .fold(0.0, f64::max);
            // The inflation covers the f32 roundings of the points' dot products, of the
            // centre and of the bound itself (each a few ulps of the block's reach from
            // the origin) a hundred times over.
            let reach = (0..3).map(|a| c[a] * c[a]).sum::<f64>().sqrt() + r;
            cx.push(c[0] as f32);
            cy.push(c[1] as f32);
            cz.push(c[2] as f32);
            radius.push((r + 1e-5 * reach) as f32);
        }
        Self {
            inner: hull,
            xs,
            ys,
            zs,
            ids,
            cx,
            cy,
            cz,
            radius,
        }
    }

    /// The wrapped polyhedron.
    pub fn polyhedron(&self) -> &ConvexPolyhedron {
        &self.inner
    }

    /// The index of the support point in `dir`: the first vertex whose dot product with
    /// `dir` is the largest, as rapier's scan picks it.
    pub fn support_index(&self, dir: Vector) -> usize {
        // Rapier starts from vertex 0 and replaces it on a strictly greater value (so a
        // NaN there is never replaced, and later NaNs are never taken): the answer is the
        // lowest index among the largest values that are numbers.
        let p0 = self.inner.points()[0];
        let first = p0.x * dir.x + p0.y * dir.y + p0.z * dir.z;
        if first.is_nan() {
            return 0;
        }
        if self.radius.is_empty() {
            return self.flat(dir);
        }
        let mut best = (first, 0);
        let blocks = self.radius.len();
        let norm = (f64::from(dir.x).powi(2) + f64::from(dir.y).powi(2) + f64::from(dir.z).powi(2))
            .sqrt() as f32;
        // Bounds are trusted only where no product can overflow or vanish.
        if !(1e-20..1e15).contains(&norm) {
            for b in 0..blocks {
                best = self.scan(b, dir, best);
            }
            return best.1 as usize;
        }
        let bound = |b: usize| {
            (self.cx[b] * dir.x + self.cy[b] * dir.y + self.cz[b] * dir.z) + self.radius[b] * norm
        };
        // The block that may reach farthest first: its best point then lets most others
        // be skipped. (Its value first, vectorised; then where it is.)
        let mut lanes = [f32::NEG_INFINITY; LANES];
        for k in (0..blocks).step_by(LANES) {
            for l in 0..LANES.min(blocks - k) {
                let v = bound(k + l);
                lanes[l] = if v > lanes[l] { v } else { lanes[l] };
            }
        }
        let reach = lanes
            .iter()
            .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
        let top = (0..blocks).position(|b| bound(b) == reach).unwrap_or(0);
        best = self.scan(top, dir, best);
        for b in 0..blocks {
            if b != top && bound(b) >= best.0 {
                best = self.scan(b, dir, best);
            }
        }
        best.1 as usize
    }

    /// The world-space bounding box at `pos`, the same as rapier's
    /// (`ConvexPolyhedron::aabb`): every point transformed with the operations of
    /// `pos * p` in their order (glam's SSE2 quaternion rotation, then the translation),
    /// eight at a time, their minimum and maximum.
    #[cfg(all(target_arch = "x86_64", not(target_feature = "fma")))]
    fn aabb(&self, pos: &Pose) -> Aabb {
        let (q, t) = (pos.rotation, pos.translation);
        let (qx, qy, qz, w) = (q.x, q.y, q.z, q.w);
        let s = w * w - ((qx * qx + qy * qy) + qz * qz);
        let w2 = w * 2.0;
        let (xs, _) = self.xs.as_chunks::<LANES>();
        let (ys, _) = self.ys.as_chunks::<LANES>();
        let (zs, _) = self.zs.as_chunks::<LANES>();
        let mut lo = [[f32::INFINITY; LANES]; 3];
        let mut hi = [[f32::NEG_INFINITY; LANES]; 3];
        for k in 0..xs.len() {
            for l in 0..LANES {
                let (px, py, pz) = (xs[k][l], ys[k][l], zs[k][l]);
                let d2 = ((px * qx + py * qy) + pz * qz) * 2.0;
                let c = [qy * pz - py * qz, qz * px - pz * qx, qx * py - px * qy];
                let v = [
                    ((px * s + qx * d2) + c[0] * w2) + t.x,
                    ((py * s + qy * d2) + c[1] * w2) + t.y,
                    ((pz * s + qz * d2) + c[2] * w2) + t.z,
                ];
                for a in 0..3 {
                    lo[a][l] = if v[a] < lo[a][l] { v[a] } else { lo[a][l] };
                    hi[a][l] = if v[a] > hi[a][l] { v[a] } else { hi[a][l] };
                }
            }
        }
        let min = lo.map(|r| {
            r.iter()
                .fold(f32::INFINITY, |m, &v| if v < m { v } else { m })
        });
        let max = hi.map(|r| {
            r.iter()
                .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m })
        });
        Aabb::new(Vector::from(min), Vector::from(max))
    }

    /// Elsewhere glam's rotation may fuse or order its operations differently: rapier's
    /// own box.
    #[cfg(not(all(target_arch = "x86_64", not(target_feature = "fma"))))]
    fn aabb(&self, pos: &Pose) -> Aabb {
        self.inner.compute_aabb(pos)
    }

    /// The support index of a hull kept flat: the largest value in one vectorised pass,
    /// then the first vertex that has it.
    fn flat(&self, dir: Vector) -> usize {
        let (xs, _) = self.xs.as_chunks::<LANES>();
        let (ys, _) = self.ys.as_chunks::<LANES>();
        let (zs, _) = self.zs.as_chunks::<LANES>();
        let dots = |k: usize| -> [f32; LANES] {
            // rapier's dot product: the same operations in the same order.
            std::array::from_fn(|l| xs[k][l] * dir.x + ys[k][l] * dir.y + zs[k][l] * dir.z)
        };
        let mut lanes = [f32::NEG_INFINITY; LANES];
        for k in 0..xs.len() {
            let v = dots(k);
            for l in 0..LANES {
                lanes[l] = if v[l] > lanes[l] { v[l] } else { lanes[l] };
            }
        }
        let top = lanes
            .iter()
            .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
        (0..xs.len())
            .find_map(|k| {
                dots(k)
                    .iter()
                    .position(|&v| v == top)
                    .map(|l| k * LANES + l)
            })
            .unwrap_or(0)
    }

    /// `best` updated with block `b`'s points: the largest value, the lowest index
    /// among equals. Written as separate passes of plain arithmetic and selects, which
    /// the compiler turns into packed instructions.
    #[inline]
    fn scan(&self, b: usize, dir: Vector, best: (f32, i32)) -> (f32, i32) {
        let (x, y, z, ids) = (
            &self.xs.as_chunks::<BLOCK>().0[b],
            &self.ys.as_chunks::<BLOCK>().0[b],
            &self.zs.as_chunks::<BLOCK>().0[b],
            &self.ids.as_chunks::<BLOCK>().0[b],
        );
        let mut dots = [0.0f32; BLOCK];
        for k in 0..BLOCK {
            // rapier's dot product: the same operations in the same order.
            dots[k] = x[k] * dir.x + y[k] * dir.y + z[k] * dir.z;
        }
        let mut lanes = [f32::NEG_INFINITY; LANES];
        for k in (0..BLOCK).step_by(LANES) {
            for l in 0..LANES {
                let v = dots[k + l];
                lanes[l] = if v > lanes[l] { v } else { lanes[l] };
            }
        }
        let top = lanes
            .iter()
            .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m });
        if top < best.0 {
            return best;
        }
        let mut first = [i32::MAX; LANES];
        for k in (0..BLOCK).step_by(LANES) {
            for l in 0..LANES {
                let i = if dots[k + l] == top {
                    ids[k + l]
                } else {
                    i32::MAX
                };
                first[l] = first[l].min(i);
            }
        }
        let first = first.iter().fold(i32::MAX, |m, &i| m.min(i));
        if top > best.0 {
            (top, first)
        } else {
            (top, first.min(best.1))
        }
    }
}

/// `shape` with every convex polyhedron (alone or a compound's part) wrapped in a
/// [`FastHull`]; other shapes unchanged. The compound keeps its parts' order and poses.
pub fn fast(shape: &SharedShape) -> SharedShape {
    let one = |s: &SharedShape| match s.as_convex_polyhedron() {
        Some(h) => SharedShape::new(FastHull::new(h.clone())),
        None => s.clone(),
    };
    match shape.as_compound() {
        Some(c) => SharedShape::compound(c.shapes().iter().map(|(p, s)| (*p, one(s))).collect()),
        None => one(shape),
    }
}

impl SupportMap for FastHull {
    fn local_support_point(&self, dir: Vector) -> Vector {
        self.inner.points()[self.support_index(dir)]
    }
}

impl PolygonalFeatureMap for FastHull {
    fn local_support_feature(&self, dir: Vector, out_feature: &mut PolygonalFeature) {
        self.inner.local_support_feature(dir, out_feature)
    }

    fn is_convex_polyhedron(&self) -> bool {
        true
    }
}

impl PointQuery for FastHull {
    fn project_local_point(&self, point: Vector, solid: bool) -> PointProjection {
        self.inner.project_local_point(point, solid)
    }

    fn project_local_point_and_get_feature(&self, point: Vector) -> (PointProjection, FeatureId) {
        self.inner.project_local_point_and_get_feature(point)
    }
}

impl RayCast for FastHull {
    fn cast_local_ray_and_get_normal(
        &self,
        ray: &Ray,
        max_time_of_impact: Real,
        solid: bool,
    ) -> Option<RayIntersection> {
        self.inner
            .cast_local_ray_and_get_normal(ray, max_time_of_impact, solid)
    }
}

impl Shape for FastHull {
    fn compute_local_aabb(&self) -> Aabb {
        self.inner.compute_local_aabb()
    }

    fn compute_local_bounding_sphere(&self) -> BoundingSphere {
        self.inner.compute_local_bounding_sphere()
    }

    fn clone_dyn(&self) -> Box<dyn Shape> {
        Box::new(self.clone())
    }

    fn scale_dyn(&self, scale: Vector, _num_subdivisions: u32) -> Option<Box<dyn Shape>> {
        Some(Box::new(Self::new(self.inner.clone().scaled(scale)?)))
    }

    fn compute_aabb(&self, position: &Pose) -> Aabb {
        self.aabb(position)
    }

    fn mass_properties(&self, density: Real) -> MassProperties {
        self.inner.mass_properties(density)
    }

    fn shape_type(&self) -> ShapeType {
        ShapeType::Custom
    }

    fn as_typed_shape(&self) -> TypedShape<'_> {
        TypedShape::Custom(self)
    }

    fn ccd_thickness(&self) -> Real {
        self.inner.ccd_thickness()
    }

    fn ccd_angular_thickness(&self) -> Real {
        self.inner.ccd_angular_thickness()
    }

    fn is_convex(&self) -> bool {
        true
    }

    fn as_support_map(&self) -> Option<&dyn SupportMap> {
        Some(self as &dyn SupportMap)
    }

    fn as_polygonal_feature_map(&self) -> Option<(&dyn PolygonalFeatureMap, Real)> {
        Some((self as &dyn PolygonalFeatureMap, 0.0))
    }

    fn feature_normal_at_point(
        &self,
        subshape: SubShapeId,
        feature: FeatureId,
        point: Vector,
    ) -> Option<Vector> {
        self.inner.feature_normal_at_point(subshape, feature, point)
    }
}
