//! Grasp refiners: one interface for everything that moves a target grasp before (or
//! instead of) planning towards it — JTO alone here, the learned and optimisation-based
//! refiners of Table II in the `refiners` crate — and [`RefineThenPlan`], which plans
//! any [`TrajectoryPlanner`] to a refiner's output.

use std::time::Instant;

use sdf::GridSdf;
use tch::Tensor;

use crate::planner::{DIM, Plan, PlanError, Planner, Status, TargetRefiner, TrajectoryPlanner};
use crate::tracker::Tracker;

/// Refined targets of a batch.
#[derive(Debug)]
pub struct Refined {
    /// `[B, 51]` hand parameters; a failed sample keeps its input target.
    pub target: Tensor,
    pub status: Vec<Status>,
    pub seconds: f64,
}

/// Refines `B` target grasps against their objects: `target` `[B, 51]` hand parameters,
/// row b answered by row b of `field` → [`Refined`].
pub trait GraspRefiner {
    fn refine(&self, field: &GridSdf, target: &Tensor) -> Result<Refined, PlanError>;
}

/// `[B, 51]` with one grid per sample. A row that is not finite is not refused here: the
/// refiner fails it alone ([`keep_failed`]) and the rest of the batch goes on.
pub fn check_targets(field: &GridSdf, target: &Tensor) -> Result<i64, PlanError> {
    let s = target.size();
    if s.len() != 2 || s[1] != DIM || field.batch() != s[0] {
        return Err(PlanError::Input(format!(
            "targets must be [B, 51] with one grid per sample; got {s:?} and {} grids",
            field.batch()
        )));
    }
    Ok(s[0])
}

/// Rows whose refinement failed (or became non-finite) take their input target back.
pub fn keep_failed(input: &Tensor, refined: &Tensor, status: &mut [Status]) -> Tensor {
    let bad: Vec<bool> = status
        .iter()
        .map(|s| matches!(s, Status::Failed(_)))
        .collect();
    let finite: Vec<bool> = Vec::try_from(refined.isfinite().all_dim(1, false))
        .unwrap_or_else(|_| vec![false; bad.len()]);
    let mut keep = Vec::with_capacity(bad.len());
    for (i, (&b, &f)) in bad.iter().zip(&finite).enumerate() {
        if !f && !b {
            status[i] = Status::Failed("refined target not finite".into());
        }
        keep.push(b || !f);
    }
    let mask = Tensor::from_slice(&keep)
        .to_device(input.device())
        .view([-1, 1]);
    input.to_kind(refined.kind()).where_self(&mask, refined)
}

/// JTO alone (Eq. 7 without a trajectory): `jto.iters` Adam steps on C_grasp from the
/// input target, in the planner's space (θ, or HPoser's latent with the prior's
/// round-trip error of the input added back to θp — in the cost of every step as in the
/// grasp returned, so that what is optimised is what comes back).
impl GraspRefiner for Planner<'_> {
    fn refine(&self, field: &GridSdf, target: &Tensor) -> Result<Refined, PlanError> {
        let b = check_targets(field, target)? as usize;
        let clock = Instant::now();
        let kind = self.layer.kind();
        let target = target.to_kind(kind).detach();
        let original = tch::no_grad(|| self.encode(&target)).detach();
        let stay = self.stay_reference(&original, &target);
        let points = self.object_points(field, &target)?;
        // The prior's reconstruction error of the input, kept (`exact_ends`' idea).
        let miss = self.prior.map(|_| {
            let n = self.theta_dim();
            tch::no_grad(|| target.narrow(1, 6, n) - self.decode(&original).narrow(1, 6, n))
        });
        let mut refiner = TargetRefiner::new(&original, self.config.lr, self.jto.steps());
        if let Some(m) = &miss {
            refiner = refiner.with_residual(m.shallow_clone());
        }
        // JTO runs its fixed number of steps; no early stop.
        let mut tracker = Tracker::new(b, f64::NEG_INFINITY);
        for it in 0..self.jto.iters {
            if !tracker.any_active() {
                break;
            }
            refiner.step_against(self, field, &stay, points.as_ref(), &mut tracker, it)?;
        }
        let refined = tch::no_grad(|| {
            let residual = miss.as_ref().map(|m| m.unsqueeze(1));
            self.hand_params(&refiner.refined().unsqueeze(1), residual.as_ref())
                .squeeze_dim(1)
        });
        let mut status: Vec<Status> = tracker
            .status
            .into_iter()
            .map(|s| match s {
                Status::Failed(m) => Status::Failed(m),
                _ => Status::MaxIterations,
            })
            .collect();
        let target_out = keep_failed(&target, &refined.detach(), &mut status);
        Ok(Refined {
            target: target_out,
            status,
            seconds: clock.elapsed().as_secs_f64(),
        })
    }
}

/// A refiner's target, then a planner's trajectory to it: the plan's target is the
/// refined one (the planner's own JTO, if on, refines it further), its time the sum of
/// both, and a sample whose refinement failed is planned to its input target and marked
/// failed.
pub struct RefineThenPlan<'a> {
    pub refiner: Box<dyn GraspRefiner + 'a>,
    pub planner: Box<dyn TrajectoryPlanner + 'a>,
}

impl TrajectoryPlanner for RefineThenPlan<'_> {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        crate::planner::check_problem(field, start, target)?;
        let r = self.refiner.refine(field, target)?;
        let refined = r.target.to_kind(target.kind()).to_device(target.device());
        let mut plan = self.planner.plan_batch(field, start, &refined)?;
        absorb(&mut plan, r, "refiner");
        Ok(plan)
    }
}

/// A plan to a pre-grasp, then the hand closes onto a grasp refined from it (ours, not
/// in the paper): `planner`'s trajectory ends at the pre-grasp; `closer` refines that
/// into the grasp; `frames` more poses move from the one to the other on the
/// minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = i / frames, every value of the 51
/// interpolated alike (the two differ by a refinement, a few degrees). The fingers
/// then meet the object together at the end instead of one by one on the way in. The
/// plan's target is the closed grasp, its time both steps'; a sample whose closing
/// refinement failed keeps its pre-grasp (the segment stands still) and is marked
/// failed.
pub struct PlanThenClose<'a> {
    pub planner: Box<dyn TrajectoryPlanner + 'a>,
    pub closer: Box<dyn GraspRefiner + 'a>,
    pub frames: usize,
}

/// `[B, k, 51]`: poses from `from` to `to` (`[B, 51]` each) at s(i / k), i = 1..=k,
/// ending exactly at `to`.
pub fn closing_segment(from: &Tensor, to: &Tensor, k: usize) -> Tensor {
    let tau = Tensor::arange_start(1, k as i64 + 1, (from.kind(), from.device())) / k as f64;
    let s = crate::planner::min_jerk(&tau).view([1, -1, 1]);
    let (a, b) = (from.unsqueeze(1), to.to_kind(from.kind()).unsqueeze(1));
    &a + (b - &a) * s
}

/// Adds a refinement's time to `plan` and marks failed the samples it failed, naming
/// the step (`what`).
fn absorb(plan: &mut Plan, r: Refined, what: &str) {
    plan.seconds += r.seconds;
    for (p, s) in plan.status.iter_mut().zip(r.status) {
        if let Status::Failed(m) = s {
            *p = Status::Failed(format!("{what}: {m}"));
        }
    }
}

impl TrajectoryPlanner for PlanThenClose<'_> {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        crate::planner::check_problem(field, start, target)?;
        if self.frames == 0 {
            return Err(PlanError::Input("the closing segment needs a frame".into()));
        }
        let mut plan = self.planner.plan_batch(field, start, target)?;
        let last = plan.frames.size()[1] - 1;
        let pre = plan.frames.select(1, last).detach();
        let r = self.closer.refine(field, &pre)?;
        let grasp = r.target.to_kind(pre.kind()).to_device(pre.device());
        let segment = closing_segment(&pre, &grasp, self.frames);
        plan.frames = Tensor::cat(&[plan.frames.detach(), segment], 1);
        plan.target = grasp;
        absorb(&mut plan, r, "closing");
        Ok(plan)
    }
}
