//! The problems every planner solves (DESIGN.md §10).
//!
//! - [`objects`]: the objects, placed on the table (procedural set or a mesh folder).
//! - [`synth`]: the grasp synthesiser — optimise wrist pose and θp through the
//!   differentiable hand and the grid SDF, then keep only grasps that pass the physics
//!   lift test.
//! - [`motion`]: start poses, minimum-jerk approach sequences, the noise model.
//! - [`benchmark`]: the synthetic benchmark and its HDF5 schema, with the HPoser pose
//!   corpus.
//! - [`grab`], [`contactpose`]: the real datasets (licensed to each user) in the same
//!   schema, with TOCH's and Contact2Grasp's protocols; [`recorded`] is what they share.
//!
//! Every random draw comes from the seed given; the same call gives the same numbers.

pub mod benchmark;
pub mod contactpose;
pub mod grab;
mod h5;
pub mod motion;
pub mod objects;
pub mod recorded;
pub mod synth;

pub use benchmark::{Benchmark, Sample, Split};
pub use objects::Object;
pub use synth::{Grasp, GraspQuality, GraspType, ObjectReport, Synthesiser};

use std::path::PathBuf;

/// Errors of dataset construction and IO; each names the file or object concerned.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{0}")]
    Input(String),
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("object `{object}`: {message}")]
    Object { object: String, message: String },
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

/// FNV-1a of a name: mixes object names into seeds.
pub(crate) fn name_hash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}
