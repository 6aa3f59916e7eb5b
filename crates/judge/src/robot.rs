//! Judging a URDF robot hand's trajectory with the human hand's metrics and physics,
//! adapted where a robot hand differs:
//!
//! - **TPV / GPV**: the link solids (the collision geometry: boxes, closed fingertip
//!   meshes) overlap each other at the joints, so no single closed surface bounds the
//!   hand; an object voxel counts once when its centre is inside *any* solid
//!   ([`metrics::penetration_volumes_of_solids`]), on the same lattice as the human
//!   hand's.
//! - **SE**: the third difference of the links' joint positions (the root's origin and
//!   every jointed link's, [`sim::RobotRig::keypoints`]) in place of MANO's 21
//!   keypoints; the wrist's SE is the root origin's.
//! - **CR and depth**: over points on every solid's surface, [`SURFACE_SPACING`] apart
//!   (their vertices included), as the human hand's over its vertices.
//! - **SD**: the solids' convex pieces held fixed, the object free
//!   ([`sim::simulation_displacement`], as for the human hand's link hulls).
//! - **Lift**: the PD lift test on the robot's revolute joints ([`sim::RobotRig`]).

use rayon::prelude::*;
use tpgp_config::Config;

use crate::{JudgeError, ObjectContext, Scores};

/// Spacing of the points CR and the penetration depth look at, metres.
pub const SURFACE_SPACING: f64 = 0.003;

/// A robot hand's scorer: the rig (link solids on revolute joints) and the points on
/// its solids CR looks at.
pub struct RobotScorer<'a> {
    pub rig: &'a sim::RobotRig,
    pub cfg: &'a Config,
    /// Per point: the rig link it rides on, its position at rest (root frame).
    samples: Vec<(usize, [f64; 3])>,
}

impl<'a> RobotScorer<'a> {
    pub fn new(rig: &'a sim::RobotRig, cfg: &'a Config) -> Self {
        let links = rig.rig.links.len();
        let mut samples = Vec::new();
        for k in 0..links {
            let pts = mesh::thin(
                rig.solids()
                    .iter()
                    .filter(|(l, _)| *l == k)
                    .flat_map(|(_, m)| m.surface_samples(SURFACE_SPACING)),
                SURFACE_SPACING,
            );
            samples.extend(pts.into_iter().map(|p| (k, p)));
        }
        Self { rig, cfg, samples }
    }

    /// The points CR looks at, posed at `frame`.
    pub fn surface_points(&self, frame: &[sim::LinkPose]) -> Vec<[f64; 3]> {
        self.samples
            .iter()
            .map(|(k, p)| frame[*k].apply(*p))
            .collect()
    }

    /// Link poses of a trajectory given as robot poses (at least one).
    fn frames(&self, poses: &[Vec<f64>]) -> Result<Vec<sim::HandFrame>, JudgeError> {
        if poses.is_empty() {
            return Err(JudgeError::Input(
                "a robot trajectory needs at least one pose".into(),
            ));
        }
        Ok(poses
            .iter()
            .map(|q| self.rig.frame(q))
            .collect::<Result<Vec<_>, _>>()?)
    }

    /// TPV/GPV (solid and surface) of a trajectory: per frame, the object voxels inside
    /// any link solid.
    pub fn volumes(
        &self,
        obj: &ObjectContext,
        poses: &[Vec<f64>],
    ) -> Result<metrics::PenetrationVolumes, JudgeError> {
        self.volumes_of(obj, &self.frames(poses)?)
    }

    fn volumes_of(
        &self,
        obj: &ObjectContext,
        frames: &[sim::HandFrame],
    ) -> Result<metrics::PenetrationVolumes, JudgeError> {
        let solids: Vec<Vec<mesh::TriMesh>> =
            frames.iter().map(|f| self.rig.posed_solids(f)).collect();
        Ok(metrics::penetration_volumes_of_solids(
            &solids,
            &obj.voxels,
        )?)
    }

    /// SE's per-window jerk profile of a trajectory (cm/s³ at `metrics.fps`) over the
    /// joint positions, and the wrist's (the root origin's) SE.
    pub fn jerk(&self, poses: &[Vec<f64>]) -> Result<(Vec<f64>, f64), JudgeError> {
        self.jerk_of(&self.frames(poses)?)
    }

    fn jerk_of(&self, frames: &[sim::HandFrame]) -> Result<(Vec<f64>, f64), JudgeError> {
        let keys: Vec<Vec<[f64; 3]>> = frames.iter().map(|f| self.rig.keypoints(f)).collect();
        let fps = self.cfg.metrics.fps;
        let w = metrics::jerk_profile(&keys, fps)?;
        let wrist: Vec<Vec<[f64; 3]>> = keys.iter().map(|k| vec![k[0]]).collect();
        Ok((w, metrics::smooth_error(&wrist, fps)?))
    }

    /// Every score of a trajectory given as robot poses (`6 + dof` values each: wrist
    /// translation, wrist axis-angle, joint angles), as [`crate::Scorer::score`] has
    /// them for the human hand. `first_touch`'s index is the rig link's.
    pub fn score(&self, obj: &ObjectContext, poses: &[Vec<f64>]) -> Result<Scores, JudgeError> {
        if poses.len() < 4 {
            return Err(JudgeError::Input(format!(
                "a robot trajectory needs at least 4 frames (SE's third difference), got {}",
                poses.len()
            )));
        }
        let frames = self.frames(poses)?;
        let pv = self.volumes_of(obj, &frames)?;
        let (w, se_wrist) = self.jerk_of(&frames)?;
        let last = frames.last().map_or(&[][..], Vec::as_slice);
        let c = metrics::contact(
            &self.surface_points(last),
            &obj.exact,
            self.cfg.metrics.contact_tolerance,
        );
        let shape = obj.shape()?;
        let sd = sim::simulation_displacement(&self.rig.posed_pieces(last), shape, &self.cfg.sim)?;
        let lift = sim::lift_test(
            &self.rig.rig,
            &frames,
            shape,
            self.cfg.data.fps,
            &self.cfg.sim,
            false,
        )?;
        Ok(Scores::of(&pv, &w, se_wrist, c, &sd, &lift))
    }

    /// Scores of many trajectories on one object, in parallel, in order.
    pub fn score_all(
        &self,
        obj: &ObjectContext,
        trajectories: &[Vec<Vec<f64>>],
    ) -> Result<Vec<Scores>, JudgeError> {
        obj.shape()?;
        trajectories
            .par_iter()
            .map(|t| self.score(obj, t))
            .collect()
    }
}
