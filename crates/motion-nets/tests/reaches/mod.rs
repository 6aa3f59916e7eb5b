//! The motion learners' shared test data: reaches to grasps round the fixture's ball.

use refiners::train::{Grasps, TrainData};
use tch::{Kind, Tensor};
use test_fixtures::Ball;
use tpgp_config::DataConfig;

/// A reach to grasp `g` over 30 frames: from its palm 15 cm higher and 5 cm out with
/// flat fingers, minimum-jerk in time, straight in the parameters.
pub fn reach(g: &[f64; 51]) -> Vec<[f64; 51]> {
    let mut s = *g;
    s[0] += 0.05;
    s[2] += 0.15;
    s[6..].fill(0.0);
    (0..=30)
        .map(|k| {
            let w = benchmark::motion::min_jerk(k as f64 / 30.0);
            std::array::from_fn(|i| s[i] + (g[i] - s[i]) * w)
        })
        .collect()
}

pub fn with_reaches(gt: Vec<[f64; 51]>) -> Grasps {
    Grasps {
        object: vec![0; gt.len()],
        approach: gt.iter().map(reach).collect(),
        gt,
    }
}

/// `n` grasps round the ball with their reaches, validated on the grasps turned by `val`.
pub fn reach_data<'a>(
    b: &Ball,
    field: &'a sdf::GridSdf,
    noise: &'a DataConfig,
    n: usize,
    val: &[f64],
) -> TrainData<'a> {
    TrainData {
        field,
        train: with_reaches(b.turns(n)),
        val: with_reaches(val.iter().map(|&phi| b.turned(phi)).collect()),
        noise,
        data: "ball reaches".into(),
    }
}

pub fn rows(p: &[[f64; 51]]) -> Tensor {
    Tensor::from_slice(p.as_flattened())
        .view([p.len() as i64, 51])
        .to_kind(Kind::Float)
}
