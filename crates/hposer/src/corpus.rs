//! Pose corpora to train on.
//!
//! [`anatomical`] is a stand-in until the grasp synthesiser's corpus exists (and for users
//! without GRAB): finger poses drawn from the hand's own anatomical frames — per finger one
//! curl in [0, 1] of a closed fist (MCP 80°, PIP 95°, DIP 55°; thumb 20°, 45°, 55°) plus
//! ±4° of independent flexion and ±2° of abduction noise per joint. It is correlated like
//! real grasps (joints of a finger move together) but knows nothing about objects.

use tch::{Device, Kind, Tensor};

use mano::{Finger, HandModel};

/// `n` anatomical finger poses `[n, 45]` (float32) for `model`, from `seed`.
pub fn anatomical(model: &HandModel, n: usize, seed: u64) -> Tensor {
    tch::manual_seed(seed as i64);
    let curls: Vec<f64> =
        Vec::try_from(Tensor::rand([n as i64, 5], (Kind::Double, Device::Cpu)).flatten(0, -1))
            .unwrap_or_default();
    let noise: Vec<f64> = Vec::try_from(
        ((Tensor::rand([n as i64, 30], (Kind::Double, Device::Cpu)) - 0.5) * 0.15).flatten(0, -1),
    )
    .unwrap_or_default();
    let fist = [80f64, 95.0, 55.0].map(f64::to_radians);
    let thumb = [20f64, 45.0, 55.0].map(f64::to_radians);
    let mut out = Vec::with_capacity(n * 45);
    for i in 0..n {
        let mut flex = [0.0; 15];
        let mut abd = [0.0; 15];
        for (fi, f) in Finger::ALL.iter().enumerate() {
            let base = if *f == Finger::Thumb { thumb } else { fist };
            for (k, j) in f.joints().iter().enumerate() {
                flex[j - 1] = curls[i * 5 + fi] * base[k] + noise[i * 30 + (j - 1)];
                abd[j - 1] = noise[i * 30 + 15 + (j - 1)] * 0.5;
            }
        }
        out.extend(model.anatomical_pose(&flex, &abd));
    }
    Tensor::from_slice(&out)
        .view([n as i64, 45])
        .to_kind(Kind::Float)
}
