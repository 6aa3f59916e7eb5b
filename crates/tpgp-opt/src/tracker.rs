//! Per-sample bookkeeping of a batched optimisation, shared by TPGP, CHOMP and JTO: which
//! samples are still running, why each stopped, and its cost history. Samples never
//! interact: each stops on its own cost.

use tch::{Device, Tensor};

use crate::Status;

/// The state of `B` samples optimised together.
#[derive(Debug, Clone)]
pub struct Tracker {
    pub active: Vec<bool>,
    pub status: Vec<Status>,
    /// The cost per iteration, per sample (until it stopped).
    pub history: Vec<Vec<f64>>,
    prev: Vec<f64>,
    early_stop: f64,
}

impl Tracker {
    /// `b` samples, all active; a sample converges when its cost falls by less than
    /// `early_stop` in an iteration where stopping is allowed.
    pub fn new(b: usize, early_stop: f64) -> Self {
        Self {
            active: vec![true; b],
            status: vec![Status::MaxIterations; b],
            history: vec![Vec::new(); b],
            prev: vec![f64::INFINITY; b],
            early_stop,
        }
    }

    pub fn any_active(&self) -> bool {
        self.active.iter().any(|a| *a)
    }

    /// Indices of the samples still running.
    pub fn active_rows(&self) -> Vec<i64> {
        (0..self.active.len() as i64)
            .filter(|&i| self.active[i as usize])
            .collect()
    }

    /// `[B]` bool: the samples still running.
    pub fn mask(&self, device: Device) -> Tensor {
        Tensor::from_slice(&self.active).to_device(device)
    }

    /// Stops sample `i`: `what` (a cost or its gradient) was not finite at iteration `it`.
    pub fn fail(&mut self, i: usize, what: &str, it: usize) {
        self.active[i] = false;
        self.status[i] = Status::Failed(format!("non-finite {what} at iteration {it}"));
    }

    /// Appends sample `i`'s cost of this iteration to its history.
    pub fn record(&mut self, i: usize, cost: f64) {
        self.history[i].push(cost);
    }

    /// After the update: sample `i` converges when it is running, `may_stop` (e.g. the
    /// target is no longer being refined) and its cost fell by less than the threshold
    /// since the last iteration.
    pub fn settle(&mut self, i: usize, cost: f64, may_stop: bool) {
        if self.active[i] && may_stop && self.prev[i] - cost < self.early_stop {
            self.active[i] = false;
            self.status[i] = Status::Converged;
        }
        self.prev[i] = cost;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_stop_on_their_own_cost_and_failures_say_when() {
        let mut t = Tracker::new(3, 1e-3);
        for (it, costs) in [[5.0, 5.0, 5.0], [4.0, 4.9995, 1.0]].iter().enumerate() {
            for (i, &c) in costs.iter().enumerate() {
                t.record(i, c);
                t.settle(i, c, true);
            }
            if it == 0 {
                assert!(
                    t.active.iter().all(|a| *a),
                    "the first iteration never stops"
                );
            }
        }
        assert_eq!(t.status[1], Status::Converged);
        assert!(t.active[0] && t.active[2] && !t.active[1]);
        // While refining nobody stops, even on a flat cost.
        t.settle(0, 4.0, false);
        assert!(t.active[0]);
        t.fail(2, "cost or gradient", 7);
        assert_eq!(
            t.status[2],
            Status::Failed("non-finite cost or gradient at iteration 7".into())
        );
        assert_eq!(t.active_rows(), vec![0]);
        assert_eq!(t.history[1], vec![5.0, 4.9995]);
    }
}
