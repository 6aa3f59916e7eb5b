//! Linear interpolation of (θt, θg, θp) from start to target: the paper's "Baseline".

use std::time::Instant;

use sdf::GridSdf;
use tch::Tensor;
use tpgp_opt::{Plan, PlanError, Status, TrajectoryPlanner, check_problem, mapping};

/// `frames + 1` poses, evenly spaced from start to target.
pub struct Linear {
    pub frames: usize,
}

impl TrajectoryPlanner for Linear {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        let b = check_problem(field, start, target)? as usize;
        let clock = Instant::now();
        let frames = mapping::linear(start, target, self.frames);
        Ok(Plan {
            frames,
            target: target.shallow_clone(),
            history: vec![Vec::new(); b],
            status: vec![Status::Converged; b],
            seconds: clock.elapsed().as_secs_f64(),
        })
    }
}
