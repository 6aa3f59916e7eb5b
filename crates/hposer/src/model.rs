//! The VAE.

use tch::nn::{self, Module, ModuleT};
use tch::{Device, Kind, Tensor};

use crate::rotation::{matrix_to_axis_angle, rot6d_to_matrix};
use mano::HAND_POSE_DIM;
use tpgp_config::Activation;

/// The network and its variables (a VarStore that also holds BatchNorm statistics).
pub struct Hposer {
    pub vs: nn::VarStore,
    pub dim_z: i64,
    pub hidden: i64,
    pub dropout: f64,
    pub activation: Activation,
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
    /// A freshly initialised network (weights drawn from tch's RNG: seed it first).
    pub fn new(
        dim_z: i64,
        hidden: i64,
        dropout: f64,
        activation: Activation,
        device: Device,
    ) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        let d = HAND_POSE_DIM as i64;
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
            dec_out: lin("decoder.out", hidden, 15 * 6),
            vs,
            dim_z,
            hidden,
            dropout,
            activation,
        }
    }

    fn act(&self, x: &Tensor) -> Tensor {
        match self.activation {
            Activation::LeakyRelu => x.leaky_relu(),
            Activation::Silu => x.silu(),
        }
    }

    /// Posterior mean and standard deviation of θp `[N, 45]` → (`[N, dz]`, `[N, dz]`).
    /// `train` selects batch statistics and dropout; planning uses `false`.
    pub fn encode(&self, theta: &Tensor, train: bool) -> (Tensor, Tensor) {
        let x = self.enc_bn0.forward_t(theta, train);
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

    /// Rotation matrices `[N, 15, 3, 3]` of latent codes `[N, dz]`.
    pub fn decode_matrices(&self, z: &Tensor, train: bool) -> Tensor {
        let x = self
            .act(&self.dec_l1.forward(z))
            .dropout(self.dropout, train);
        let x = self.act(&self.dec_l2.forward(&x));
        rot6d_to_matrix(&self.dec_out.forward(&x)).reshape([-1, 15, 3, 3])
    }

    /// θp `[N, 45]` of latent codes `[N, dz]` (differentiable in z).
    pub fn decode(&self, z: &Tensor, train: bool) -> Tensor {
        let r = self.decode_matrices(z, train);
        matrix_to_axis_angle(&r.reshape([-1, 3, 3])).reshape([-1, HAND_POSE_DIM as i64])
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
