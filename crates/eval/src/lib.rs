//! The experiment runner: methods × samples of a benchmark, planned in batches (every
//! planner from [`methods::PlannerKit`]), judged by [`judge`], each (method, sample)
//! record appended to a JSON-lines store as it finishes so a killed run resumes without
//! redoing or losing work; the paper's tables rendered from the store; the performance
//! report; and [`pipeline`], which makes the default benchmark and HPoser the main
//! command needs.

pub mod bench;
pub mod figures;
pub mod inputs;
pub mod methods;
pub mod motion;
pub mod pipeline;
pub mod records;
pub mod render;
pub mod report;
pub mod robot;
pub mod runner;
pub mod single;
pub mod stats;
pub mod tables;

pub use inputs::RunInputs;
pub use methods::{Method, Network, PlannerKit, Refiner, Trained};
pub use records::{Record, Store};
pub use runner::{RunSpec, fill_grasp_types, run};

use std::path::PathBuf;

/// Errors of a run; each names the file, method or sample concerned.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{0}")]
    Input(String),
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error(transparent)]
    Benchmark(#[from] benchmark::BenchmarkError),
    #[error(transparent)]
    Synth(#[from] grasp_synth::SynthError),
    #[error(transparent)]
    Judge(#[from] judge::JudgeError),
    #[error(transparent)]
    Plan(#[from] tpgp_opt::PlanError),
    #[error(transparent)]
    Hand(#[from] mano::ManoError),
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    #[error(transparent)]
    Sdf(#[from] sdf::SdfError),
    #[error(transparent)]
    Hposer(#[from] hposer::HposerError),
    #[error(transparent)]
    Refiner(#[from] refiners::RefinerError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error(transparent)]
    Gltf(#[from] motion_gltf::GltfError),
    #[error(transparent)]
    Robot(#[from] robot_hand::RobotHandError),
}
