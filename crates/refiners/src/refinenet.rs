//! RefineNet (GrabNet's refiner, Taheri et al. 2020), reimplemented on this hand layer.
//!
//! The input of one iteration is the hand vertices' signed distances to the object
//! (`[B, V]`, BatchNorm'd), the hand's 16 rotations in the continuous 6-D form (global
//! first, then the 15 joints: `[B, 96]`) and its translation relative to the object's
//! grid centre (`[B, 3]`). Three residual blocks (the second and third also see the
//! input again) with dropout give an additive update of the rotations and the
//! translation; the distances are recomputed and the step repeated `iters` times. The
//! hand is posed from its rotation matrices directly — the fingers through the layer,
//! the global rotation about the root joint, `v = R(v₀ − j₀) + j₀ + t` — so no
//! axis-angle logarithm of the global rotation sits inside the network's gradient.

use mano::layer::rodrigues;
use mano::{HandLayer, HandParams};
use sdf::GridSdf;
use tch::nn::{self, Module, ModuleT};
use tch::{Device, Kind, Tensor};
use tpgp_config::RefinenetConfig;

use crate::RefinerError;
use hposer::rotation::{matrix_to_axis_angle, rot6d_to_matrix};

/// The rotations of one hand in the 6-D form.
pub const ROT6D: i64 = 16 * 6;

/// GrabNet's residual block: LeakyReLU(0.2)(BN(fc2(LeakyReLU(BN(fc1 x)))) + skip), the
/// skip LeakyReLU(fc3 x) when the widths differ.
pub struct ResBlock {
    fc1: nn::Linear,
    bn1: nn::BatchNorm,
    fc2: nn::Linear,
    bn2: nn::BatchNorm,
    fc3: Option<nn::Linear>,
}

pub fn leaky(x: &Tensor) -> Tensor {
    x.maximum(&(x * 0.2))
}

impl ResBlock {
    pub fn new(p: nn::Path<'_>, fin: i64, fout: i64, neurons: i64) -> Self {
        Self {
            fc1: nn::linear(&p / "fc1", fin, neurons, Default::default()),
            bn1: nn::batch_norm1d(&p / "bn1", neurons, Default::default()),
            fc2: nn::linear(&p / "fc2", neurons, fout, Default::default()),
            bn2: nn::batch_norm1d(&p / "bn2", fout, Default::default()),
            fc3: (fin != fout).then(|| nn::linear(&p / "fc3", fin, fout, Default::default())),
        }
    }

    pub fn forward(&self, x: &Tensor, train: bool) -> Tensor {
        let skip = match &self.fc3 {
            Some(f) => leaky(&f.forward(x)),
            None => x.shallow_clone(),
        };
        let h = leaky(&self.bn1.forward_t(&self.fc1.forward(x), train));
        leaky(&(self.bn2.forward_t(&self.fc2.forward(&h), train) + skip))
    }
}

/// The network (a VarStore that also holds the BatchNorm statistics).
pub struct RefineNet {
    pub vs: nn::VarStore,
    pub vertices: i64,
    pub iters: usize,
    pub dropout: f64,
    /// The config it was made with (its loss weights train it).
    pub config: RefinenetConfig,
    bn_d: nn::BatchNorm,
    blocks: [ResBlock; 3],
    out_p: nn::Linear,
    out_t: nn::Linear,
}

/// Ours: the update layers start at zero, so an untrained RefineNet returns its input
/// and training starts from the identity (GrabNet's default initialisation moves an
/// untrained hand by up to a metre, which the few thousand steps a CPU affords here
/// spend undoing).
pub fn zero() -> nn::LinearConfig {
    nn::LinearConfig {
        ws_init: nn::Init::Const(0.0),
        bs_init: Some(nn::Init::Const(0.0)),
        bias: true,
    }
}

/// A refined batch: the rotations `[B, 96]` and translation `[B, 3]` (world), and the
/// hand's vertices `[B, V, 3]` there.
pub struct Output {
    pub rot6d: Tensor,
    pub transl: Tensor,
    pub vertices: Tensor,
}

impl RefineNet {
    /// A freshly initialised network for a hand of `vertices` vertices (weights from
    /// tch's generator: seed it first).
    pub fn new(cfg: &RefinenetConfig, vertices: i64, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        let input = vertices + ROT6D + 3;
        let (h, n) = (cfg.hidden as i64, cfg.neurons as i64);
        Self {
            bn_d: nn::batch_norm1d(&p / "bn_d", vertices, Default::default()),
            blocks: [
                ResBlock::new(&p / "rb1", input, h, n),
                ResBlock::new(&p / "rb2", input + h, h, n),
                ResBlock::new(&p / "rb3", input + h, h, n),
            ],
            out_p: nn::linear(&p / "out_p", h, ROT6D, zero()),
            out_t: nn::linear(&p / "out_t", h, 3, zero()),
            vs,
            vertices,
            iters: cfg.iters,
            dropout: cfg.dropout,
            config: cfg.clone(),
        }
    }

    /// `iters` refinements of hand parameters `pose` (`[B, 51]`) against the rows of
    /// `field`; `train` selects batch statistics and dropout.
    pub fn forward(
        &self,
        layer: &HandLayer,
        field: &GridSdf,
        pose: &Tensor,
        train: bool,
    ) -> Result<Output, RefinerError> {
        let b = pose.size()[0];
        if pose.size() != [b, 51] || field.batch() != b {
            return Err(RefinerError::Input(format!(
                "poses must be [B, 51] with one grid per sample; got {:?} and {} grids",
                pose.size(),
                field.batch()
            )));
        }
        if layer.num_vertices() != self.vertices {
            return Err(RefinerError::Input(format!(
                "this RefineNet was made for a hand of {} vertices, not {}",
                self.vertices,
                layer.num_vertices()
            )));
        }
        let kind = layer.kind();
        let centre = centres(field, kind, layer.device());
        let pose = pose.to_kind(kind);
        let mut r6 = to_rot6d(&pose);
        let mut rel = pose.narrow(1, 0, 3) - &centre;
        let mut vertices = pose_vertices(layer, &r6, &(&rel + &centre))?;
        for _ in 0..self.iters {
            let d = field.lookup(&vertices)?.to_kind(kind);
            let x0 = Tensor::cat(
                &[
                    self.bn_d.forward_t(&d, train),
                    r6.shallow_clone(),
                    rel.shallow_clone(),
                ],
                1,
            );
            let mut x = self.blocks[0]
                .forward(&x0, train)
                .dropout(self.dropout, train);
            for blk in &self.blocks[1..] {
                x = blk
                    .forward(&Tensor::cat(&[&x, &x0], 1), train)
                    .dropout(self.dropout, train);
            }
            // Not `+=`: tch's in-place add would overwrite values autograd still needs.
            #[allow(clippy::assign_op_pattern)]
            {
                r6 = r6 + self.out_p.forward(&x);
                rel = rel + self.out_t.forward(&x);
            }
            vertices = pose_vertices(layer, &r6, &(&rel + &centre))?;
        }
        Ok(Output {
            transl: rel + centre,
            rot6d: r6,
            vertices,
        })
    }
}

/// Each row's grid-box centre `[B, 3]` (the object's bounding-box centre).
pub fn centres(field: &GridSdf, kind: Kind, device: Device) -> Tensor {
    let c: Vec<f64> = field.box_centres().into_iter().flatten().collect();
    Tensor::from_slice(&c)
        .view([-1, 3])
        .to_kind(kind)
        .to_device(device)
}

/// Hand parameters `[B, 51]` → the 16 rotations' first two columns `[B, 96]`.
pub fn to_rot6d(pose: &Tensor) -> Tensor {
    let b = pose.size()[0];
    let aa = pose.narrow(1, 3, 48).reshape([-1, 3]);
    rodrigues(&aa).narrow(-1, 0, 2).reshape([b, ROT6D])
}

/// The hand's vertices `[B, V, 3]` of rotations `[B, 96]` and translation `[B, 3]`:
/// the fingers through the layer (their axis-angles never near a half turn), the
/// global rotation applied about the root joint as the layer applies it.
pub fn pose_vertices(
    layer: &HandLayer,
    rot6d: &Tensor,
    transl: &Tensor,
) -> Result<Tensor, RefinerError> {
    let b = rot6d.size()[0];
    let r = rot6d_to_matrix(&rot6d.reshape([-1, 6])).reshape([b, 16, 3, 3]);
    let theta = matrix_to_axis_angle(&r.narrow(1, 1, 15).reshape([-1, 3, 3])).reshape([b, 45]);
    let zero = Tensor::zeros([b, 3], (rot6d.kind(), rot6d.device()));
    let out = layer.forward(&HandParams {
        transl: &zero,
        global_orient: &zero,
        hand_pose: &theta,
        betas: None,
    })?;
    let j0 = out.joints.narrow(1, 0, 1);
    let g = r.select(1, 0);
    Ok((out.vertices - &j0).matmul(&g.transpose(1, 2)) + j0 + transl.unsqueeze(1))
}

/// Rotations `[B, 96]` and translation `[B, 3]` → hand parameters `[B, 51]` (f64 on the
/// CPU): the global rotation's axis-angle by [`mano::axis_angle`] (exact at any angle),
/// the fingers' by [`matrix_to_axis_angle`].
pub fn to_pose(rot6d: &Tensor, transl: &Tensor) -> Result<Tensor, RefinerError> {
    let b = rot6d.size()[0];
    let r = rot6d_to_matrix(&rot6d.detach().to_kind(Kind::Double).reshape([-1, 6]))
        .reshape([b, 16, 3, 3])
        .to_device(Device::Cpu);
    let theta = matrix_to_axis_angle(&r.narrow(1, 1, 15).reshape([-1, 3, 3])).reshape([b, 45]);
    let g: Vec<f64> = Vec::try_from(r.select(1, 0).contiguous().view([-1]))?;
    let aa: Vec<f64> = g
        .chunks(9)
        .flat_map(|m| {
            mano::axis_angle([[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]])
        })
        .collect();
    let global = Tensor::from_slice(&aa).view([b, 3]);
    Ok(Tensor::cat(
        &[
            transl.detach().to_kind(Kind::Double).to_device(Device::Cpu),
            global,
            theta,
        ],
        1,
    ))
}

/// The mesh's edges (each once, `[E, 2]`) of a hand's faces `[F, 3]`.
pub fn edges(faces: &Tensor) -> Result<Tensor, RefinerError> {
    let f: Vec<i64> = Vec::try_from(faces.to_kind(Kind::Int64).contiguous().view([-1]))?;
    let mut e: Vec<(i64, i64)> = f
        .chunks(3)
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    e.sort_unstable();
    e.dedup();
    let flat: Vec<i64> = e.into_iter().flat_map(|(a, b)| [a, b]).collect();
    Ok(Tensor::from_slice(&flat).view([-1, 2]))
}
