//! The cross-entropy method over TPGP's own trajectory parameterisation: a Gaussian over
//! the 2 × D timing parameters (a, l) of θ, D the hand's pose values (51 for MANO), so
//! CEM and TPGP search the same space of trajectories; sampled, scored by the same C_traj, refitted to the elites with
//! smoothing. One problem at a time; its population is scored as one batch.

use std::time::Instant;

use sdf::GridSdf;
use tch::{Kind, Tensor};
use tpgp_config::CemConfig;
use tpgp_opt::{Plan, PlanError, Planner, Status, TrajectoryPlanner, check_problem_dim, mapping};

/// CEM over TPGP's C_traj: `tpgp` is a planner without HPoser (JTO is not used).
pub struct Cem<'a> {
    pub tpgp: Planner<'a>,
    pub cfg: &'a CemConfig,
    /// Mixed with each problem's values into its own seed.
    pub seed: u64,
}

/// Standard normal draws from splitmix64 (Box–Muller), for reproducible populations.
fn normals(seed: u64, n: usize) -> Vec<f64> {
    let mut rng = util::SplitMix(seed);
    (0..n).map(|_| rng.gaussian()).collect()
}

impl TrajectoryPlanner for Cem<'_> {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        let b = check_problem_dim(field, start, target, self.tpgp.layer.pose_dim())?;
        self.tpgp.require_theta("CEM")?;
        let clock = Instant::now();
        let p = self.tpgp.config;
        let c = self.cfg;
        let kind = self.tpgp.layer.kind();
        let dev = start.device();
        let pop = c.population as i64;
        let dim = 2 * self.tpgp.layer.pose_dim();
        let elites = ((c.population as f64 * c.elite_fraction).ceil() as i64).clamp(1, pop);
        let mut best_al = Vec::new();
        let mut history = Vec::new();
        let mut status = Vec::new();
        for i in 0..b {
            let s = start.get(i).to_kind(kind).unsqueeze(0);
            let t = target.get(i).to_kind(kind).unsqueeze(0);
            let vals: Vec<f64> = Vec::try_from(
                Tensor::cat(&[&s, &t], 1)
                    .to_kind(Kind::Double)
                    .flatten(0, -1),
            )?;
            let seed = crate::seed_of(&vals, self.seed);
            let field_i = field.repeat_row(i, pop)?;
            let (sp, tp) = (s.expand([pop, -1], false), t.expand([pop, -1], false));
            let mut mean = Tensor::from_slice(&p.initial_logits(dim as usize / 2))
                .to_kind(kind)
                .to_device(dev);
            let mut std = Tensor::full([dim], c.init_std, (kind, dev));
            let mut best = (f64::INFINITY, mean.shallow_clone());
            let mut hist = Vec::new();
            let mut st = Status::MaxIterations;
            for it in 0..c.iterations {
                let eps = Tensor::from_slice(&normals(
                    seed.wrapping_add(it as u64),
                    (pop * dim) as usize,
                ))
                .view([pop, dim])
                .to_kind(kind)
                .to_device(dev);
                let al = &mean + eps * &std;
                let (a, l) = (al.narrow(1, 0, dim / 2), al.narrow(1, dim / 2, dim / 2));
                let cost = tch::no_grad(|| self.tpgp.trajectory_cost(&field_i, &sp, &tp, &a, &l))?;
                let cv: Vec<f64> = Vec::try_from(cost.to_kind(Kind::Double))?;
                if cv.iter().any(|x| !x.is_finite()) {
                    st = Status::Failed(format!("non-finite cost at iteration {it}"));
                    break;
                }
                let (sorted, idx) = cost.sort(0, false);
                let top: f64 = f64::try_from(sorted.get(0))?;
                if top < best.0 {
                    best = (top, al.get(i64::try_from(idx.get(0))?).detach());
                }
                hist.push(best.0);
                let e = al.index_select(0, &idx.narrow(0, 0, elites));
                let (em, es) = (
                    e.mean_dim(&[0i64][..], false, kind),
                    e.std_dim(&[0i64][..], false, false),
                );
                mean = &mean * (1.0 - c.smoothing) + em * c.smoothing;
                std = &std * (1.0 - c.smoothing) + es * c.smoothing;
            }
            best_al.push(best.1);
            history.push(hist);
            status.push(st);
        }
        let al = Tensor::stack(&best_al, 0);
        let half = dim / 2;
        let x = mapping::times(p.frames, kind, dev);
        let frames = self.tpgp.path(
            &start.to_kind(kind),
            &target.to_kind(kind),
            &al.narrow(1, 0, half),
            &al.narrow(1, half, half),
            &x,
        );
        Ok(Plan {
            frames,
            target: target.to_kind(kind),
            history,
            status,
            seconds: clock.elapsed().as_secs_f64(),
        })
    }
}
