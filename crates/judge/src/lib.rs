//! Judging trajectories: the one place that builds what the paper's metrics and physics
//! need and turns a planned motion into [`Scores`].
//!
//! - [`ObjectContext`]: one object's judging context, built once per object — the exact
//!   SDF (CR, depth), the solid and surface voxels (TPV/GPV), and the physics shape (SD,
//!   the lift test; V-HACD, made on first use);
//! - [`Judge`]: one hand model's side — the exact f64 hand layer, the physics rig, the
//!   config — with [`Judge::pose`] (trajectories → [`Posed`] vertices, keypoints, link
//!   frames) and the scorers: [`Scorer::score`] for everything a record holds,
//!   [`Scorer::grasps`] for a grasp checked along its approach (the synthesiser's
//!   acceptance), and the single terms for the performance report;
//! - [`RobotScorer`]: the same [`Scores`] for a URDF robot hand's trajectory (its link
//!   solids, joint positions and PD rig; [`robot`] says what differs).
//!
//! Scoring works on plain data ([`Posed`]), never on tensors, so trajectories are judged
//! in parallel. **Invariant:** judges, never plans; the evaluation runner, the
//! performance report, `tpgp plan` and the grasp synthesiser all judge through here, so
//! a GSR or a GPV means the same thing wherever it is printed.

use std::sync::OnceLock;

pub mod robot;
pub use robot::RobotScorer;

pub use sim::Outcome;

use mano::{HandLayer, HandModel};
use rayon::prelude::*;
use tch::{Device, Kind, Tensor};
use tpgp_config::{Config, SimConfig};

/// Hand parameters per pose: translation, global orient, θp.
pub const DIM: usize = 51;

/// Errors of judging; each names the object or the input concerned.
#[derive(Debug, thiserror::Error)]
pub enum JudgeError {
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Hand(#[from] mano::ManoError),
    #[error(transparent)]
    Sdf(#[from] sdf::SdfError),
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    #[error(transparent)]
    Metrics(#[from] metrics::MetricsError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

/// One object's judging context, built once and shared by every trajectory on it.
pub struct ObjectContext {
    pub name: String,
    pub mesh: mesh::TriMesh,
    /// The exact signed distance (contact, depth).
    pub exact: sdf::ExactSdf,
    /// Solid and surface voxels at `metrics.voxel_size` (TPV/GPV).
    pub voxels: metrics::VoxelisedObject,
    /// The physics shape, decomposed on first use (a geometry-only judge never pays for
    /// V-HACD).
    shape: OnceLock<sim::ObjectShape>,
    /// `sim.hull_vertices` of the config it was made with.
    hull_vertices: usize,
}

impl ObjectContext {
    pub fn new(mesh: &mesh::TriMesh, name: &str, cfg: &Config) -> Result<Self, JudgeError> {
        Ok(Self {
            name: name.to_owned(),
            mesh: mesh.clone(),
            exact: sdf::ExactSdf::new(mesh, name)?,
            voxels: metrics::VoxelisedObject::new(mesh, cfg.metrics.voxel_size)?,
            shape: OnceLock::new(),
            hull_vertices: cfg.sim.hull_vertices,
        })
    }

    /// The object as a dynamic body for rapier (made once).
    pub fn shape(&self) -> Result<&sim::ObjectShape, JudgeError> {
        if let Some(s) = self.shape.get() {
            return Ok(s);
        }
        let s = sim::ObjectShape::new(&self.mesh, &self.name, self.hull_vertices)?;
        Ok(self.shape.get_or_init(|| s))
    }
}

/// A trajectory's hand, posed exactly (f64): what every score is computed from.
#[derive(Debug, Clone)]
pub struct Posed {
    /// `[F][V]` vertices, metres.
    pub vertices: Vec<Vec<[f64; 3]>>,
    /// `[F][21]` keypoints.
    pub keypoints: Vec<Vec<[f64; 3]>>,
    /// Per-frame link poses for the physics.
    pub frames: Vec<sim::HandFrame>,
}

impl Posed {
    /// The last frame's vertices (the grasp).
    pub fn last(&self) -> &[[f64; 3]] {
        self.vertices.last().map_or(&[], Vec::as_slice)
    }
}

/// Everything a record holds about one trajectory.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Scores {
    /// The lift test.
    pub success: bool,
    pub outcome: sim::Outcome,
    /// Solid penetration volume averaged over frames (TPV) and at the last frame (GPV).
    pub tpv_cm3: f64,
    pub gpv_cm3: f64,
    /// GraspTTA's surface-voxel variants.
    pub tpv_surface_cm3: f64,
    pub gpv_surface_cm3: f64,
    pub se_cm_s3: f64,
    /// SE over the first, middle and last third of the trajectory's windows, and SE of
    /// the wrist keypoint alone (where the roughness is, and whether the arm or the
    /// fingers carry it).
    pub se_thirds: [f64; 3],
    pub se_wrist: f64,
    /// CR's test at the last frame, and its deepest penetration.
    pub in_contact: bool,
    pub max_depth_mm: f64,
    pub sd_cm: f64,
    /// The lift test's approach timeline ([`sim::LiftResult::first_touch`],
    /// [`sim::LiftResult::moved_at`]).
    pub first_touch: Option<(f64, usize)>,
    pub moved_at: Option<f64>,
}

impl Scores {
    /// The record of one trajectory from its terms: volumes, SE's jerk profile (at least
    /// one window) and the wrist's SE, the last pose's contact and SD, the lift test.
    pub fn of(
        pv: &metrics::PenetrationVolumes,
        jerk: &[f64],
        se_wrist: f64,
        c: metrics::Contact,
        sd: &sim::Displacement,
        lift: &sim::LiftResult,
    ) -> Self {
        Self {
            success: lift.success,
            outcome: lift.outcome,
            tpv_cm3: pv.tpv_cm3,
            gpv_cm3: pv.gpv_cm3,
            tpv_surface_cm3: pv.tpv_surface_cm3,
            gpv_surface_cm3: pv.gpv_surface_cm3,
            se_cm_s3: mean(jerk),
            se_thirds: metrics::thirds(jerk),
            se_wrist,
            in_contact: c.in_contact,
            max_depth_mm: c.max_depth_cm * 10.0,
            sd_cm: sd.sd_cm,
            first_touch: lift.first_touch,
            moved_at: lift.moved_at,
        }
    }
}

/// A grasp measured on its object: the last pose's GPV, contact and depth, and the lift
/// test after the approach given with it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GraspQuality {
    pub gpv_cm3: f64,
    pub in_contact: bool,
    pub max_depth_mm: f64,
    pub lift: sim::Outcome,
    /// The lift test's height gain, cm.
    pub lift_cm: f64,
}

/// One hand model's judging side: the exact hand layer that poses trajectories, and the
/// [`Scorer`] (plain data, shared across threads) that scores them — `Judge` derefs to it.
pub struct Judge<'a> {
    layer: HandLayer,
    scorer: Scorer<'a>,
}

/// The scoring half of a [`Judge`]: the hand model, the config and the physics rig.
pub struct Scorer<'a> {
    pub model: &'a HandModel,
    pub cfg: &'a Config,
    pub rig: sim::HandRig,
}

impl<'a> std::ops::Deref for Judge<'a> {
    type Target = Scorer<'a>;
    fn deref(&self) -> &Scorer<'a> {
        &self.scorer
    }
}

impl<'a> Judge<'a> {
    pub fn new(model: &'a HandModel, cfg: &'a Config) -> Result<Self, JudgeError> {
        Ok(Self {
            layer: HandLayer::new(model, Device::Cpu, Kind::Double, true)?,
            scorer: Scorer {
                model,
                cfg,
                rig: sim::HandRig::new(model),
            },
        })
    }

    pub fn scorer(&self) -> &Scorer<'a> {
        &self.scorer
    }

    /// Poses `[B, F, 51]` trajectories (any kind or device) exactly, one [`Posed`] each.
    pub fn pose(&self, trajectories: &Tensor) -> Result<Vec<Posed>, JudgeError> {
        let s = trajectories.size();
        if s.len() != 3 || s[2] != DIM as i64 {
            return Err(JudgeError::Input(format!(
                "trajectories must be [B, F, 51]; got {s:?}"
            )));
        }
        let t = trajectories.to_device(Device::Cpu).to_kind(Kind::Double);
        if !bool::try_from(t.isfinite().all())? {
            return Err(JudgeError::Input(
                "a trajectory holds a non-finite value".into(),
            ));
        }
        let (b, fr) = (s[0] as usize, s[1] as usize);
        let nv = self.model.num_vertices();
        let out = self.layer.forward_pose(&t)?;
        let verts = points(&out.vertices, nv * fr)?;
        let keys = points(&out.keypoints, 21 * fr)?;
        let rot: Vec<f64> = Vec::try_from(out.joint_rotations.flatten(0, -1))?;
        let tr: Vec<f64> = Vec::try_from(out.joint_translations.flatten(0, -1))?;
        let links = sim::hand_frames(&rot, &tr, mano::NUM_JOINTS)?;
        Ok((0..b)
            .map(|k| Posed {
                vertices: verts[k].chunks(nv).map(<[_]>::to_vec).collect(),
                keypoints: keys[k].chunks(21).map(<[_]>::to_vec).collect(),
                frames: links[k * fr..(k + 1) * fr].to_vec(),
            })
            .collect())
    }

    /// One trajectory given as poses.
    pub fn pose_one(&self, poses: &[[f64; DIM]]) -> Result<Posed, JudgeError> {
        if poses.is_empty() {
            return Err(JudgeError::Input(
                "a trajectory needs at least one pose".into(),
            ));
        }
        let flat: Vec<f64> = poses.iter().flatten().copied().collect();
        let t = Tensor::from_slice(&flat).view([1, poses.len() as i64, DIM as i64]);
        let mut p = self.pose(&t)?;
        Ok(p.remove(0))
    }
}

impl Scorer<'_> {
    /// TPV/GPV (solid and surface) of a posed trajectory.
    pub fn volumes(
        &self,
        obj: &ObjectContext,
        p: &Posed,
    ) -> Result<metrics::PenetrationVolumes, JudgeError> {
        let meshes: Vec<mesh::TriMesh> = p
            .vertices
            .iter()
            .map(|v| metrics::closed_hand(self.model, v))
            .collect();
        Ok(metrics::penetration_volumes(&meshes, &obj.voxels)?)
    }

    /// GPV of one hand pose, cm³ (the closed hand's solid overlap).
    pub fn gpv_cm3(&self, obj: &ObjectContext, vertices: &[[f64; 3]]) -> f64 {
        obj.voxels
            .overlap(&metrics::closed_hand(self.model, vertices))
            * 1e6
    }

    /// CR's test and the depth of one hand pose.
    pub fn contact(&self, obj: &ObjectContext, vertices: &[[f64; 3]]) -> metrics::Contact {
        metrics::contact(vertices, &obj.exact, self.cfg.metrics.contact_tolerance)
    }

    /// The lift test along a posed trajectory, with `sim` (usually the config's).
    pub fn lift_with(
        &self,
        obj: &ObjectContext,
        p: &Posed,
        sim: &SimConfig,
    ) -> Result<sim::LiftResult, JudgeError> {
        Ok(sim::lift_test(
            &self.rig,
            &p.frames,
            obj.shape()?,
            self.cfg.data.fps,
            sim,
            false,
        )?)
    }

    pub fn lift(&self, obj: &ObjectContext, p: &Posed) -> Result<sim::LiftResult, JudgeError> {
        self.lift_with(obj, p, &self.cfg.sim)
    }

    /// SD of one hand pose held fixed.
    pub fn displacement(
        &self,
        obj: &ObjectContext,
        vertices: &[[f64; 3]],
    ) -> Result<sim::Displacement, JudgeError> {
        Ok(sim::simulation_displacement(
            &sim::hand_link_hulls(self.model, vertices),
            obj.shape()?,
            &self.cfg.sim,
        )?)
    }

    /// SE of a posed trajectory (cm/s³ at `metrics.fps`, every keypoint), as [`Self::score`]
    /// has it.
    pub fn smooth_error(&self, p: &Posed) -> Result<f64, JudgeError> {
        Ok(mean(&metrics::jerk_profile(
            &p.keypoints,
            self.cfg.metrics.fps,
        )?))
    }

    /// Every score of a trajectory.
    pub fn score(&self, obj: &ObjectContext, p: &Posed) -> Result<Scores, JudgeError> {
        let pv = self.volumes(obj, p)?;
        let fps = self.cfg.metrics.fps;
        let w = metrics::jerk_profile(&p.keypoints, fps)?;
        let wrist: Vec<Vec<[f64; 3]>> = p.keypoints.iter().map(|f| vec![f[0]]).collect();
        let se_wrist = metrics::smooth_error(&wrist, fps)?;
        let c = self.contact(obj, p.last());
        let sd = self.displacement(obj, p.last())?;
        let lift = self.lift(obj, p)?;
        Ok(Scores::of(&pv, &w, se_wrist, c, &sd, &lift))
    }

    /// Scores of many posed trajectories on one object, in parallel, in order.
    pub fn score_all(
        &self,
        obj: &ObjectContext,
        posed: &[Posed],
    ) -> Result<Vec<Scores>, JudgeError> {
        obj.shape()?;
        posed.par_iter().map(|p| self.score(obj, p)).collect()
    }

    /// Grasps measured along their approaches (each trajectory's last pose is the grasp),
    /// in parallel, in order.
    pub fn grasps(
        &self,
        obj: &ObjectContext,
        approaches: &[Posed],
    ) -> Result<Vec<GraspQuality>, JudgeError> {
        obj.shape()?;
        approaches
            .par_iter()
            .map(|p| {
                let v = p.last();
                let c = self.contact(obj, v);
                let gpv = self.gpv_cm3(obj, v);
                let lift = self.lift(obj, p)?;
                Ok(GraspQuality {
                    gpv_cm3: gpv,
                    in_contact: c.in_contact,
                    max_depth_mm: c.max_depth_cm * 10.0,
                    lift: lift.outcome,
                    lift_cm: lift.height_gain_cm,
                })
            })
            .collect()
    }
}

fn points(t: &Tensor, per: usize) -> Result<Vec<Vec<[f64; 3]>>, JudgeError> {
    let v: Vec<f64> = Vec::try_from(t.to_kind(Kind::Double).flatten(0, -1))?;
    Ok(v.chunks(per * 3)
        .map(|c| c.chunks(3).map(|x| [x[0], x[1], x[2]]).collect())
        .collect())
}

/// The mean of a non-empty profile ([`metrics::jerk_profile`] has at least one window).
fn mean(w: &[f64]) -> f64 {
    w.iter().sum::<f64>() / w.len() as f64
}
