//! The grid SDF: the exact field sampled on a regular lattice, interpolated trilinearly
//! and differentiably through libtorch's `grid_sample`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;

use tch::{Device, Kind, Tensor};

use crate::{ExactSdf, SdfError, mesh_hash};
use mesh::TriMesh;
use util::SplitMix;

const FORMAT: &str = "tpgp-grid-sdf";
const VERSION: i64 = 1;
/// Outside the grid box the distance to the box is sqrt(|d|² + ε²) − ε: zero inside the
/// box with a zero (not NaN) gradient, and within 1 µm of |d| everywhere.
const OUTSIDE_EPS: f64 = 1e-6;

/// One object's grid on the CPU: values at the lattice points `lo + (i, j, k)·h`.
#[derive(Debug, Clone, PartialEq)]
pub struct GridData {
    pub lo: [f64; 3],
    pub h: f64,
    /// Points per axis (x, y, z).
    pub dims: [usize; 3],
    /// Signed distances, x fastest, metres.
    pub values: Vec<f32>,
}

impl GridData {
    /// Samples `exact` on the lattice covering its mesh's bounds plus `margin`, with
    /// spacing `h`, or with exactly `dims` points per axis when given (so several objects
    /// can share one batched grid; the box then extends beyond the margin).
    pub fn sample(
        exact: &ExactSdf,
        h: f64,
        margin: f64,
        dims: Option<[usize; 3]>,
    ) -> Result<Self, SdfError> {
        if !(h.is_finite() && h > 0.0 && margin.is_finite() && margin >= 0.0) {
            return Err(SdfError::Grid(format!(
                "cell {h} m and margin {margin} m must be positive"
            )));
        }
        let (blo, bhi) = exact.bounds();
        let lo = blo.map(|x| x - margin);
        let need = [0, 1, 2].map(|k| ((bhi[k] + margin - lo[k]) / h).ceil() as usize + 1);
        let dims = match dims {
            Some(d) if (0..3).all(|k| d[k] >= need[k]) => d,
            Some(d) => {
                return Err(SdfError::Grid(format!(
                    "dims {d:?} are smaller than the {need:?} this object needs"
                )));
            }
            None => need,
        };
        let n = dims[0] * dims[1] * dims[2];
        if n > 64_000_000 {
            return Err(SdfError::Grid(format!(
                "{dims:?} = {n} samples is too many; use a larger cell"
            )));
        }
        let pts: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let (x, y, z) = (
                    i % dims[0],
                    (i / dims[0]) % dims[1],
                    i / (dims[0] * dims[1]),
                );
                [
                    lo[0] + x as f64 * h,
                    lo[1] + y as f64 * h,
                    lo[2] + z as f64 * h,
                ]
            })
            .collect();
        let values = exact
            .distance_many(&pts)
            .into_iter()
            .map(|d| d as f32)
            .collect();
        Ok(Self {
            lo,
            h,
            dims,
            values,
        })
    }

    /// Upper corner of the lattice.
    pub fn hi(&self) -> [f64; 3] {
        [0, 1, 2].map(|k| self.lo[k] + (self.dims[k] - 1) as f64 * self.h)
    }

    /// Trilinear interpolation on the CPU, with the same outside rule as the tensor
    /// lookup (distance to the box plus the boundary value).
    pub fn value_at(&self, p: [f64; 3]) -> f64 {
        self.value_and_gradient(p).0
    }

    /// The interpolated field and its gradient at `p` — what [`GridSdf::lookup`]
    /// computes per point. Inside the box the gradient is trilinear interpolation's
    /// (one-sided on cell faces, from the cell `floor` picks); outside, the clamped axes
    /// contribute only the distance-to-box term. A non-finite `p` gives NaN.
    pub fn value_and_gradient(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        Prepared::new(self).eval(p)
    }

    /// Points on the zero level set inside the box `region` (lower, upper corner): every
    /// lattice node within 0.9 h of the surface, moved onto it by Newton steps along the
    /// interpolated gradient, kept where it lands within 0.1 h of it and thinned to one
    /// point per cube of side `spacing` and facing (the outward normal's main axis and
    /// sign; the first in lattice order). Both faces of a wall as thin as two cells get
    /// points, which is what a penetration test of a thin shell needs. Deterministic;
    /// `[]` when the region misses the surface.
    pub fn surface_points(&self, region: ([f64; 3], [f64; 3]), spacing: f64) -> Vec<[f64; 3]> {
        let (rlo, rhi) = region;
        if !(spacing.is_finite() && spacing > 0.0) || rlo.iter().chain(&rhi).any(|x| !x.is_finite())
        {
            return Vec::new();
        }
        let h = self.h;
        let range = |k: usize| {
            let a = ((rlo[k] - self.lo[k]) / h).floor().max(0.0) as usize;
            let b = (((rhi[k] - self.lo[k]) / h).ceil().max(0.0) as usize).min(self.dims[k] - 1);
            a..=b
        };
        let prepared = Prepared::new(self);
        let mut seen = std::collections::HashSet::new();
        let mut out = Vec::new();
        for z in range(2) {
            for y in range(1) {
                for x in range(0) {
                    let v = self.values[x + self.dims[0] * (y + self.dims[1] * z)] as f64;
                    if v.abs() >= 0.9 * h {
                        continue;
                    }
                    let mut p = [
                        self.lo[0] + x as f64 * h,
                        self.lo[1] + y as f64 * h,
                        self.lo[2] + z as f64 * h,
                    ];
                    let mut d = v;
                    let mut facing = 0;
                    for _ in 0..3 {
                        let (_, g) = prepared.eval(p);
                        let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
                        if g2 < 1e-6 {
                            break;
                        }
                        // The outward normal's main axis and sign: a wall's two faces
                        // never share a cube of the thinning.
                        let k = (0..3)
                            .max_by(|&i, &j| g[i].abs().total_cmp(&g[j].abs()))
                            .unwrap_or(0);
                        facing = if g[k] > 0.0 {
                            k as i64 + 1
                        } else {
                            -(k as i64) - 1
                        };
                        p = [0, 1, 2].map(|k| p[k] - d * g[k] / g2);
                        d = prepared.eval(p).0;
                    }
                    if d.abs() > 0.1 * h || (0..3).any(|k| p[k] < rlo[k] || p[k] > rhi[k]) {
                        continue;
                    }
                    let cell = p.map(|c| (c / spacing).floor() as i64);
                    if seen.insert((cell, facing)) {
                        out.push(p);
                    }
                }
            }
        }
        out
    }

    /// Interpolation error against the exact field on `n` random points within `band`
    /// of the surface (where costs act): (max, mean) |grid − exact|, metres.
    pub fn error_against(&self, exact: &ExactSdf, band: f64, n: usize, seed: u64) -> (f64, f64) {
        let (blo, bhi) = exact.bounds();
        let lo = blo.map(|x| x - band);
        let hi = bhi.map(|x| x + band);
        let mut rng = SplitMix(seed);
        let (mut max, mut sum, mut count) = (0.0f64, 0.0, 0usize);
        let mut tries = 0;
        while count < n && tries < 200 * n {
            tries += 1;
            let p = rng.in_box(lo, hi);
            let d = exact.distance(p);
            if d.abs() > band {
                continue;
            }
            let e = (self.value_at(p) - d).abs();
            max = max.max(e);
            sum += e;
            count += 1;
        }
        (max, sum / count.max(1) as f64)
    }

    /// Writes the grid as an HDF5 cache file (atomically).
    pub fn save(&self, path: &Path, key: u64) -> Result<(), SdfError> {
        util::h5::write(path, |w| {
            w.array(
                "values",
                &[self.dims[2], self.dims[1], self.dims[0]],
                &self.values,
            )?;
            w.f64s("lo", &[3], &self.lo)?;
            w.attr_f64("h", self.h)?;
            w.attr_u64("mesh_key", key)?;
            w.attr("version", &VERSION)?;
            w.attr_str("format", FORMAT)
        })
        .map_err(SdfError::from)
    }

    /// Reads a cache file written by [`Self::save`], checking it belongs to `key`.
    pub fn load(path: &Path, key: u64) -> Result<Self, SdfError> {
        let r = util::h5::Reader::open(path)?;
        let fmt = r.attr_str("format")?;
        if fmt != FORMAT {
            return Err(r.err(format!("format is {fmt:?}, not {FORMAT:?}")).into());
        }
        let stored = r.attr_u64("mesh_key")?;
        if stored != key {
            return Err(r
                .err(format!("belongs to mesh {stored:016x}, not {key:016x}"))
                .into());
        }
        let (values, s) = r.f32s("values", &[None, None, None])?;
        if s.iter().any(|&d| d < 2) {
            return Err(r.err(format!("values has shape {s:?}")).into());
        }
        let (lo_v, _) = r.f64s("lo", &[Some(3)])?;
        let h = r.attr_f64("h")?;
        if !h.is_finite() || h <= 0.0 {
            return Err(r.err(format!("h is {h}")).into());
        }
        r.close()?;
        Ok(Self {
            lo: [lo_v[0], lo_v[1], lo_v[2]],
            h,
            dims: [s[2], s[1], s[0]],
            values,
        })
    }
}

/// An object's grid SDF as the planners and the grasp synthesiser use it (`grid.cell`,
/// `grid.margin`), from the cache folder when one is given.
pub fn planner_grid(
    mesh: &TriMesh,
    name: &str,
    cfg: &tpgp_config::GridConfig,
    cache: Option<&Path>,
) -> Result<GridData, SdfError> {
    Ok(match cache {
        Some(dir) => cached(mesh, name, cfg.cell, cfg.margin, None, dir)?.0,
        None => GridData::sample(&ExactSdf::new(mesh, name)?, cfg.cell, cfg.margin, None)?,
    })
}

/// A grid with the per-call constants of the interpolation hoisted out of the loop.
struct Prepared<'a> {
    g: &'a GridData,
    hi: [f64; 3],
    inv_h: f64,
    /// The largest lower-corner index per axis (dims − 2).
    last: [usize; 3],
    stride: [usize; 3],
}

impl<'a> Prepared<'a> {
    fn new(g: &'a GridData) -> Self {
        Self {
            g,
            hi: g.hi(),
            inv_h: 1.0 / g.h,
            last: g.dims.map(|d| d - 2),
            stride: [1, g.dims[0], g.dims[0] * g.dims[1]],
        }
    }

    /// Value and gradient at `p`. Written out per axis, the same floating-point
    /// operations in the same order as the array form it replaced (results are
    /// bit-identical), without the temporaries that form kept on the stack: it ran
    /// at about 50 ns a point.
    #[inline]
    fn eval(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        let [px, py, pz] = p;
        if !(px.is_finite() && py.is_finite() && pz.is_finite()) {
            return (f64::NAN, [f64::NAN; 3]);
        }
        let g = self.g;
        let [lx, ly, lz] = g.lo;
        let [hx, hy, hz] = self.hi;
        let (cx, cy, cz) = (px.clamp(lx, hx), py.clamp(ly, hy), pz.clamp(lz, hz));
        let (dx, dy, dz) = (px - cx, py - cy, pz - cz);
        let inv_h = self.inv_h;
        let (fx, fy, fz) = ((cx - lx) * inv_h, (cy - ly) * inv_h, (cz - lz) * inv_h);
        let ix = (fx as usize).min(self.last[0]);
        let iy = (fy as usize).min(self.last[1]);
        let iz = (fz as usize).min(self.last[2]);
        let (tx, ty, tz) = (fx - ix as f64, fy - iy as f64, fz - iz as f64);
        let [sx, sy, sz] = self.stride;
        let base = ix + sy * iy + sz * iz;
        // One bounds check for the cell's eight corners.
        let Some(cell) = g.values.get(base..=base + sz + sy + sx) else {
            return (f64::NAN, [f64::NAN; 3]);
        };
        let at = |o: usize| f64::from(cell[o]);
        let lerp = |a: f64, b: f64, w: f64| a + (b - a) * w;
        // Corners c_xyz; interpolate along x, then y, then z.
        let (c000, c100) = (at(0), at(sx));
        let (c010, c110) = (at(sy), at(sy + sx));
        let (c001, c101) = (at(sz), at(sz + sx));
        let (c011, c111) = (at(sz + sy), at(sz + sy + sx));
        let c00 = lerp(c000, c100, tx);
        let c10 = lerp(c010, c110, tx);
        let c01 = lerp(c001, c101, tx);
        let c11 = lerp(c011, c111, tx);
        let c0 = lerp(c00, c10, ty);
        let c1 = lerp(c01, c11, ty);
        let v = lerp(c0, c1, tz);
        let gx = lerp(
            lerp(c100 - c000, c110 - c010, ty),
            lerp(c101 - c001, c111 - c011, ty),
            tz,
        );
        let gy = lerp(c10 - c00, c11 - c01, tz);
        let gz = c1 - c0;
        if dx == 0.0 && dy == 0.0 && dz == 0.0 {
            return (v, [gx * inv_h, gy * inv_h, gz * inv_h]);
        }
        let r = (dx * dx + dy * dy + dz * dz + OUTSIDE_EPS * OUTSIDE_EPS).sqrt();
        let axis = |gk: f64, dk: f64| {
            let interp = if dk == 0.0 { gk * inv_h } else { 0.0 };
            interp + dk / r
        };
        (
            v + r - OUTSIDE_EPS,
            [axis(gx, dx), axis(gy, dy), axis(gz, dz)],
        )
    }
}

/// Points per step of [`Prepared::eval_lanes`]: AVX-512's eight doubles.
const LANES: usize = 8;

/// Coordinates of [`LANES`] points, one array per axis.
type Lanes = [[f64; LANES]; 3];

impl Prepared<'_> {
    /// [`Self::eval`] of [`LANES`] points at once: lane by lane the same floating-point
    /// operations in the same order (so the same bits), laid out so that the compiler
    /// keeps the lanes in vector registers; the corners are gathered one by one. `None`
    /// when a point is not finite or a cell's corners fall outside the values: then
    /// [`Self::eval`] per point says what they are.
    #[inline(always)]
    fn eval_lanes(&self, p: &Lanes) -> Option<([f64; LANES], Lanes)> {
        let finite =
            (0..LANES).all(|l| p[0][l].is_finite() & p[1][l].is_finite() & p[2][l].is_finite());
        if !finite {
            return None;
        }
        let inv_h = self.inv_h;
        let mut d = [[0.0; LANES]; 3];
        let mut t = [[0.0; LANES]; 3];
        let mut base = [0usize; LANES];
        let stride = self.stride;
        for k in 0..3 {
            let (lo, hi, last) = (self.g.lo[k], self.hi[k], self.last[k] as i32);
            for l in 0..LANES {
                let x = p[k][l];
                // f64::clamp's two comparisons, written out so that they vectorise.
                let c = if x < lo { lo } else { x };
                let c = if c > hi { hi } else { c };
                d[k][l] = x - c;
                let f = (c - lo) * inv_h;
                // 0 ≤ f < 2³¹ (a grid has at most 64 million values), so the i32
                // truncation is `eval`'s usize one.
                let i = (f as i32).min(last);
                t[k][l] = f - f64::from(i);
                base[l] += stride[k] * i as usize;
            }
        }
        let [sx, sy, sz] = stride;
        let values = &self.g.values;
        if base.iter().any(|&b| b + sz + sy + sx >= values.len()) {
            return None;
        }
        // The eight corners c_xyz of each lane's cell.
        let corner = |o: usize| -> [f64; LANES] {
            let mut c = [0.0; LANES];
            for l in 0..LANES {
                c[l] = f64::from(values[base[l] + o]);
            }
            c
        };
        let (c000, c100) = (corner(0), corner(sx));
        let (c010, c110) = (corner(sy), corner(sy + sx));
        let (c001, c101) = (corner(sz), corner(sz + sx));
        let (c011, c111) = (corner(sz + sy), corner(sz + sy + sx));
        let mut v = [0.0; LANES];
        let mut g = [[0.0; LANES]; 3];
        for l in 0..LANES {
            let lerp = |a: f64, b: f64, w: f64| a + (b - a) * w;
            let (tx, ty, tz) = (t[0][l], t[1][l], t[2][l]);
            let c00 = lerp(c000[l], c100[l], tx);
            let c10 = lerp(c010[l], c110[l], tx);
            let c01 = lerp(c001[l], c101[l], tx);
            let c11 = lerp(c011[l], c111[l], tx);
            let c0 = lerp(c00, c10, ty);
            let c1 = lerp(c01, c11, ty);
            let val = lerp(c0, c1, tz);
            let gx = lerp(
                lerp(c100[l] - c000[l], c110[l] - c010[l], ty),
                lerp(c101[l] - c001[l], c111[l] - c011[l], ty),
                tz,
            );
            let gy = lerp(c10 - c00, c11 - c01, tz);
            let gz = c1 - c0;
            v[l] = val;
            (g[0][l], g[1][l], g[2][l]) = (gx * inv_h, gy * inv_h, gz * inv_h);
        }
        // Outside the box, `eval`'s other branch, on the lanes that take it; a block
        // wholly inside (most, near the object) skips its square root and divisions.
        let inside: [bool; LANES] =
            std::array::from_fn(|l| (d[0][l] == 0.0) & (d[1][l] == 0.0) & (d[2][l] == 0.0));
        if inside.contains(&false) {
            for l in 0..LANES {
                let (dx, dy, dz) = (d[0][l], d[1][l], d[2][l]);
                let r = (dx * dx + dy * dy + dz * dz + OUTSIDE_EPS * OUTSIDE_EPS).sqrt();
                // `eval`'s (dk == 0 ? gk·(1/h) : 0) + dk / r, gk·(1/h) being g's lane.
                let axis = |gk: f64, dk: f64| (if dk == 0.0 { gk } else { 0.0 }) + dk / r;
                let out = (
                    v[l] + r - OUTSIDE_EPS,
                    axis(g[0][l], dx),
                    axis(g[1][l], dy),
                    axis(g[2][l], dz),
                );
                if !inside[l] {
                    (v[l], g[0][l], g[1][l], g[2][l]) = out;
                }
            }
        }
        Some((v, g))
    }

    /// Values `v` and gradients `g` (`3 × v.len()`) of the flat points `q`, read and
    /// written through `up` and `down`: [`LANES`] points a step, the rest one by one.
    #[inline(always)]
    fn eval_into<T: Copy>(
        &self,
        q: &[T],
        v: &mut [T],
        g: &mut [T],
        up: &impl Fn(T) -> f64,
        down: &impl Fn(f64) -> T,
    ) {
        let one = |q: &[T], v: &mut T, g: &mut [T]| {
            let (val, grad) = self.eval([up(q[0]), up(q[1]), up(q[2])]);
            *v = down(val);
            for k in 0..3 {
                g[k] = down(grad[k]);
            }
        };
        let (qb, qr) = q.as_chunks::<{ 3 * LANES }>();
        let (vb, vr) = v.as_chunks_mut::<LANES>();
        let (gb, gr) = g.as_chunks_mut::<{ 3 * LANES }>();
        for ((qb, vb), gb) in qb.iter().zip(vb.iter_mut()).zip(gb.iter_mut()) {
            let mut p: Lanes = [[0.0; LANES]; 3];
            for l in 0..LANES {
                for k in 0..3 {
                    p[k][l] = up(qb[3 * l + k]);
                }
            }
            match self.eval_lanes(&p) {
                Some((val, grad)) => {
                    for l in 0..LANES {
                        vb[l] = down(val[l]);
                        for k in 0..3 {
                            gb[3 * l + k] = down(grad[k][l]);
                        }
                    }
                }
                None => {
                    for ((q, v), g) in qb
                        .chunks_exact(3)
                        .zip(vb.iter_mut())
                        .zip(gb.chunks_exact_mut(3))
                    {
                        one(q, v, g);
                    }
                }
            }
        }
        for ((q, v), g) in qr
            .chunks_exact(3)
            .zip(vr.iter_mut())
            .zip(gr.chunks_exact_mut(3))
        {
            one(q, v, g);
        }
    }

    /// [`Self::eval_into`] compiled for the widest vector unit the CPU has (the same
    /// operations without fused multiply-adds, so the same bits on every path).
    fn eval_many<T: Copy>(
        &self,
        q: &[T],
        v: &mut [T],
        g: &mut [T],
        up: &impl Fn(T) -> f64,
        down: &impl Fn(f64) -> T,
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F, checked just above.
                return unsafe { self.eval_avx512(q, v, g, up, down) };
            }
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2, checked just above.
                return unsafe { self.eval_avx2(q, v, g, up, down) };
            }
        }
        self.eval_into(q, v, g, up, down)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn eval_avx512<T: Copy>(
        &self,
        q: &[T],
        v: &mut [T],
        g: &mut [T],
        up: &impl Fn(T) -> f64,
        down: &impl Fn(f64) -> T,
    ) {
        self.eval_into(q, v, g, up, down)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn eval_avx2<T: Copy>(
        &self,
        q: &[T],
        v: &mut [T],
        g: &mut [T],
        up: &impl Fn(T) -> f64,
        down: &impl Fn(f64) -> T,
    ) {
        self.eval_into(q, v, g, up, down)
    }
}

/// Where a grid came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CacheOutcome {
    /// Read from the cache file.
    Hit(PathBuf),
    /// Built and written to the cache file.
    Built(PathBuf),
    /// The cache file was unreadable or stale; rebuilt and overwritten.
    Rebuilt { path: PathBuf, reason: String },
}

/// Builds the grid of `mesh`, or reads it from `cache_dir` when an entry for the same
/// mesh, cell, margin and dims exists. A corrupt entry is rebuilt, never trusted.
pub fn cached(
    mesh: &TriMesh,
    name: &str,
    h: f64,
    margin: f64,
    dims: Option<[usize; 3]>,
    cache_dir: &Path,
) -> Result<(GridData, CacheOutcome), SdfError> {
    let key = mesh_hash(mesh)
        ^ (h.to_bits().rotate_left(17))
        ^ (margin.to_bits().rotate_left(41))
        ^ dims.map_or(0, |d| {
            (d[0] as u64) << 40 | (d[1] as u64) << 20 | d[2] as u64
        });
    let path = cache_dir.join(format!("sdf-{key:016x}.h5"));
    let mut reason = None;
    if path.is_file() {
        match GridData::load(&path, key) {
            Ok(g) => return Ok((g, CacheOutcome::Hit(path))),
            Err(e) => reason = Some(e.to_string()),
        }
    }
    let exact = ExactSdf::new(mesh, name)?;
    let g = GridData::sample(&exact, h, margin, dims)?;
    std::fs::create_dir_all(cache_dir).map_err(|e| SdfError::Cache {
        path: cache_dir.to_owned(),
        message: e.to_string(),
    })?;
    g.save(&path, key)?;
    Ok((
        g,
        match reason {
            Some(reason) => CacheOutcome::Rebuilt { path, reason },
            None => CacheOutcome::Built(path),
        },
    ))
}

/// Values and gradients of flat points ([`GridSdf::evaluate_f32`]), or `None` where the
/// field evaluates through libtorch instead.
pub type Evaluated<T> = Option<(Vec<T>, Vec<T>)>;

/// How [`GridSdf::lookup`] evaluates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// Each point's value and gradient in Rust (rayon), joined to the autograd graph as
    /// `v + (p − p̄)·∇v` (exact value, exact first derivative). The CPU default: libtorch's
    /// CPU `grid_sampler_3d` and its backward are several times slower.
    Native,
    /// libtorch's `grid_sampler` on zero-padded lattices of one shared size; the default
    /// on CUDA, where the grid lives in GPU memory.
    Tensor,
}

/// The tensors of the [`Backend::Tensor`] path.
#[derive(Debug)]
struct Padded {
    data: Tensor, // [B, 1, D, H, W]
    lo: Tensor,   // [B, 1, 3]
    hi: Tensor,   // [B, 1, 3] each row's own upper corner (the clamp)
    span: Tensor, // [B, 1, 3] the padded lattice's extent (the normalisation)
}

/// One or more grids on a device, for differentiable lookups: row `b` of a batch
/// answers the points `[b, ..]`. Rows may hold different objects with different
/// lattices; a grid given several times is stored once.
#[derive(Debug)]
pub struct GridSdf {
    kind: Kind,
    device: Device,
    backend: Backend,
    grids: Arc<Vec<GridData>>,
    /// The grid of each row.
    rows: Vec<usize>,
    padded: Option<Padded>,
}

impl GridSdf {
    /// Uploads grids to `device` in precision `kind`, with the device's default backend
    /// ([`Backend::Native`] on the CPU, [`Backend::Tensor`] elsewhere).
    pub fn new(grids: &[&GridData], device: Device, kind: Kind) -> Result<Self, SdfError> {
        Self::with_backend(grids, device, kind, Self::default_backend(device))
    }

    /// [`Backend::Native`] on the CPU, [`Backend::Tensor`] elsewhere.
    pub fn default_backend(device: Device) -> Backend {
        if device == Device::Cpu {
            Backend::Native
        } else {
            Backend::Tensor
        }
    }

    /// As [`Self::new`] with a chosen backend (the native one needs the CPU).
    pub fn with_backend(
        grids: &[&GridData],
        device: Device,
        kind: Kind,
        backend: Backend,
    ) -> Result<Self, SdfError> {
        if grids.is_empty() {
            return Err(SdfError::Grid("no grids given".into()));
        }
        if backend == Backend::Native && device != Device::Cpu {
            return Err(SdfError::Grid(format!(
                "the native grid lookup runs on the CPU, not {device:?}"
            )));
        }
        if let Some(g) = grids.iter().find(|g| {
            g.dims.iter().any(|&d| d < 2) || g.values.len() != g.dims.iter().product::<usize>()
        }) {
            return Err(SdfError::Grid(format!(
                "a grid of dims {:?} holds {} values",
                g.dims,
                g.values.len()
            )));
        }
        let mut distinct: Vec<&GridData> = Vec::new();
        let rows: Vec<usize> = grids
            .iter()
            .map(
                |g| match distinct.iter().position(|d| std::ptr::eq(*d, *g)) {
                    Some(i) => i,
                    None => {
                        distinct.push(g);
                        distinct.len() - 1
                    }
                },
            )
            .collect();
        let grids: Arc<Vec<GridData>> = Arc::new(distinct.into_iter().cloned().collect());
        let padded = (backend == Backend::Tensor).then(|| pad(&grids, &rows, device, kind));
        Ok(Self {
            kind,
            device,
            backend,
            grids,
            rows,
            padded,
        })
    }

    pub fn batch(&self) -> i64 {
        self.rows.len() as i64
    }

    /// The precision the lookup answers in.
    pub fn kind(&self) -> Kind {
        self.kind
    }

    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The centre of each row's grid box, metres: for a planner grid (the object's
    /// bounds plus a margin on every side) its bounding box's centre, within half a cell.
    pub fn box_centres(&self) -> Vec<[f64; 3]> {
        self.rows
            .iter()
            .map(|&g| {
                let (lo, hi) = (self.grids[g].lo, self.grids[g].hi());
                [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]))
            })
            .collect()
    }

    /// Grid `i` of the batch, `copies` times, without copying the values (for scoring
    /// many candidates of one problem at once).
    pub fn repeat_row(&self, i: i64, copies: i64) -> Result<Self, SdfError> {
        if i < 0 || i >= self.batch() || copies < 1 {
            return Err(SdfError::Grid(format!(
                "row {i} × {copies} of a batch of {}",
                self.batch()
            )));
        }
        let ex = |t: &Tensor| {
            let mut s = t.size();
            s[0] = copies;
            t.narrow(0, i, 1).expand(s.as_slice(), false)
        };
        Ok(Self {
            kind: self.kind,
            device: self.device,
            backend: self.backend,
            grids: Arc::clone(&self.grids),
            rows: vec![self.rows[i as usize]; copies as usize],
            padded: self.padded.as_ref().map(|p| Padded {
                data: ex(&p.data),
                lo: ex(&p.lo),
                hi: ex(&p.hi),
                span: ex(&p.span),
            }),
        })
    }

    /// [`GridData::surface_points`] of row `i`'s grid.
    pub fn surface_points(
        &self,
        i: usize,
        region: ([f64; 3], [f64; 3]),
        spacing: f64,
    ) -> Result<Vec<[f64; 3]>, SdfError> {
        let g = self
            .rows
            .get(i)
            .ok_or_else(|| SdfError::Grid(format!("row {i} of a batch of {}", self.batch())))?;
        Ok(self.grids[*g].surface_points(region, spacing))
    }

    /// The rows `idx` of the batch, in that order (a planner drops samples that have
    /// stopped); the values are shared, not copied, on the native backend.
    pub fn select_rows(&self, idx: &[i64]) -> Result<Self, SdfError> {
        if let Some(&bad) = idx.iter().find(|&&i| i < 0 || i >= self.batch()) {
            return Err(SdfError::Grid(format!(
                "row {bad} of a batch of {}",
                self.batch()
            )));
        }
        if idx.is_empty() {
            return Err(SdfError::Grid("no rows selected".into()));
        }
        let t = Tensor::from_slice(idx).to_device(self.device);
        Ok(Self {
            kind: self.kind,
            device: self.device,
            backend: self.backend,
            grids: Arc::clone(&self.grids),
            rows: idx.iter().map(|&i| self.rows[i as usize]).collect(),
            padded: self.padded.as_ref().map(|p| Padded {
                data: p.data.index_select(0, &t),
                lo: p.lo.index_select(0, &t),
                hi: p.hi.index_select(0, &t),
                span: p.span.index_select(0, &t),
            }),
        })
    }

    /// Signed distances of points `[B, N, 3]` (grid b answers row b) → `[B, N]`,
    /// differentiable with respect to the points. Outside the grid box: the boundary
    /// value plus the distance to the box (so the field keeps growing away from it).
    pub fn lookup(&self, points: &Tensor) -> Result<Tensor, SdfError> {
        let s = points.size();
        if s.len() != 3 || s[0] != self.batch() || s[2] != 3 {
            return Err(SdfError::Grid(format!(
                "points must be [{}, N, 3], got {s:?}",
                self.batch()
            )));
        }
        let p = points.to_kind(self.kind);
        match &self.padded {
            Some(pad) => Ok(lookup_tensor(pad, &p)),
            None => self.lookup_native(&p),
        }
    }

    /// What the native lookup computes, on flat points instead of a tensor: the values
    /// (`[B·n]`) and gradients (`[B·n·3]`) of points `[B·n·3]`, row b's `n` points
    /// answered by grid b — for a caller that composes the lookup into its own pass.
    /// `Ok(None)` on the [`Backend::Tensor`] path.
    pub fn evaluate_f32(&self, pts: &[f32], n: usize) -> Result<Evaluated<f32>, SdfError> {
        self.check_flat(pts.len(), n)?;
        Ok(self
            .padded
            .is_none()
            .then(|| self.native(pts, n, f64::from, |a| a as f32)))
    }

    /// [`Self::evaluate_f32`] in double precision.
    pub fn evaluate_f64(&self, pts: &[f64], n: usize) -> Result<Evaluated<f64>, SdfError> {
        self.check_flat(pts.len(), n)?;
        Ok(self
            .padded
            .is_none()
            .then(|| self.native(pts, n, |a| a, |a| a)))
    }

    fn check_flat(&self, len: usize, n: usize) -> Result<(), SdfError> {
        if len != 3 * n * self.rows.len() {
            return Err(SdfError::Grid(format!(
                "{len} coordinates are not {} rows of {n} points",
                self.rows.len()
            )));
        }
        Ok(())
    }

    fn lookup_native(&self, p: &Tensor) -> Result<Tensor, SdfError> {
        let s = p.size();
        let n = s[1] as usize;
        let host = p.detach().to_device(Device::Cpu).contiguous().view([-1]);
        let torch = |e: tch::TchError| SdfError::Grid(format!("reading points: {e}"));
        let (v, g) = if self.kind == Kind::Double {
            let x: Vec<f64> = Vec::try_from(&host).map_err(torch)?;
            let (v, g) = self.native(&x, n, |a| a, |a| a);
            (Tensor::from_slice(&v), Tensor::from_slice(&g))
        } else {
            let x: Vec<f32> = Vec::try_from(&host.to_kind(Kind::Float)).map_err(torch)?;
            let (v, g) = self.native(&x, n, f64::from, |a| a as f32);
            (Tensor::from_slice(&v), Tensor::from_slice(&g))
        };
        let v = v.to_kind(self.kind).view([s[0], s[1]]);
        if !p.requires_grad() {
            return Ok(v);
        }
        let g = g.to_kind(self.kind).view([s[0], s[1], 3]);
        Ok(v + ((p - p.detach()) * g).sum_dim_intlist(&[-1i64][..], false, self.kind))
    }

    /// Values `[B·N]` and gradients `[B·N·3]` of flat points, row `k / n` by its grid.
    fn native<T: Copy + Send + Sync + Default>(
        &self,
        pts: &[T],
        n: usize,
        up: impl Fn(T) -> f64 + Sync,
        down: impl Fn(f64) -> T + Sync,
    ) -> (Vec<T>, Vec<T>) {
        let m = pts.len() / 3;
        let mut vals = vec![T::default(); m];
        let mut grads = vec![T::default(); 3 * m];
        const CHUNK: usize = 2048;
        // Below this many points one thread is faster than waking rayon's.
        const PARALLEL_FROM: usize = 1 << 17;
        let prepared: Vec<Prepared<'_>> = self.grids.iter().map(Prepared::new).collect();
        let (prepared, rows) = (&prepared, &self.rows);
        let per_row = n.max(1);
        // Points `first..first + v.len()`, all of one row (a chunk never straddles two).
        let work = |first: usize, v: &mut [T], g: &mut [T]| {
            let grid = &prepared[rows[first / per_row]];
            let q = &pts[3 * first..3 * (first + v.len())];
            grid.eval_many(q, v, g, &up, &down);
        };
        // Chunks of at most CHUNK points within each row of n.
        let row_chunks = |r: usize, v: &mut [T], g: &mut [T], parallel: bool| {
            let first = r * per_row;
            if parallel {
                v.par_chunks_mut(CHUNK)
                    .zip(g.par_chunks_mut(3 * CHUNK))
                    .enumerate()
                    .for_each(|(c, (v, g))| work(first + c * CHUNK, v, g));
            } else {
                for (c, (v, g)) in v.chunks_mut(CHUNK).zip(g.chunks_mut(3 * CHUNK)).enumerate() {
                    work(first + c * CHUNK, v, g);
                }
            }
        };
        if m < PARALLEL_FROM {
            for (r, (v, g)) in vals
                .chunks_mut(per_row)
                .zip(grads.chunks_mut(3 * per_row))
                .enumerate()
            {
                row_chunks(r, v, g, false);
            }
            return (vals, grads);
        }
        vals.par_chunks_mut(per_row)
            .zip(grads.par_chunks_mut(3 * per_row))
            .enumerate()
            .for_each(|(r, (v, g))| row_chunks(r, v, g, true));
        (vals, grads)
    }
}

/// Every row's lattice zero-padded to the largest dims, on `device`.
fn pad(grids: &[GridData], rows: &[usize], device: Device, kind: Kind) -> Padded {
    let dims = [0, 1, 2].map(|k| grids.iter().map(|g| g.dims[k]).max().unwrap_or(2));
    let per = dims[0] * dims[1] * dims[2];
    let mut all = vec![0f32; rows.len() * per];
    for (r, &gi) in rows.iter().enumerate() {
        let g = &grids[gi];
        let dst = &mut all[r * per..(r + 1) * per];
        for z in 0..g.dims[2] {
            for y in 0..g.dims[1] {
                let src = &g.values[g.dims[0] * (y + g.dims[1] * z)..][..g.dims[0]];
                dst[dims[0] * (y + dims[1] * z)..][..g.dims[0]].copy_from_slice(src);
            }
        }
    }
    let b = rows.len() as i64;
    let t = |v: Vec<f64>| {
        Tensor::from_slice(&v)
            .reshape([b, 1, 3])
            .to_kind(kind)
            .to_device(device)
    };
    let each =
        |f: &dyn Fn(&GridData) -> [f64; 3]| t(rows.iter().flat_map(|&g| f(&grids[g])).collect());
    Padded {
        data: Tensor::from_slice(&all)
            .reshape([b, 1, dims[2] as i64, dims[1] as i64, dims[0] as i64])
            .to_kind(kind)
            .to_device(device),
        lo: each(&|g| g.lo),
        hi: each(&|g| g.hi()),
        span: each(&|g| [0, 1, 2].map(|k| (dims[k] - 1) as f64 * g.h)),
    }
}

fn lookup_tensor(pad: &Padded, p: &Tensor) -> Tensor {
    let s = p.size();
    let pc = p.maximum(&pad.lo).minimum(&pad.hi);
    let d = p - &pc;
    // sqrt(|d|² + ε²) − ε: zero inside the box with a zero (not NaN) gradient.
    let outside = (d.square().sum_dim_intlist(&[-1i64][..], false, p.kind())
        + OUTSIDE_EPS * OUTSIDE_EPS)
        .sqrt()
        - OUTSIDE_EPS;
    let g = (&pc - &pad.lo) / &pad.span * 2.0 - 1.0;
    let g = g.reshape([s[0], 1, 1, s[1], 3]);
    // interpolation 0 = bilinear (trilinear in 3-D), padding 1 = border, align_corners.
    let v = pad.data.grid_sampler(&g, 0, 1, true).reshape([s[0], s[1]]);
    v + outside
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lattice of 9 × 7 × 11 values that no smooth field would give (so each corner
    /// matters), with its box corner off the origin.
    fn lattice() -> GridData {
        let dims = [9, 7, 11];
        let mut rng = SplitMix(7);
        let values = (0..dims.iter().product::<usize>())
            .map(|_| rng.uniform() as f32 - 0.5)
            .collect();
        GridData {
            lo: [-0.031, 0.017, -0.052],
            h: 0.004,
            dims,
            values,
        }
    }

    /// Points in and around the box: random, on lattice nodes and the upper faces
    /// exactly, outside along one, two and three axes, and not finite.
    fn points(g: &GridData) -> Vec<[f64; 3]> {
        let (lo, hi) = (g.lo, g.hi());
        let mut rng = SplitMix(11);
        let mut pts: Vec<[f64; 3]> = (0..3000)
            .map(|_| rng.in_box(lo.map(|x| x - 0.01), hi.map(|x| x + 0.01)))
            .collect();
        for i in 0..200 {
            let node = [0, 1, 2].map(|k| lo[k] + (i * (k + 3) % g.dims[k]) as f64 * g.h);
            pts.push(node);
            pts.push([hi[0], node[1], node[2]]);
            pts.push([node[0], hi[1], hi[2]]);
        }
        let odd = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e300];
        for (i, &x) in odd.iter().enumerate() {
            let at = 8 * i + 3;
            pts[at][i % 3] = x;
        }
        pts.push([0.0; 3]);
        pts
    }

    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    /// Every compiled form of the blocked lookup (portable, and on x86-64 the AVX2 and
    /// AVX-512 ones the CPU has) gives `eval`'s bits at every point, in f64 and through
    /// f32, including the tail that is not a whole block and the blocks with a point
    /// that is not finite.
    #[test]
    fn blocked_lookup_gives_the_scalar_bits_on_every_path() {
        let g = lattice();
        let prep = Prepared::new(&g);
        let pts = points(&g);
        let flat: Vec<f64> = pts.iter().flatten().copied().collect();
        let flat32: Vec<f32> = flat.iter().map(|&x| x as f32).collect();
        type Path = fn(&Prepared<'_>, &[f64], &mut [f64], &mut [f64]);
        type Path32 = fn(&Prepared<'_>, &[f32], &mut [f32], &mut [f32]);
        let mut paths: Vec<(&str, Path, Path32)> = vec![
            (
                "portable",
                |p, q, v, g| p.eval_into(q, v, g, &|a| a, &|a| a),
                |p, q, v, g| p.eval_into(q, v, g, &f64::from, &|a| a as f32),
            ),
            (
                "dispatched",
                |p, q, v, g| p.eval_many(q, v, g, &|a| a, &|a| a),
                |p, q, v, g| p.eval_many(q, v, g, &f64::from, &|a| a as f32),
            ),
        ];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                paths.push((
                    "avx2",
                    // SAFETY: the CPU has AVX2, checked above.
                    |p, q, v, g| unsafe { p.eval_avx2(q, v, g, &|a| a, &|a| a) },
                    |p, q, v, g| unsafe { p.eval_avx2(q, v, g, &f64::from, &|a| a as f32) },
                ));
            }
            if std::is_x86_feature_detected!("avx512f") {
                paths.push((
                    "avx512",
                    // SAFETY: the CPU has AVX-512F, checked above.
                    |p, q, v, g| unsafe { p.eval_avx512(q, v, g, &|a| a, &|a| a) },
                    |p, q, v, g| unsafe { p.eval_avx512(q, v, g, &f64::from, &|a| a as f32) },
                ));
            }
        }
        assert!(
            !pts.len().is_multiple_of(LANES),
            "the test needs a partial block"
        );
        for (name, path, path32) in paths {
            let n = pts.len();
            let (mut v, mut gr) = (vec![0.0; n], vec![0.0; 3 * n]);
            path(&prep, &flat, &mut v, &mut gr);
            let (mut v32, mut g32) = (vec![0.0f32; n], vec![0.0f32; 3 * n]);
            path32(&prep, &flat32, &mut v32, &mut g32);
            for i in 0..n {
                let (want, grad) = prep.eval(pts[i]);
                assert!(
                    same(v[i], want),
                    "{name}: value at {:?}: {} vs {want}",
                    pts[i],
                    v[i]
                );
                for k in 0..3 {
                    assert!(
                        same(gr[3 * i + k], grad[k]),
                        "{name}: gradient {k} at {:?}",
                        pts[i]
                    );
                }
                let p32 = [0, 1, 2].map(|k| f64::from(flat32[3 * i + k]));
                let (want, grad) = prep.eval(p32);
                let want32 = [want as f32, grad[0] as f32, grad[1] as f32, grad[2] as f32];
                let got32 = [v32[i], g32[3 * i], g32[3 * i + 1], g32[3 * i + 2]];
                for (a, b) in got32.iter().zip(want32) {
                    assert!(
                        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                        "{name}, f32: at {p32:?}: {got32:?} vs {want32:?}"
                    );
                }
            }
            // Some points must have taken each of eval's branches.
            assert!(v.iter().any(|x| x.is_nan()));
        }
    }
}
