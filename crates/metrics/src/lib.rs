//! The paper's metrics (Sec. IV-C), computed the same way for every method.
//!
//! All inputs are metres and seconds; results carry their reporting units in their names
//! (`_cm3`, `_cm`, `_cm_s3`). **Invariant:** metrics judge trajectories and never plan.
//!
//! - **TPV / GPV** ([`penetration_volumes`]): per frame, hand and object are voxelised
//!   solid on one global lattice (voxel edge 0.5 cm in the paper) and the voxels inside
//!   both are counted × voxel volume; TPV is the mean over the frames, GPV the last
//!   frame's. The hand mesh must be closed: use [`closed_hand`] (it closes MANO's open
//!   wrist). Beside them, labelled as such, GraspTTA's variant: the object's *surface*
//!   voxels (as trimesh's `voxelized` finds them, [`mesh::voxel::surface_voxels`]) whose
//!   centres lie inside the hand, × voxel volume — it counts a shell about one voxel
//!   thick where the hand enters, so it grows with the penetrated area, not the volume.
//! - **SE** ([`smooth_error`]): the third derivative of the 21 keypoints by finite
//!   differences, `x'''_i ≈ (x_{i+3} − 3x_{i+2} + 3x_{i+1} − x_i)·fps³`, its Euclidean
//!   norm averaged over keypoints and over the `T + 1 − 3` windows, in cm/s³.
//! - **CR** ([`contact`]): the last frame is in contact when any hand vertex is inside
//!   the object or within `tolerance` (5 mm, GraspTTA's) of its surface.
//! - **Penetration depth**: the deepest hand vertex inside the object, per frame.

use mesh::TriMesh;
use mesh::voxel::{Grid, voxelise};
use rayon::prelude::*;
use sdf::ExactSdf;

/// A metric could not be computed from what it was given.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("{0}")]
    Input(String),
}

/// A posed hand mesh ready for volume metrics: the model's faces, closed at the wrist
/// when the model is open there (real MANO).
pub fn closed_hand(model: &mano::HandModel, vertices: &[[f64; 3]]) -> TriMesh {
    let mut m = TriMesh::new(vertices.to_vec(), model.faces.clone());
    model.close_wrist(&mut m);
    m
}

/// Penetration volumes of a trajectory.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PenetrationVolumes {
    /// Hand–object intersection volume of each frame, cm³.
    pub per_frame_cm3: Vec<f64>,
    /// Mean over frames (TPV), cm³.
    pub tpv_cm3: f64,
    /// Last frame (GPV), cm³.
    pub gpv_cm3: f64,
    /// GraspTTA's surface-voxel variant of TPV and GPV, cm³.
    pub tpv_surface_cm3: f64,
    pub gpv_surface_cm3: f64,
    pub voxel_m: f64,
}

/// The object's voxels, computed once and shared by every frame and method.
pub struct VoxelisedObject {
    grid: Grid,
    occupied: Vec<bool>,
    surface: Vec<bool>,
}

impl VoxelisedObject {
    pub fn new(object: &TriMesh, voxel: f64) -> Result<Self, MetricsError> {
        if !(voxel.is_finite() && voxel > 0.0) {
            return Err(MetricsError::Input(format!(
                "voxel size {voxel} must be positive"
            )));
        }
        let grid = mesh::voxel::grid_of(object, voxel)
            .ok_or_else(|| MetricsError::Input("empty object mesh".into()))?;
        let occupied = voxelise(object, &grid);
        let surface = mesh::voxel::surface_voxels(object, &grid);
        Ok(Self {
            grid,
            occupied,
            surface,
        })
    }

    /// Intersection volume with one closed hand mesh, m³.
    pub fn overlap(&self, hand: &TriMesh) -> f64 {
        self.overlaps(hand)[0]
    }

    /// `[solid, surface]`: the solid intersection volume with one closed hand mesh and
    /// GraspTTA's surface-voxel volume (object surface voxels inside the hand), m³.
    pub fn overlaps(&self, hand: &TriMesh) -> [f64; 2] {
        let Some(gh) = mesh::voxel::grid_of(hand, self.grid.h) else {
            return [0.0; 2];
        };
        let Some(g) = gh.intersect(&self.grid) else {
            return [0.0; 2];
        };
        let inside = voxelise(hand, &g);
        let off = [0, 1, 2].map(|k| (g.first[k] - self.grid.first[k]) as usize);
        let mut n = [0usize; 2];
        for k in 0..g.dims[2] {
            for j in 0..g.dims[1] {
                for i in 0..g.dims[0] {
                    if inside[g.index(i, j, k)] {
                        let o = self.grid.index(i + off[0], j + off[1], k + off[2]);
                        n[0] += usize::from(self.occupied[o]);
                        n[1] += usize::from(self.surface[o]);
                    }
                }
            }
        }
        n.map(|c| c as f64 * self.grid.h.powi(3))
    }

    /// `[solid, surface]` as [`Self::overlaps`] for a hand made of several closed solids
    /// that may overlap each other (a robot hand's link solids): an object voxel counts
    /// once when its centre is inside any of them, m³.
    pub fn overlaps_union(&self, parts: &[TriMesh]) -> [f64; 2] {
        let mut hit = vec![false; self.grid.len()];
        for part in parts {
            let Some(g) =
                mesh::voxel::grid_of(part, self.grid.h).and_then(|gp| gp.intersect(&self.grid))
            else {
                continue;
            };
            let inside = voxelise(part, &g);
            let off = [0, 1, 2].map(|k| (g.first[k] - self.grid.first[k]) as usize);
            for k in 0..g.dims[2] {
                for j in 0..g.dims[1] {
                    for i in 0..g.dims[0] {
                        if inside[g.index(i, j, k)] {
                            hit[self.grid.index(i + off[0], j + off[1], k + off[2])] = true;
                        }
                    }
                }
            }
        }
        let mut n = [0usize; 2];
        for (o, &h) in hit.iter().enumerate() {
            if h {
                n[0] += usize::from(self.occupied[o]);
                n[1] += usize::from(self.surface[o]);
            }
        }
        n.map(|c| c as f64 * self.grid.h.powi(3))
    }

    pub fn voxel(&self) -> f64 {
        self.grid.h
    }
}

/// TPV and GPV of a trajectory of closed hand meshes against one object (frames in
/// parallel).
pub fn penetration_volumes(
    frames: &[TriMesh],
    object: &VoxelisedObject,
) -> Result<PenetrationVolumes, MetricsError> {
    over_frames(frames, object, |f| object.overlaps(f))
}

/// TPV and GPV of a trajectory whose hand is, per frame, several closed solids that may
/// overlap each other (a robot hand's links): [`VoxelisedObject::overlaps_union`] per
/// frame, frames in parallel.
pub fn penetration_volumes_of_solids(
    frames: &[Vec<TriMesh>],
    object: &VoxelisedObject,
) -> Result<PenetrationVolumes, MetricsError> {
    over_frames(frames, object, |f| object.overlaps_union(f))
}

/// TPV and GPV from `overlap` (a frame's `[solid, surface]` m³), frames in parallel.
fn over_frames<F: Sync>(
    frames: &[F],
    object: &VoxelisedObject,
    overlap: impl Fn(&F) -> [f64; 2] + Sync,
) -> Result<PenetrationVolumes, MetricsError> {
    if frames.is_empty() {
        return Err(MetricsError::Input(
            "a trajectory needs at least one frame".into(),
        ));
    }
    let both: Vec<[f64; 2]> = frames
        .par_iter()
        .map(|f| overlap(f).map(|v| v * 1e6))
        .collect();
    let mean = |k: usize| both.iter().map(|b| b[k]).sum::<f64>() / both.len() as f64;
    let last = both.last().copied().unwrap_or([0.0; 2]);
    Ok(PenetrationVolumes {
        per_frame_cm3: both.iter().map(|b| b[0]).collect(),
        tpv_cm3: mean(0),
        gpv_cm3: last[0],
        tpv_surface_cm3: mean(1),
        gpv_surface_cm3: last[1],
        voxel_m: object.voxel(),
    })
}

/// Smooth error (cm/s³) of keypoints `[frames][21 or any K][3]` sampled at `fps`: the
/// mean over windows of [`jerk_profile`].
pub fn smooth_error(keypoints: &[Vec<[f64; 3]>], fps: f64) -> Result<f64, MetricsError> {
    let w = jerk_profile(keypoints, fps)?;
    Ok(w.iter().sum::<f64>() / w.len() as f64)
}

/// The mean of `profile` ([`jerk_profile`]) over its first, middle and last third of
/// windows (`k·n/3 .. (k+1)·n/3`); a profile of fewer than three windows repeats a
/// window across thirds. An empty profile gives zeros.
pub fn thirds(profile: &[f64]) -> [f64; 3] {
    let n = profile.len();
    if n == 0 {
        return [0.0; 3];
    }
    [0, 1, 2].map(|k| {
        let a = (k * n / 3).min(n - 1);
        let part = &profile[a..((k + 1) * n / 3).clamp(a + 1, n)];
        part.iter().sum::<f64>() / part.len() as f64
    })
}

/// Per window of four frames (frames − 3 of them, in order): the magnitude of the third
/// difference × fps³, averaged over keypoints, cm/s³. Where along a trajectory its
/// smooth error comes from.
pub fn jerk_profile(keypoints: &[Vec<[f64; 3]>], fps: f64) -> Result<Vec<f64>, MetricsError> {
    if keypoints.len() < 4 {
        return Err(MetricsError::Input(format!(
            "the smooth error needs at least 4 frames (a third difference), got {}",
            keypoints.len()
        )));
    }
    if !(fps.is_finite() && fps > 0.0) {
        return Err(MetricsError::Input(format!(
            "frame rate {fps} must be positive"
        )));
    }
    let k = keypoints[0].len();
    if k == 0 || keypoints.iter().any(|f| f.len() != k) {
        return Err(MetricsError::Input(
            "every frame must have the same, non-zero number of keypoints".into(),
        ));
    }
    let f3 = fps.powi(3);
    Ok(keypoints
        .windows(4)
        .map(|w| {
            let sum: f64 = (0..k)
                .map(|j| {
                    let d = [0, 1, 2].map(|c| {
                        (w[3][j][c] - 3.0 * w[2][j][c] + 3.0 * w[1][j][c] - w[0][j][c]) * f3
                    });
                    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
                })
                .sum();
            sum / k as f64 * 100.0
        })
        .collect())
}

/// Contact and penetration of one hand pose against an object.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Contact {
    /// Any vertex inside or within the tolerance of the surface.
    pub in_contact: bool,
    /// Smallest signed distance of any hand vertex, cm (negative = inside).
    pub min_distance_cm: f64,
    /// Deepest penetration, cm (0 when nothing is inside).
    pub max_depth_cm: f64,
}

/// CR's test for one frame (usually the last), and its penetration depth.
pub fn contact(hand_vertices: &[[f64; 3]], object: &ExactSdf, tolerance: f64) -> Contact {
    let d = object.distance_many(hand_vertices);
    let min = d.iter().copied().fold(f64::INFINITY, f64::min);
    Contact {
        in_contact: min <= tolerance,
        min_distance_cm: min * 100.0,
        max_depth_cm: (-min).max(0.0) * 100.0,
    }
}
