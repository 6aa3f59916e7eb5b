//! What the GRAB and ContactPose loaders share: a recorded MANO hand re-expressed as the
//! benchmark's 51-value pose of the project's hand model, object placement on the table,
//! the named splits of the papers, and the [`Recorded`] problems they produce (the grasp
//! synthesiser's `assemble` measures them and draws the noisy targets).
//!
//! **Shape.** The benchmark stores poses of one hand model without shape parameters, so a
//! recording's subject shape (GRAB's personalised template, ContactPose's β) is not kept;
//! what is kept exactly is the wrist: the root joint's world position and the global
//! rotation. `x = R (x_rest − J0) + J0 + t` of the recorded shape becomes the same R with
//! `t' = t + J0_recorded − J0_model`, so the root lands where the subject's did.

use mesh::TriMesh;
use mesh::vec3::{mat_mul, mat_vec};
use tpgp_config::Config;

use crate::motion::{self, DIM, Pose51};
use crate::schema::Split;

pub type Mat3 = mano::Mat3;

/// A recorded hand in some frame: `x = R(global_orient)(x_rest − root) + root + transl`
/// for a hand whose rest root joint is `root`; θp in the flat-hand convention.
#[derive(Debug, Clone, Copy)]
pub struct RecordedHand {
    pub global_orient: [f64; 3],
    pub transl: [f64; 3],
    pub hand_pose: [f64; 45],
    pub root: [f64; 3],
}

impl RecordedHand {
    /// The pose of the project's hand (rest root `model_root`) in the frame `x' = A x + s`.
    pub fn to_pose51(&self, a: &Mat3, s: [f64; 3], model_root: [f64; 3]) -> Pose51 {
        let r = mat_mul(a, &mano::rotation_matrix(self.global_orient));
        let world_root = [0, 1, 2].map(|k| self.root[k] + self.transl[k]);
        let p = mat_vec(a, world_root);
        let orient = mano::axis_angle(r);
        let mut out = [0.0; DIM];
        for k in 0..3 {
            out[k] = p[k] + s[k] - model_root[k];
            out[3 + k] = orient[k];
        }
        out[6..].copy_from_slice(&self.hand_pose);
        out
    }
}

/// `x' = A x + s` applied to a mesh.
pub fn transform(mesh: &TriMesh, a: &Mat3, s: [f64; 3]) -> TriMesh {
    let v = mesh
        .vertices
        .iter()
        .map(|p| {
            let q = mat_vec(a, *p);
            [q[0] + s[0], q[1] + s[1], q[2] + s[2]]
        })
        .collect();
    TriMesh::new(v, mesh.faces.clone())
}

/// A split decided by object name (the papers' own lists); other objects train.
pub fn named_split(object: &str, test: &[&str], val: &[&str]) -> Split {
    if test.contains(&object) {
        Split::Test
    } else if val.contains(&object) {
        Split::Val
    } else {
        Split::Train
    }
}

/// One object of a recorded benchmark, already in benchmark coordinates.
#[derive(Debug, Clone)]
pub struct RecordedObject {
    pub name: String,
    pub source: String,
    pub split: Split,
    pub offset: [f64; 3],
    pub mesh: TriMesh,
}

/// One recorded problem, poses in benchmark coordinates.
#[derive(Debug, Clone)]
pub struct RecordedSample {
    pub object: usize,
    pub gt: Pose51,
    pub start: Pose51,
    /// The recorded approach from `start` to `gt`; `None` for grasp-only data
    /// (ContactPose): the benchmark's reach of `synth.approach_frames` is made instead.
    pub approach: Option<Vec<Pose51>>,
}

/// What a loader read: objects in benchmark coordinates, the problems on them, and the
/// HPoser corpus of the train objects' recorded finger poses.
#[derive(Debug, Clone)]
pub struct Recorded {
    pub hand_model: String,
    pub objects: Vec<RecordedObject>,
    pub samples: Vec<RecordedSample>,
    pub corpus: Vec<[f64; 45]>,
    pub corpus_object: Vec<u32>,
}

/// The start pose of a grasp-only recording: the benchmark's rule
/// ([`motion::Reach::start`]), drawn from `rng`, kept above the table (the relaxed hand
/// approximated by its rest mesh under the start's wrist pose).
pub fn start_for(
    gt: &Pose51,
    mesh: &TriMesh,
    model: &mano::HandModel,
    cfg: &Config,
    rng: &mut util::SplitMix,
) -> Pose51 {
    let centre = crate::objects::bbox_centre(mesh);
    let reach = motion::Reach::new(model, &cfg.data);
    let j0 = model.rest_joints()[0];
    let above_table = |p: &Pose51| {
        let r = mano::rotation_matrix([p[3], p[4], p[5]]);
        model.v_template.iter().all(|v| {
            let d = mat_vec(&r, [0, 1, 2].map(|k| v[k] - j0[k]));
            d[2] + j0[2] + p[2] >= 0.0
        })
    };
    reach.start(gt, centre, &cfg.data, rng, above_table)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_root_joint_lands_where_the_recorded_one_was() {
        // A recorded hand with root r, rotated and moved; re-expressed in a frame rotated
        // 90° about z and shifted, for a model whose root is elsewhere.
        let rec = RecordedHand {
            global_orient: [0.3, -0.2, 0.5],
            transl: [0.1, 0.2, 0.3],
            hand_pose: [0.0; 45],
            root: [0.09, 0.005, 0.006],
        };
        let a = mano::rotation_matrix([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        let s = [1.0, -2.0, 0.5];
        let model_root = [0.0, 0.01, -0.02];
        let p = rec.to_pose51(&a, s, model_root);
        // Any rest point x: the recorded hand puts it at R(x − r) + r + t; mapped by A, s.
        let x = [0.05, 0.02, 0.01];
        let r = mano::rotation_matrix(rec.global_orient);
        let rec_world = {
            let d = mat_vec(&r, [0, 1, 2].map(|k| x[k] - rec.root[k]));
            let w = [0, 1, 2].map(|k| d[k] + rec.root[k] + rec.transl[k]);
            let q = mat_vec(&a, w);
            [0, 1, 2].map(|k| q[k] + s[k])
        };
        // The model hand with the converted pose, for the point at the same offset from
        // its own root.
        let xm = [0, 1, 2].map(|k| x[k] - rec.root[k] + model_root[k]);
        let rm = mano::rotation_matrix([p[3], p[4], p[5]]);
        let d = mat_vec(&rm, [0, 1, 2].map(|k| xm[k] - model_root[k]));
        let ours = [0, 1, 2].map(|k| d[k] + model_root[k] + p[k]);
        for k in 0..3 {
            assert!(
                (ours[k] - rec_world[k]).abs() < 1e-12,
                "{ours:?} vs {rec_world:?}"
            );
        }
    }
}
