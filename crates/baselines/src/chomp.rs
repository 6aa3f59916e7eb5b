//! CHOMP (Ratliff et al. 2009) on TPGP's costs: a discrete trajectory ξ of T + 1 frames
//! × the hand's pose values (51 for MANO) with fixed endpoints (the target moves only
//! under JTO, and the interior moves with it, see [`carry`]), the smoothness metric
//! A = KᵀK of second differences, and the covariant update
//!
//!   ξ ← ξ − η⁻¹ A⁻¹ (∇U_obs + λ ∇F_smooth),   F_smooth = ½ ‖Kξ + e‖²,
//!
//! U_obs = γ₀·mean C_ptr + γ₁·mean C_dir over the interior frames (the same penetration
//! and palm-direction terms TPGP minimises; stated here because CHOMP's paper has only an
//! obstacle term). η⁻¹ is set each iteration so the largest change of a translation and
//! of an angle stays within `chomp.max_step`. A⁻¹ is formed once from the Cholesky
//! factor of A (A is n × n with n = T − 1, and the same for every dimension). A hand
//! with bounded values (a robot's joint limits) has every step projected into them.

use std::time::Instant;

use sdf::GridSdf;
use tch::{Kind, Tensor};
use tpgp_config::ChompConfig;
use tpgp_opt::{
    Plan, PlanError, Planner, TargetRefiner, Tracker, TrajectoryPlanner, check_problem_dim, costs,
};

/// A = KᵀK for `n` interior frames, K the second-difference operator (tridiagonal
/// 1, −2, 1), row-major.
pub fn smoothness_matrix(n: usize) -> Vec<f64> {
    let k = |i: usize, j: usize| -> f64 {
        match i.abs_diff(j) {
            0 => -2.0,
            1 => 1.0,
            _ => 0.0,
        }
    };
    let mut a = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            a[i * n + j] = (0..n).map(|r| k(r, i) * k(r, j)).sum();
        }
    }
    a
}

/// A⁻¹ through the Cholesky factorisation, row-major.
pub fn smoothness_inverse(n: usize) -> Result<Vec<f64>, PlanError> {
    spd_inverse(&smoothness_matrix(n), n)
        .ok_or_else(|| PlanError::Input("the smoothness matrix is not positive definite".into()))
}

/// The inverse of a symmetric positive-definite `n × n` matrix (row-major) from its
/// Cholesky factor A = LLᵀ: the columns of A⁻¹ solve LLᵀx = e_j. `None` when a pivot is
/// not positive (A is not positive definite). O(n³); A here is at most a few hundred
/// frames across.
fn spd_inverse(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s = a[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    let mut inv = vec![0.0; n * n];
    let mut y = vec![0.0; n];
    for col in 0..n {
        // Forward: L y = e_col; back: Lᵀ x = y.
        for i in 0..n {
            let e = f64::from(u8::from(i == col));
            y[i] = (e - (0..i).map(|k| l[i * n + k] * y[k]).sum::<f64>()) / l[i * n + i];
        }
        for i in (0..n).rev() {
            let x = (y[i]
                - (i + 1..n)
                    .map(|k| l[k * n + i] * inv[k * n + col])
                    .sum::<f64>())
                / l[i * n + i];
            inv[i * n + col] = x;
        }
    }
    Some(inv)
}

/// CHOMP over TPGP's costs: `tpgp` (a planner without HPoser) supplies the cost terms, γ,
/// the frame count and, with `jto`, the target refinement.
pub struct Chomp<'a> {
    pub tpgp: Planner<'a>,
    pub cfg: &'a ChompConfig,
    /// Refine the target with JTO in the first `jto.iters` iterations.
    pub jto: bool,
    /// The covariant update (A⁻¹); `false` gives plain gradient descent on the same cost
    /// (for comparison).
    pub covariant: bool,
}

/// Second differences of `[B, T + 1, D]` frames at the interior frames → `[B, T − 1, D]`.
fn second_differences(f: &Tensor) -> Tensor {
    let t = f.size()[1];
    f.narrow(1, 0, t - 2) - f.narrow(1, 1, t - 2) * 2.0 + f.narrow(1, 2, t - 2)
}

/// The interior frames `[B, T − 1, D]` after the end of a `T`-segment path moved by
/// `delta` `[B, D]`: frame i moves by (i / T)·delta. The added ramp has no second
/// differences, so the smoothness cost and its gradient are what they were and the path
/// keeps its shape, its last segment following the end. Without it CHOMP + JTO's
/// interior would reach JTO's moving target only through the smoothness term's steps,
/// and the last frame would jump to the refined target.
pub fn carry(interior: &Tensor, delta: &Tensor, frames: i64) -> Tensor {
    let n = interior.size()[1];
    let ramp = Tensor::arange_start(1, n + 1, (interior.kind(), interior.device())) / frames as f64;
    interior + ramp.view([1, n, 1]) * delta.unsqueeze(1)
}

impl TrajectoryPlanner for Chomp<'_> {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        let dim = self.tpgp.layer.pose_dim();
        let b = check_problem_dim(field, start, target, dim)?;
        self.tpgp.require_theta("CHOMP")?;
        let clock = Instant::now();
        let p = self.tpgp.config;
        let kind = self.tpgp.layer.kind();
        let dev = start.device();
        let t = p.frames as i64;
        let n = t - 1;
        let ainv = if self.covariant {
            Tensor::from_slice(&smoothness_inverse(n as usize)?)
                .view([n, n])
                .to_kind(kind)
                .to_device(dev)
        } else {
            Tensor::eye(n, (kind, dev))
        };
        let start = start.to_kind(kind).detach();
        let original = target.to_kind(kind).detach();
        let lin = tpgp_opt::mapping::linear(&start, &original, p.frames);
        let mut interior = lin.narrow(1, 1, n).detach();
        let mut refiner = TargetRefiner::new(&original, p.lr, self.tpgp.jto.steps());
        // A hand with bounded values (a robot's joint limits): every frame and the
        // refined target are projected back into them after each step.
        let limits = self.tpgp.layer.pose_limits().map(|(lo, hi)| {
            (
                lo.to_kind(kind).to_device(dev).unsqueeze(0),
                hi.to_kind(kind).to_device(dev).unsqueeze(0),
            )
        });
        if let Some((lo, hi)) = &limits {
            refiner = refiner.within(lo.shallow_clone(), hi.shallow_clone());
        }
        let points = if self.jto {
            self.tpgp.object_points(field, &original)?
        } else {
            None
        };
        let bu = b as usize;
        let mut tr = Tracker::new(bu, self.cfg.early_stop);
        let lambda = self.cfg.smoothness;
        // `iterations` steps, each evaluated: the last evaluation takes no step.
        for it in 0..=self.cfg.iterations {
            if !tr.any_active() {
                break;
            }
            let xi = interior.detach().set_requires_grad(true);
            let target = refiner.refined().detach();
            let full = Tensor::cat(
                &[start.unsqueeze(1), xi.shallow_clone(), target.unsqueeze(1)],
                1,
            );
            let mut pending = Vec::new();
            let (ptr, dir) = self
                .tpgp
                .frame_costs_deferred(field, &full, Some(&mut pending))?;
            let obs = costs::frame_means(&ptr, &dir, p.gamma, 1, n);
            obs.sum(kind).backward();
            self.tpgp.finish_backward(pending)?;
            let g_obs = xi.grad();
            let d = second_differences(&full.detach());
            let smooth = d.square().sum_dim_intlist(&[1i64, 2][..], false, kind) * (0.5 * lambda);
            // ∇F_smooth = Kᵀ(Kξ + e) = K D (K is symmetric): second differences of D
            // padded with zeros.
            let z = Tensor::zeros([b, 1, dim], (kind, dev));
            let g_smooth = second_differences(&Tensor::cat(&[&z, &d, &z], 1));
            let grad = (&g_obs + g_smooth * lambda).nan_to_num(0.0, 0.0, 0.0);
            let cost: Vec<f64> = Vec::try_from((obs.detach() + smooth).to_kind(Kind::Double))?;
            let bad: Vec<bool> = Vec::try_from(
                g_obs
                    .isfinite()
                    .logical_not()
                    .flatten(1, -1)
                    .any_dim(1, false),
            )?;
            for i in 0..bu {
                if !tr.active[i] {
                    continue;
                }
                if !cost[i].is_finite() || bad[i] {
                    tr.fail(i, "cost or gradient", it);
                } else {
                    tr.record(i, cost[i]);
                }
            }
            // Stop before the step, and take no step after the last evaluation: the plan
            // returned is the one its last recorded cost was evaluated at.
            let jto_on = self.jto && it < self.tpgp.jto.iters;
            for i in 0..bu {
                tr.settle(i, cost[i], !jto_on);
            }
            if it == self.cfg.iterations {
                break;
            }
            let step = ainv.matmul(&grad);
            // η⁻¹ per sample: the largest translation and angle changes within bounds.
            let big = |lo: i64, len: i64| {
                step.narrow(2, lo, len)
                    .abs()
                    .flatten(1, -1)
                    .amax(&[1i64][..], false)
                    .clamp_min(1e-12)
            };
            let scale = (Tensor::full([b], self.cfg.max_step[0], (kind, dev)) / big(0, 3))
                .minimum(&(Tensor::full([b], self.cfg.max_step[1], (kind, dev)) / big(3, dim - 3)))
                .clamp_max(1.0);
            let on = tr.mask(dev).to_kind(kind).view([b, 1, 1]);
            interior = (&interior - step * scale.view([b, 1, 1]) * on).detach();
            if jto_on {
                let before = refiner.refined().detach();
                refiner.step(&self.tpgp, field, points.as_ref(), &mut tr, it)?;
                interior = carry(&interior, &(refiner.refined().detach() - before), t);
            }
            if let Some((lo, hi)) = &limits {
                interior = interior.maximum(&lo.unsqueeze(1)).minimum(&hi.unsqueeze(1));
            }
        }
        let target = refiner.refined().detach();
        let frames = Tensor::cat(&[start.unsqueeze(1), interior, target.unsqueeze(1)], 1);
        Ok(Plan {
            frames,
            target,
            history: tr.history,
            status: tr.status,
            seconds: clock.elapsed().as_secs_f64(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::spd_inverse;

    #[test]
    fn spd_inverse_times_the_matrix_is_the_identity() {
        let a = [4.0, 2.0, 0.0, 2.0, 5.0, 1.0, 0.0, 1.0, 3.0];
        let inv = spd_inverse(&a, 3).unwrap();
        // det = 4·14 − 2·6 = 44; A⁻¹[0][0] = (5·3 − 1·1) / 44.
        assert!((inv[0] - 14.0 / 44.0).abs() < 1e-15);
        for i in 0..3 {
            for j in 0..3 {
                let p: f64 = (0..3).map(|k| a[i * 3 + k] * inv[k * 3 + j]).sum();
                assert!(
                    (p - f64::from(u8::from(i == j))).abs() < 1e-14,
                    "({i}, {j}): {p}"
                );
            }
        }
    }

    #[test]
    fn an_indefinite_matrix_has_no_cholesky_inverse() {
        assert!(spd_inverse(&[1.0, 2.0, 2.0, 1.0], 2).is_none());
        assert!(spd_inverse(&[1.0, 0.0, 0.0, f64::NAN], 2).is_none());
    }
}
