//! Adam on plain tensors, with a per-sample mask: a sample that has stopped keeps its
//! parameters exactly (its moments freeze too), so each sample's optimisation is the
//! same whatever else shares its batch.

use tch::Tensor;

/// Adam state for one parameter tensor of shape `[B, …]`.
pub struct Adam {
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    m: Tensor,
    v: Tensor,
    /// Steps taken, per sample `[B]` (bias correction counts only a sample's own steps).
    t: Tensor,
}

impl Adam {
    /// PyTorch's defaults (β = 0.9, 0.999; ε = 1e-8) with learning rate `lr`.
    pub fn new(param: &Tensor, lr: f64) -> Self {
        let b = param.size()[0];
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            m: param.zeros_like(),
            v: param.zeros_like(),
            t: Tensor::zeros([b], (param.kind(), param.device())),
        }
    }

    /// Sets the learning rate of the steps to come (a schedule's).
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// The state as named tensors (`{prefix}.m`, `.v`, `.t`), for checkpoints.
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        vec![
            (format!("{prefix}.m"), self.m.shallow_clone()),
            (format!("{prefix}.v"), self.v.shallow_clone()),
            (format!("{prefix}.t"), self.t.shallow_clone()),
        ]
    }

    /// Restores a state written by [`Self::state`] (shapes must match the parameter's).
    pub fn set_state(&mut self, m: Tensor, v: Tensor, t: Tensor) -> Result<(), String> {
        if m.size() != self.m.size() || v.size() != self.v.size() || t.size() != self.t.size() {
            return Err(format!(
                "optimiser state has shapes {:?}, {:?}, {:?}; expected {:?}, {:?}, {:?}",
                m.size(),
                v.size(),
                t.size(),
                self.m.size(),
                self.v.size(),
                self.t.size()
            ));
        }
        let (k, d) = (self.m.kind(), self.m.device());
        self.m = m.to_kind(k).to_device(d);
        self.v = v.to_kind(k).to_device(d);
        self.t = t.to_kind(k).to_device(d);
        Ok(())
    }

    /// One step on `param` (a leaf without grad tracking) given `grad`, for the samples
    /// where `active` (`[B]` bool) is set; returns the new parameter.
    pub fn step(&mut self, param: &Tensor, grad: &Tensor, active: &Tensor) -> Tensor {
        let shape: Vec<i64> = std::iter::once(param.size()[0])
            .chain(std::iter::repeat_n(1, param.dim() - 1))
            .collect();
        let on = active.view(shape.as_slice()).expand_as(param);
        let m = &self.m * self.beta1 + grad * (1.0 - self.beta1);
        let v = &self.v * self.beta2 + grad.square() * (1.0 - self.beta2);
        let t = &self.t + active.to_kind(param.kind());
        // Bias correction with each sample's own step count (≥ 1 where it matters).
        let tb = t.clamp_min(1.0).view(shape.as_slice());
        let c1: Tensor = 1.0 - Tensor::full_like(&tb, self.beta1).pow(&tb);
        let c2: Tensor = 1.0 - Tensor::full_like(&tb, self.beta2).pow(&tb);
        let mhat = &m / c1;
        let vhat = &v / c2;
        let stepped = param - mhat / (vhat.sqrt() + self.eps) * self.lr;
        self.m = m.where_self(&on, &self.m);
        self.v = v.where_self(&on, &self.v);
        self.t = t;
        stepped.where_self(&on, param)
    }
}

/// Named tensors (a network's variables, or its optimisers).
pub type Named<T> = Vec<(String, T)>;

/// The trainable variables of `named` (those that require a gradient) and an Adam with
/// `lr` for each, in the same order: what [`descend`] steps.
pub fn trainable(named: Vec<(String, Tensor)>, lr: f64) -> (Named<Tensor>, Named<Adam>) {
    let vars: Vec<(String, Tensor)> = named
        .into_iter()
        .filter(|(_, t)| t.requires_grad())
        .collect();
    let adams = vars
        .iter()
        .map(|(name, t)| (name.clone(), Adam::new(t, lr)))
        .collect();
    (vars, adams)
}

/// One training step of `vars` (each with its optimiser in `adams`, in the same order)
/// on `loss`: gradients zeroed, backward, then Adam on every variable, with PyTorch's
/// coupled L2 `weight_decay` added to the gradient. Returns the loss; when it is not
/// finite no step is taken (the caller reports the divergence).
pub fn descend(
    vars: &[(String, Tensor)],
    adams: &mut [(String, Adam)],
    loss: &Tensor,
    weight_decay: f64,
) -> Result<f64, tch::TchError> {
    for (_, v) in vars {
        v.shallow_clone().zero_grad();
    }
    loss.backward();
    let lv = f64::try_from(loss)?;
    if !lv.is_finite() {
        return Ok(lv);
    }
    let _guard = tch::no_grad_guard();
    for ((_, v), (_, a)) in vars.iter().zip(adams.iter_mut()) {
        let g = if weight_decay > 0.0 {
            v.grad() + v.detach() * weight_decay
        } else {
            v.grad()
        };
        let on = Tensor::ones([v.size()[0]], (tch::Kind::Bool, v.device()));
        let new = a.step(&v.detach(), &g, &on);
        v.shallow_clone().copy_(&new);
    }
    Ok(lv)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn matches_torch_adam_and_freezes_inactive_samples() {
        // A quadratic per sample; only sample 0 is active.
        let o = (Kind::Double, Device::Cpu);
        let target = Tensor::from_slice(&[1.0f64, -2.0, 0.5, 3.0]).view([2, 2]);
        let mut p = Tensor::zeros([2, 2], o);
        let mut opt = Adam::new(&p, 0.1);
        let active = Tensor::from_slice(&[true, false]);
        for _ in 0..50 {
            let g = (&p - &target) * 2.0;
            p = opt.step(&p, &g, &active);
        }
        let row1: Vec<f64> = Vec::try_from(p.get(1)).unwrap();
        assert_eq!(row1, vec![0.0, 0.0], "inactive sample untouched");
        // Reference: the same 50 Adam steps written out by hand for row 0.
        let (mut x, mut m, mut v) = ([0.0f64; 2], [0.0f64; 2], [0.0f64; 2]);
        let tg = [1.0, -2.0];
        for t in 1..=50 {
            for k in 0..2 {
                let g = 2.0 * (x[k] - tg[k]);
                m[k] = 0.9 * m[k] + 0.1 * g;
                v[k] = 0.999 * v[k] + 0.001 * g * g;
                let mh = m[k] / (1.0 - 0.9f64.powi(t));
                let vh = v[k] / (1.0 - 0.999f64.powi(t));
                x[k] -= 0.1 * mh / (vh.sqrt() + 1e-8);
            }
        }
        let row0: Vec<f64> = Vec::try_from(p.get(0)).unwrap();
        for k in 0..2 {
            assert!((row0[k] - x[k]).abs() < 1e-12, "{row0:?} vs {x:?}");
        }
    }
}
