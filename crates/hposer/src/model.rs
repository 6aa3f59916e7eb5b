//! The VAE.

use tch::nn::{self, Module, ModuleT};
use tch::{Device, Kind, Tensor};

use crate::rotation::{matrix_to_axis_angle, rot6d_to_matrix};
use mano::HAND_POSE_DIM;
use tpgp_config::Activation;

/// What the prior's poses are.
#[derive(Debug, Clone, PartialEq)]
pub enum Space {
    /// MANO's θp: 15 joints × axis-angle (45 values), decoded through 6-D rotations.
    Mano,
    /// A robot hand's joint angles within their limits: the encoder sees each angle
    /// mapped to [−1, 1] across its range, the decoder's outputs are mapped back through a
    /// sigmoid, so every decoded pose lies within the limits.
    Joints { lower: Vec<f64>, upper: Vec<f64> },
}

impl Space {
    /// Values of one pose.
    pub fn dim(&self) -> i64 {
        match self {
            Space::Mano => HAND_POSE_DIM as i64,
            Space::Joints { lower, .. } => lower.len() as i64,
        }
    }
}

/// The network and its variables (a VarStore that also holds BatchNorm statistics).
pub struct Hposer {
    pub vs: nn::VarStore,
    pub dim_z: i64,
    pub hidden: i64,
    pub dropout: f64,
    pub activation: Activation,
    pub space: Space,
    /// `Space::Joints`' lower limits and ranges as `[1, n]` tensors.
    range: Option<(Tensor, Tensor)>,
    enc_bn0: nn::BatchNorm,
    enc_l1: nn::Linear,
    enc_bn1: nn::BatchNorm,
    enc_l2: nn::Linear,
    enc_l3: nn::Linear,
    enc_mu: nn::Linear,
    enc_sigma: nn::Linear,
    dec_l1: nn::Linear,
    dec_l2: nn::Linear,
    dec_out: nn::Linear,
}

impl Hposer {
    /// A freshly initialised network over MANO's θp (weights drawn from tch's RNG: seed
    /// it first).
    pub fn new(
        dim_z: i64,
        hidden: i64,
        dropout: f64,
        activation: Activation,
        device: Device,
    ) -> Self {
        Self::in_space(dim_z, hidden, dropout, activation, Space::Mano, device)
    }

    /// A freshly initialised network over `space`'s poses. A joint space needs at least
    /// one joint and every range finite and positive (the caller checks the limits).
    pub fn in_space(
        dim_z: i64,
        hidden: i64,
        dropout: f64,
        activation: Activation,
        space: Space,
        device: Device,
    ) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        let d = space.dim();
        let out = match &space {
            Space::Mano => 15 * 6,
            Space::Joints { .. } => d,
        };
        let range = match &space {
            Space::Mano => None,
            Space::Joints { lower, upper } => {
                let span: Vec<f32> = lower
                    .iter()
                    .zip(upper)
                    .map(|(l, u)| (u - l) as f32)
                    .collect();
                let lo: Vec<f32> = lower.iter().map(|&l| l as f32).collect();
                Some((
                    Tensor::from_slice(&lo).view([1, d]).to_device(device),
                    Tensor::from_slice(&span).view([1, d]).to_device(device),
                ))
            }
        };
        // VarStore paths nest by component: "encoder.fc1" → p / "encoder" / "fc1".
        let path = |name: &str| name.split('.').fold(p.clone(), |q, part| &q / part);
        let lin = |name: &str, i: i64, o: i64| nn::linear(path(name), i, o, Default::default());
        let bn = |name: &str, n: i64| nn::batch_norm1d(path(name), n, Default::default());
        Self {
            enc_bn0: bn("encoder.bn0", d),
            enc_l1: lin("encoder.fc1", d, hidden),
            enc_bn1: bn("encoder.bn1", hidden),
            enc_l2: lin("encoder.fc2", hidden, hidden),
            enc_l3: lin("encoder.fc3", hidden, hidden),
            enc_mu: lin("encoder.mu", hidden, dim_z),
            enc_sigma: lin("encoder.sigma", hidden, dim_z),
            dec_l1: lin("decoder.fc1", dim_z, hidden),
            dec_l2: lin("decoder.fc2", hidden, hidden),
            dec_out: lin("decoder.out", hidden, out),
            vs,
            dim_z,
            hidden,
            dropout,
            activation,
            space,
            range,
        }
    }

    fn act(&self, x: &Tensor) -> Tensor {
        match self.activation {
            Activation::LeakyRelu => x.leaky_relu(),
            Activation::Silu => x.silu(),
        }
    }

    /// Values of one pose: 45 for MANO's θp, the joint count for a joint space.
    pub fn theta_dim(&self) -> i64 {
        self.space.dim()
    }

    /// Posterior mean and standard deviation of poses `[N, theta_dim]` → (`[N, dz]`,
    /// `[N, dz]`). `train` selects batch statistics and dropout; planning uses `false`.
    pub fn encode(&self, theta: &Tensor, train: bool) -> (Tensor, Tensor) {
        let input = match &self.range {
            None => theta.shallow_clone(),
            Some((lo, span)) => {
                let (lo, span) = (lo.to_kind(theta.kind()), span.to_kind(theta.kind()));
                (theta - lo) / span * 2.0 - 1.0
            }
        };
        let x = self.enc_bn0.forward_t(&input, train);
        let x = self.act(&self.enc_l1.forward(&x));
        let x = self
            .enc_bn1
            .forward_t(&x, train)
            .dropout(self.dropout, train);
        let x = self.enc_l3.forward(&self.enc_l2.forward(&x));
        (
            self.enc_mu.forward(&x),
            self.enc_sigma.forward(&x).softplus(),
        )
    }

    /// The decoder's raw output `[N, 90 or n]` of latent codes `[N, dz]`.
    fn decode_raw(&self, z: &Tensor, train: bool) -> Tensor {
        let x = self
            .act(&self.dec_l1.forward(z))
            .dropout(self.dropout, train);
        let x = self.act(&self.dec_l2.forward(&x));
        self.dec_out.forward(&x)
    }

    /// Rotation matrices `[N, 15, 3, 3]` of latent codes `[N, dz]` (MANO's space; a
    /// joint space has none: its [`Self::decode`] is the angles).
    pub fn decode_matrices(&self, z: &Tensor, train: bool) -> Tensor {
        rot6d_to_matrix(&self.decode_raw(z, train)).reshape([-1, 15, 3, 3])
    }

    /// Poses `[N, theta_dim]` of latent codes `[N, dz]` (differentiable in z): θp for
    /// MANO, joint angles within the limits for a joint space.
    pub fn decode(&self, z: &Tensor, train: bool) -> Tensor {
        match &self.range {
            None => {
                let r = self.decode_matrices(z, train);
                matrix_to_axis_angle(&r.reshape([-1, 3, 3])).reshape([-1, HAND_POSE_DIM as i64])
            }
            Some((lo, span)) => {
                let x = self.decode_raw(z, train);
                lo.to_kind(x.kind()) + span.to_kind(x.kind()) * x.sigmoid()
            }
        }
    }

    /// decode(encode(θ).mean), in eval mode.
    pub fn reconstruct(&self, theta: &Tensor) -> Tensor {
        let (mu, _) = self.encode(theta, false);
        self.decode(&mu, false)
    }

    /// Every variable with its name, sorted (weights and BatchNorm statistics).
    pub fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut v: Vec<(String, Tensor)> = self.vs.variables().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    pub fn kind(&self) -> Kind {
        self.enc_l1.ws.kind()
    }
}
