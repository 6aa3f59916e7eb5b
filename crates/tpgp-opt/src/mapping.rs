//! The mapping function (Eq. 1) and the trajectory it parameterises (Eq. 2–4).

use tch::{Kind, Tensor};
use tpgp_config::{AccelTerm, PlannerConfig};

/// The fixed shape of F: σ and the form of its accelerating term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    pub sigma: f64,
    pub accel: AccelTerm,
}

impl Shape {
    /// Eq. 1 as printed, with this σ.
    pub fn paper(sigma: f64) -> Self {
        Self {
            sigma,
            accel: AccelTerm::Root,
        }
    }
}

impl From<&PlannerConfig> for Shape {
    fn from(c: &PlannerConfig) -> Self {
        Self {
            sigma: c.sigma,
            accel: c.accel_term,
        }
    }
}

/// F(x, a, l) = S(a)·A(x) + S(l)·x^σ + (1 − S(a) − S(l))·x, S the sigmoid and A the
/// accelerating term: x^(1/σ) (Eq. 1) or 1 − (1 − x)^σ ([`AccelTerm::EaseOut`]).
///
/// `x`: `[T + 1]` normalised times in [0, 1]; `a`, `l`: `[B, D]`. Returns `[B, T + 1, D]`.
/// F(0) = 0 and F(1) = 1 for any (a, l): the trajectory always starts at the start and
/// ends at the target; the first term accelerates early, the second decelerates.
pub fn mapping(x: &Tensor, a: &Tensor, l: &Tensor, shape: Shape) -> Tensor {
    let sigma = shape.sigma;
    let sa = a.sigmoid().unsqueeze(1); // [B, 1, D]
    let sl = l.sigmoid().unsqueeze(1);
    let x = x.to_kind(a.kind()).view([1, -1, 1]); // [1, T+1, 1]
    let fast = match shape.accel {
        AccelTerm::Root => x.pow_tensor_scalar(1.0 / sigma),
        AccelTerm::EaseOut => {
            let rest: Tensor = 1.0 - &x;
            1.0 - rest.pow_tensor_scalar(sigma)
        }
    };
    let slow = x.pow_tensor_scalar(sigma);
    &sa * fast + &sl * slow + (1.0 - &sa - &sl) * &x
}

/// x_i = i / T for i = 0..=T, `[T + 1]`.
pub fn times(frames: usize, kind: Kind, device: tch::Device) -> Tensor {
    Tensor::arange(frames as i64 + 1, (kind, device)) / frames as f64
}

/// f̂ⁱ = Δf · F(x_i, a, l) + f⁰ for every frame: `start`, `target`, `a`, `l` are `[B, D]`,
/// the result `[B, T + 1, D]`.
pub fn trajectory(
    start: &Tensor,
    target: &Tensor,
    a: &Tensor,
    l: &Tensor,
    x: &Tensor,
    shape: Shape,
) -> Tensor {
    let delta = (target - start).unsqueeze(1);
    delta * mapping(x, a, l, shape) + start.unsqueeze(1)
}

/// The straight line between the same endpoints (F(x) = x), every frame planners and
/// baselines compare against: `start`, `target` `[B, D]` → `[B, frames + 1, D]`.
pub fn linear(start: &Tensor, target: &Tensor, frames: usize) -> Tensor {
    let x = times(frames, start.kind(), start.device()).view([1, -1, 1]);
    (target - start).unsqueeze(1) * x + start.unsqueeze(1)
}
