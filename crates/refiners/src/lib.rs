//! Grasp refiners for Table II, reimplemented and trained in this workspace, each a
//! [`tpgp_opt::GraspRefiner`] (the interface JTO also has): a refiner moves a noisy
//! target grasp against its object; a run judges it alone (then reached by the straight
//! line) or as the target TPGP plans to.
//!
//! - [`refinenet`]: GrabNet's RefineNet (Taheri et al. 2020) — the network;
//! - [`contactopt`]: ContactOpt (Grady et al. 2021) — DeepContact and the optimisation
//!   of a grasp towards the contact it predicts ([`contactopt::ContactOpt`]);
//! - [`grasptta`]: GraspTTA (Jiang et al. 2021) — ContactNet and the test-time
//!   adaptation of a grasp to the contact map it predicts ([`grasptta::Tta`]);
//! - [`train`]: the learned parts' training on a benchmark's train split (validated on other objects),
//!   checkpoints as safetensors + JSON sidecar, exact resume, and [`train::Refiner`],
//!   the trained network as a refiner.
//!
//! These are our reimplementations trained on our data, not the authors' models: label
//! their numbers so.

pub mod contactopt;
pub mod grasptta;
pub mod refinenet;
pub mod train;

use std::path::PathBuf;
use std::time::Instant;

use mano::HandLayer;
use sdf::GridSdf;
use tch::{Kind, Tensor};
use tpgp_opt::refine::{check_targets, keep_failed};
use tpgp_opt::{PlanError, Refined, Status};

pub use contactopt::DeepContact;
pub use grasptta::ContactNet;
pub use refinenet::RefineNet;
pub use train::Refiner;

#[derive(Debug, thiserror::Error)]
pub enum RefinerError {
    #[error("{0}")]
    Input(String),
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
    #[error(transparent)]
    Tensor(#[from] tensors::TensorError),
    #[error(transparent)]
    Hand(#[from] mano::ManoError),
    #[error(transparent)]
    Sdf(#[from] sdf::SdfError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

impl From<RefinerError> for tpgp_opt::PlanError {
    fn from(e: RefinerError) -> Self {
        match e {
            RefinerError::Hand(e) => Self::Hand(e),
            RefinerError::Sdf(e) => Self::Sdf(e),
            RefinerError::Torch(e) => Self::Torch(e),
            e => Self::Input(e.to_string()),
        }
    }
}

/// Rows the iterative refiners (GraspTTA, ContactOpt) optimise at once: their
/// nearest-point searches hold `[rows, N, V]`.
pub(crate) const CHUNK_ROWS: usize = 32;
/// An iterative refinement that moves a wrist further than this from its input (metres)
/// has diverged: the objects are smaller than it by far, the targets' noise by more.
const DIVERGED: f64 = 0.5;

/// An iterative refiner's `refine`: `step` refines `per_chunk` targets at a time (in the
/// layer's kind and device, on their rows of `field`); a row whose wrist moved more than
/// [`DIVERGED`], or whose result is not finite, fails with its input back, the message
/// naming the refiner (`what`) and the setting to lower (`knob`).
pub(crate) fn refine_in_chunks(
    layer: &HandLayer,
    field: &GridSdf,
    target: &Tensor,
    per_chunk: usize,
    (what, knob): (&str, &str),
    step: impl Fn(&GridSdf, &Tensor) -> Result<Tensor, RefinerError>,
) -> Result<Refined, PlanError> {
    let b = check_targets(field, target)? as usize;
    let clock = Instant::now();
    let per = per_chunk.max(1);
    let mut parts = Vec::new();
    for start in (0..b).step_by(per) {
        let len = per.min(b - start);
        let rows: Vec<i64> = (start as i64..(start + len) as i64).collect();
        let f = field.select_rows(&rows).map_err(RefinerError::from)?;
        let t = target
            .narrow(0, start as i64, len as i64)
            .to_kind(layer.kind())
            .to_device(layer.device());
        parts.push(step(&f, &t)?);
    }
    let pose = Tensor::cat(&parts, 0)
        .to_kind(target.kind())
        .to_device(target.device());
    let moved: Vec<f64> = Vec::try_from(
        (pose.narrow(1, 0, 3) - target.narrow(1, 0, 3).to_kind(pose.kind()))
            .norm_scalaropt_dim(2, [1], false)
            .to_kind(Kind::Double),
    )
    .map_err(RefinerError::from)?;
    let mut status: Vec<Status> = moved
        .iter()
        .map(|&m| {
            if m.is_finite() && m <= DIVERGED {
                Status::MaxIterations
            } else {
                Status::Failed(format!(
                    "{what} diverged (the wrist moved {m:.3} m; lower {knob})"
                ))
            }
        })
        .collect();
    let target = keep_failed(target, &pose, &mut status);
    Ok(Refined {
        target,
        status,
        seconds: clock.elapsed().as_secs_f64(),
    })
}
