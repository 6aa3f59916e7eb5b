//! Making benchmarks: the grasp synthesiser and the assembly of its grasps (or a
//! dataset's recorded ones) into [`benchmark::Benchmark`]s.
//!
//! - [`synthesiser`]: per object, a batch of candidate grasps optimised together through
//!   the differentiable hand layer and the object's grid SDF, then checked exactly and
//!   by the PD lift test ([`judge`]) along their ground-truth approach;
//! - [`assemble`]: diverse accepted grasps become samples with noisy targets; recorded
//!   data (GRAB, ContactPose) are measured the same way; the HPoser pose corpus.
//!
//! **Invariant:** a kept grasp has passed the same judge the evaluation uses, along the
//! approach stored with it; every draw is seeded from (seed, object name).

pub mod assemble;
pub mod parts;
pub mod robot;
pub mod synthesiser;

pub use assemble::{Workers, assemble_recorded, corpus_poses, synthesise, target_quality};
pub use synthesiser::{Grasp, ObjectReport, PHASES, Synthesiser};

/// Errors of synthesis and assembly; each names the object or file concerned.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("{0}")]
    Input(String),
    #[error("object `{object}`: {message}")]
    Object { object: String, message: String },
    #[error(transparent)]
    Benchmark(#[from] benchmark::BenchmarkError),
    #[error(transparent)]
    Judge(#[from] judge::JudgeError),
    #[error(transparent)]
    Hand(#[from] mano::ManoError),
    #[error(transparent)]
    Sdf(#[from] sdf::SdfError),
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    #[error(transparent)]
    RobotHand(#[from] robot_hand::RobotHandError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}
