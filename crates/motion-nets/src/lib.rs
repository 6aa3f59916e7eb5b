//! Table I's learned motion baselines, reimplemented and trained in this workspace, each
//! a [`tpgp_opt::TrajectoryPlanner`] (the interface TPGP, CHOMP and CEM answer):
//!
//! - [`goal`]: GOAL's motion network MNet (Taheri et al. 2022) on the hand alone —
//!   [`goal::Mnet`], trained on the benchmark's ground-truth approaches, and
//!   [`goal::GoalPlanner`], its roll-out from the start to a goal grasp.
//! - [`toch`]: TOCH's correspondence-field denoiser (Zhou et al. 2022) — [`toch::Toch`],
//!   trained on the same approaches against the straight line to a noisy grasp, and
//!   [`toch::TochPlanner`], which fits the straight line to its denoised field.
//!
//! They train through [`refiners::train::fit`], with the grasp refiners' data, schedule,
//! checkpoint and resume rules. These are our reimplementations trained on our data,
//! not the authors' models: label their numbers so.

pub mod goal;
pub mod toch;

pub use goal::{GoalPlanner, Mnet};

use tch::Tensor;
use tpgp_opt::{Status, mapping};

/// A learned planner's motions `[B, T + 1, 51]` (`start`'s kind and device) with each row
/// that is not `finite` replaced by the straight line from its start to its target, and
/// the rows' statuses (a replaced row fails: "`what` is not finite").
fn keep_finite(
    motions: &Tensor,
    finite: &[bool],
    start: &Tensor,
    target: &Tensor,
    frames: usize,
    what: &str,
) -> (Tensor, Vec<Status>) {
    let line = mapping::linear(start, target, frames);
    let ok = Tensor::from_slice(finite)
        .view([finite.len() as i64, 1, 1])
        .to_device(start.device());
    let status = finite
        .iter()
        .map(|&f| {
            if f {
                Status::Converged
            } else {
                Status::Failed(format!("{what} is not finite"))
            }
        })
        .collect();
    (motions.where_self(&ok, &line), status)
}
pub use toch::{HandGeometry, Toch, TochPlanner};
