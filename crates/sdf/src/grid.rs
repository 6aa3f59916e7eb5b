//! The grid SDF: the exact field sampled on a regular lattice, interpolated trilinearly
//! and differentiably through libtorch's `grid_sample`.

use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
use tch::{Device, Kind, Tensor};

use crate::{ExactSdf, SdfError, SplitMix, mesh_hash};
use mesh::TriMesh;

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
        let hi = self.hi();
        let pc = [0, 1, 2].map(|k| p[k].clamp(self.lo[k], hi[k]));
        let out = ((0..3).map(|k| (p[k] - pc[k]).powi(2)).sum::<f64>() + OUTSIDE_EPS * OUTSIDE_EPS)
            .sqrt()
            - OUTSIDE_EPS;
        let f = [0, 1, 2].map(|k| (pc[k] - self.lo[k]) / self.h);
        let i0 = [0, 1, 2].map(|k| (f[k].floor() as usize).min(self.dims[k] - 2));
        let t = [0, 1, 2].map(|k| f[k] - i0[k] as f64);
        let at = |x: usize, y: usize, z: usize| {
            f64::from(self.values[x + self.dims[0] * (y + self.dims[1] * z)])
        };
        let mut v = 0.0;
        for (dx, wx) in [(0, 1.0 - t[0]), (1, t[0])] {
            for (dy, wy) in [(0, 1.0 - t[1]), (1, t[1])] {
                for (dz, wz) in [(0, 1.0 - t[2]), (1, t[2])] {
                    v += wx * wy * wz * at(i0[0] + dx, i0[1] + dy, i0[2] + dz);
                }
            }
        }
        v + out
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
        let err = |e: hdf5::Error| SdfError::Cache {
            path: path.to_owned(),
            message: e.to_string(),
        };
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
        let write = || -> hdf5::Result<()> {
            let f = hdf5::File::create(&tmp)?;
            f.new_dataset::<f32>()
                .shape([self.dims[2], self.dims[1], self.dims[0]])
                .create("values")?
                .write_raw(&self.values)?;
            f.new_dataset::<f64>()
                .shape([3])
                .create("lo")?
                .write_raw(&self.lo[..])?;
            f.new_attr::<f64>()
                .shape(())
                .create("h")?
                .write_scalar(&self.h)?;
            f.new_attr::<u64>()
                .shape(())
                .create("mesh_key")?
                .write_scalar(&key)?;
            f.new_attr::<i64>()
                .shape(())
                .create("version")?
                .write_scalar(&VERSION)?;
            let fmt: VarLenUnicode = FORMAT
                .parse()
                .map_err(|_| hdf5::Error::from("format string"))?;
            f.new_attr::<VarLenUnicode>()
                .shape(())
                .create("format")?
                .write_scalar(&fmt)?;
            f.close()
        };
        write()
            .map_err(err)
            .and_then(|()| {
                std::fs::rename(&tmp, path).map_err(|e| SdfError::Cache {
                    path: path.to_owned(),
                    message: e.to_string(),
                })
            })
            .inspect_err(|_| {
                let _ = std::fs::remove_file(&tmp);
            })
    }

    /// Reads a cache file written by [`Self::save`], checking it belongs to `key`.
    pub fn load(path: &Path, key: u64) -> Result<Self, SdfError> {
        let err = |m: String| SdfError::Cache {
            path: path.to_owned(),
            message: m,
        };
        let f = hdf5::File::open(path).map_err(|e| err(format!("not readable ({e})")))?;
        let fmt = f
            .attr("format")
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .map_err(|e| err(e.to_string()))?;
        if fmt.as_str() != FORMAT {
            return Err(err(format!("format is {:?}, not {FORMAT:?}", fmt.as_str())));
        }
        let stored: u64 = f
            .attr("mesh_key")
            .and_then(|a| a.read_scalar())
            .map_err(|e| err(e.to_string()))?;
        if stored != key {
            return Err(err(format!(
                "belongs to mesh {stored:016x}, not {key:016x}"
            )));
        }
        let ds = f.dataset("values").map_err(|e| err(e.to_string()))?;
        let s = ds.shape();
        if s.len() != 3 || s.iter().any(|&d| d < 2) {
            return Err(err(format!("values has shape {s:?}")));
        }
        let values = ds.read_raw::<f32>().map_err(|e| err(e.to_string()))?;
        if values.iter().any(|v| !v.is_finite()) {
            return Err(err("values contain NaN or infinity".into()));
        }
        let lo_v = f
            .dataset("lo")
            .and_then(|d| d.read_raw::<f64>())
            .map_err(|e| err(e.to_string()))?;
        let h: f64 = f
            .attr("h")
            .and_then(|a| a.read_scalar())
            .map_err(|e| err(e.to_string()))?;
        if lo_v.len() != 3 || !h.is_finite() || h <= 0.0 {
            return Err(err("lo / h malformed".into()));
        }
        f.close().map_err(|e| err(e.to_string()))?;
        Ok(Self {
            lo: [lo_v[0], lo_v[1], lo_v[2]],
            h,
            dims: [s[2], s[1], s[0]],
            values,
        })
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

/// One or more grids of equal dims on a device, for differentiable lookups.
#[derive(Debug)]
pub struct GridSdf {
    data: Tensor, // [B, 1, D, H, W]
    lo: Tensor,   // [B, 1, 3]
    hi: Tensor,   // [B, 1, 3]
    dims: [usize; 3],
}

impl GridSdf {
    /// Uploads grids (all of equal dims) to `device` in precision `kind`.
    pub fn new(grids: &[&GridData], device: Device, kind: Kind) -> Result<Self, SdfError> {
        let first = grids
            .first()
            .ok_or_else(|| SdfError::Grid("no grids given".into()))?;
        let dims = first.dims;
        if let Some(g) = grids.iter().find(|g| g.dims != dims) {
            return Err(SdfError::Grid(format!(
                "grids of one batch must share dims: {:?} vs {:?} (build them with the same `dims`)",
                g.dims, dims
            )));
        }
        let b = grids.len() as i64;
        let all: Vec<f32> = grids
            .iter()
            .flat_map(|g| g.values.iter().copied())
            .collect();
        let data = Tensor::from_slice(&all)
            .reshape([b, 1, dims[2] as i64, dims[1] as i64, dims[0] as i64])
            .to_kind(kind)
            .to_device(device);
        let lo: Vec<f64> = grids.iter().flat_map(|g| g.lo).collect();
        let hi: Vec<f64> = grids.iter().flat_map(|g| g.hi()).collect();
        let t = |v: &[f64]| {
            Tensor::from_slice(v)
                .reshape([b, 1, 3])
                .to_kind(kind)
                .to_device(device)
        };
        Ok(Self {
            data,
            lo: t(&lo),
            hi: t(&hi),
            dims,
        })
    }

    pub fn batch(&self) -> i64 {
        self.data.size()[0]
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
            data: ex(&self.data),
            lo: ex(&self.lo),
            hi: ex(&self.hi),
            dims: self.dims,
        })
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Signed distances of points `[B, N, 3]` (grid b answers row b) → `[B, N]`,
    /// differentiable with respect to the points. Outside the grid box: the boundary
    /// value plus the distance to the box.
    pub fn lookup(&self, points: &Tensor) -> Result<Tensor, SdfError> {
        let s = points.size();
        if s.len() != 3 || s[0] != self.batch() || s[2] != 3 {
            return Err(SdfError::Grid(format!(
                "points must be [{}, N, 3], got {s:?}",
                self.batch()
            )));
        }
        let p = points.to_kind(self.data.kind());
        let pc = p.maximum(&self.lo).minimum(&self.hi);
        let d = &p - &pc;
        // sqrt(|d|² + ε²) − ε: zero inside the box with a zero (not NaN) gradient.
        let eps = 1e-6;
        let outside =
            (d.square().sum_dim_intlist(&[-1i64][..], false, p.kind()) + eps * eps).sqrt() - eps;
        let g = (&pc - &self.lo) / (&self.hi - &self.lo) * 2.0 - 1.0;
        let n = s[1];
        let g = g.reshape([s[0], 1, 1, n, 3]);
        // interpolation 0 = bilinear (trilinear in 3-D), padding 1 = border, align_corners.
        let v = self.data.grid_sampler(&g, 0, 1, true).reshape([s[0], n]);
        Ok(v + outside)
    }
}
