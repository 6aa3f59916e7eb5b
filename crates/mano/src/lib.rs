//! MANO-topology hand models and a batched, differentiable forward pass.
//!
//! - [`HandModel`]: the data of any hand with MANO's 16-joint tree — the licensed MANO
//!   model imported from its `.pkl`, or [`open_hand()`], our own procedurally built right
//!   hand that needs no licence.
//! - [`HandLayer`]: MANO's forward pass on tch tensors (shape blend → joints → pose blend
//!   → kinematic chain → skinning → translation), batched over any leading dims, on CPU
//!   or CUDA, differentiable with respect to every input.
//! - [`fused`]: the same pass and its backward written out per pose on the CPU for a
//!   model without pose blend shapes, optionally with a scalar field of points (the
//!   planners' signed distance) evaluated at the posed vertices inside it.
//! - [`mod@file`]: the project's HDF5 model-file schema (readable with h5py).
//!
//! Conventions (those of manopth / smplx, in metres):
//! - joints: 0 wrist; 1–3 index; 4–6 middle; 7–9 little; 10–12 ring; 13–15 thumb, with
//!   parents [`PARENTS`];
//! - pose: global orient (3, axis-angle) + 15 × 3 finger axis-angles (θp, 45 values),
//!   each relative to its parent joint's frame;
//! - 21 keypoints in manopth's order [`KEYPOINT_ORDER`]: wrist, then thumb, index,
//!   middle, ring, little (4 each, ending with the fingertip vertex).
//!
//! Architecture invariant: this crate knows nothing about objects. Code outside it must
//! not assume the hand's canonical axes (real MANO's rest frame differs from the open
//! hand's); use [`HandModel::rest_frames`] for anatomical directions.

pub mod diff;
pub mod file;
pub mod fused;
pub mod layer;
pub mod limits;
mod model;
pub mod open_hand;
pub mod pose;

pub use diff::{DiffHand, Posed};
pub use layer::{HandLayer, HandOutput, HandParams};
pub use limits::{JointRange, joint_ranges};
pub use model::{
    Finger, HandModel, Mat3, Part, RestFrame, axis_angle, open_fingers, rotation_matrix,
};
pub use open_hand::open_hand;

use std::path::PathBuf;

/// Number of joints of a MANO-topology hand.
pub const NUM_JOINTS: usize = 16;
/// Finger pose values (15 joints × axis-angle).
pub const HAND_POSE_DIM: usize = 45;
/// Kinematic parents (manopth / smplx order); the wrist's parent is -1.
pub const PARENTS: [i64; NUM_JOINTS] = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14];
/// manopth's 21-keypoint order over `[16 joints, 5 tips (thumb, index, middle, ring, little)]`.
pub const KEYPOINT_ORDER: [i64; 21] = [
    0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20,
];
/// Fingertip vertex ids of the real MANO right hand as manopth uses them
/// (thumb, index, middle, ring, little). smplx and ContactPose use other ids.
pub const MANO_RIGHT_TIP_IDS: [u32; 5] = [745, 317, 444, 556, 673];
/// The open wrist ring of the real MANO mesh (TOCH closes it with one centre vertex).
pub const MANO_WRIST_RING: [u32; 16] = [
    108, 79, 78, 121, 214, 215, 279, 239, 234, 92, 38, 122, 118, 117, 119, 120,
];

/// Resolves a `--model` argument: `open` (the built-in open hand) or a path to a
/// hand-model file. A MANO `.pkl` is refused with the command that imports it.
pub fn load_model(spec: &str) -> Result<HandModel, ManoError> {
    if spec == "open" || spec == "open-hand" {
        return Ok(open_hand().clone());
    }
    let path = std::path::Path::new(spec);
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("pkl"))
    {
        return Err(ManoError::File {
            path: path.to_owned(),
            message:
                "this is a MANO pickle; import it once with `cargo xtask import-mano FILE.pkl` \
                      and pass the .h5 it writes"
                    .into(),
        });
    }
    file::load(path)
}

/// Errors of this crate, each naming the file or argument at fault.
#[derive(Debug, thiserror::Error)]
pub enum ManoError {
    #[error("hand model {name}: {message}")]
    InvalidModel { name: String, message: String },
    #[error("{what}: expected shape {expected}, got {got:?}")]
    Shape {
        what: &'static str,
        expected: String,
        got: Vec<i64>,
    },
    #[error("{what}: {message}")]
    InvalidInput { what: String, message: String },
    #[error("hand model file {path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("pose file {path}: {message}")]
    PoseFile { path: PathBuf, message: String },
}
