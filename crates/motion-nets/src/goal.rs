//! GOAL's motion network MNet (Taheri et al., CVPR 2022), its hand part, reimplemented
//! on this hand layer, and its roll-out as a planner.
//!
//! **Input** (one sample), all in GOAL's body-centred [`Frame`] (here the table plane
//! under the current hand, turned to the wrist's heading): the last `past` frames' 16
//! rotations in the 6-D form and root-joint positions, the current frame's `vertices`
//! sampled hand vertices, their velocity (one frame's displacement), their offsets to the
//! goal grasp's and exp(−5 ‖offset‖) of each (GOAL's `use_exp`), and the object seen from
//! `basis` points around the hand — fixed points in a ball about the sampled vertices'
//! centroid, turning with the wrist — each point's offset to the nearest surface
//! (−d ∇d/‖∇d‖ of the signed distance; GOAL encodes the hand from basis points around the
//! object, ours the object from points around the hand). BatchNorm'd, then GOAL's four
//! residual blocks (the second also sees the input again) with dropout.
//!
//! **Output**, in the same frame: the next `future` frames' rotations, as rotation
//! offsets applied to the current ones, their root positions as offsets of the current
//! one, the sampled
//! vertices (offsets in centimetres from the current ones) and the vertices' offsets to
//! the goal's (likewise). Ours: the four heads start at zero (the identity rotation's
//! bias), so an untrained network predicts a hand that stays still.
//!
//! **Losses** (GOAL's MNet, its body terms on the hand): L1 of the posed vertices (10)
//! and of the predicted ones (13) against the ground truth's, both again weighted by
//! nearness to the goal (1[d < 0.3 m] + e^(−10 d), 7 and 3.5), L2 of the rotation
//! matrices (10), L1 of the root (5), L1 of the predicted offsets to the goal
//! weighted per frame by 1[d < 0.4 m] + e^(−10 d) (10). GOAL's weight annealing over
//! its first epochs is left out. Training windows are drawn uniformly over each
//! ground-truth approach, frames before its start repeating the start and frames after
//! its end the grasp (the hand holds once there, as the roll-out does).
//!
//! **Roll-out** ([`GoalPlanner`]): from the start repeated `past` times, predict
//! `future` frames, append them, repeat until `T` frames; then, as GOAL's MNetOpt does
//! once the hand is within `reach` of the goal (its nearest vertex), the rest of the
//! motion goes straight to the goal at the network's own speed (each frame covers the
//! mean vertex displacement the network predicted there, at least 1/`future` of the
//! remaining distance, so a stalled hand still arrives within one prediction) and stays
//! there; the last frame is the goal. MNetOpt fits the body to the predicted vertices
//! by 200 Adam steps per prediction; here the straight line is taken in the hand's
//! parameters, which is what those steps fit once the vertices move rigidly with it.

use std::time::Instant;

use hposer::rotation::rot6d_to_matrix;
use mano::HandLayer;
use mano::layer::rodrigues;
use refiners::RefinerError;
use refiners::refinenet::{ResBlock, pose_vertices, to_pose, to_rot6d, zero};
use refiners::train::{Batch, Learner, Schedule, TrainData, hand_vertices};
use sdf::GridSdf;
use tch::nn::{self, Module, ModuleT};
use tch::{Device, Kind, Tensor};
use tpgp_config::GoalConfig;
use tpgp_opt::{Plan, PlanError, TrajectoryPlanner, check_problem};
use util::SplitMix;

/// The 16 rotations of one hand in the 6-D form.
const ROT6D: i64 = 16 * 6;
/// The predicted vertices and offsets are in centimetres (GOAL's 0.01).
const CM: f64 = 0.01;
/// The validation windows start every this many frames of an approach.
const VAL_STRIDE: usize = 5;
/// The seed of the basis points (fixed: part of the network's definition).
const BASIS_SEED: u64 = 0x6f61_6c5f_6270_7321;

/// The network (a VarStore that also holds the BatchNorm statistics).
pub struct Mnet {
    pub vs: nn::VarStore,
    pub config: GoalConfig,
    /// The hand's vertex count it was made for.
    pub vertices: i64,
    /// The sampled vertices' indices `[K]`.
    picked: Tensor,
    /// The basis points `[P, 3]` about the hand's centroid, in the wrist's frame.
    basis: Tensor,
    bn_in: nn::BatchNorm,
    blocks: [ResBlock; 4],
    out_pose: nn::Linear,
    out_transl: nn::Linear,
    out_xyz: nn::Linear,
    out_goal: nn::Linear,
}

/// GOAL's body-centred frame, for a hand: the origin on the table plane under the
/// current sampled vertices' centroid, turned about the vertical so that the wrist's
/// first axis, seen from above, points along +x (the vertical stays vertical, the height
/// stays the height).
pub struct Frame {
    /// `[B, 3, 3]`: world → frame.
    pub rot: Tensor,
    /// `[B, 3]`, world.
    pub origin: Tensor,
}

impl Frame {
    /// The frame of current wrist rotations `global` (`[B, 3, 3]`) at centroids
    /// `centroid` (`[B, 3]`).
    pub fn new(global: &Tensor, centroid: &Tensor) -> Self {
        let f = global.select(2, 0);
        let (fx, fy) = (f.select(1, 0), f.select(1, 1));
        let h = (fx.square() + fy.square()).sqrt();
        // A wrist whose first axis points straight up or down keeps the world's yaw.
        let flat = h.lt(1e-6);
        let c = (&fx / h.clamp_min(1e-6)).where_self(&flat.logical_not(), &h.ones_like());
        let sn = (&fy / h.clamp_min(1e-6)).where_self(&flat.logical_not(), &h.zeros_like());
        let (z, o) = (c.zeros_like(), c.ones_like());
        let rot = Tensor::stack(&[&c, &sn, &z, &(-&sn), &c, &z, &z, &z, &o], 1).view([-1, 3, 3]);
        let keep = Tensor::from_slice(&[1.0f64, 1.0, 0.0])
            .to_kind(centroid.kind())
            .to_device(centroid.device());
        Self {
            rot,
            origin: centroid * keep,
        }
    }

    /// Points `[B, …, 3]` into the frame.
    pub fn point(&self, p: &Tensor) -> Tensor {
        let b = p.size()[0];
        let q = p.reshape([b, -1, 3]) - self.origin.unsqueeze(1);
        q.matmul(&self.rot.transpose(1, 2))
            .view(p.size().as_slice())
    }

    /// Vectors `[B, …, 3]` into the frame.
    pub fn vector(&self, v: &Tensor) -> Tensor {
        let b = v.size()[0];
        v.reshape([b, -1, 3])
            .matmul(&self.rot.transpose(1, 2))
            .view(v.size().as_slice())
    }

    /// Points `[B, …, 3]` of the frame back into the world.
    pub fn point_back(&self, p: &Tensor) -> Tensor {
        let b = p.size()[0];
        (p.reshape([b, -1, 3]).matmul(&self.rot) + self.origin.unsqueeze(1))
            .view(p.size().as_slice())
    }

    /// Rotations `[B, N, 3, 3]` into the frame (`back`: from it).
    pub fn rotation(&self, g: &Tensor, back: bool) -> Tensor {
        let r = if back {
            self.rot.transpose(1, 2)
        } else {
            self.rot.shallow_clone()
        };
        r.unsqueeze(1).matmul(g)
    }

    /// A hand's 16 rotations `[B, N, 16, 3, 3]` into the frame (`back`: from it): the
    /// global one turns, the fingers' are relative to their parents and do not.
    pub fn hand(&self, rots: &Tensor, back: bool) -> Tensor {
        let global = self.rotation(&rots.select(2, 0), back).unsqueeze(2);
        Tensor::cat(&[global, rots.narrow(2, 1, 15)], 2)
    }
}

/// One prediction of `F` frames for a batch of `B`, in the current frame's [`Frame`].
pub struct Output {
    /// `[B, F, 16, 3, 3]`: the rotations (the global one in the frame), composed with
    /// the current ones.
    pub rot: Tensor,
    /// `[B, F, 3]`: the root joint's positions.
    pub root: Tensor,
    /// `[B, F, K, 3]`: the sampled vertices as predicted directly.
    pub xyz: Tensor,
    /// `[B, F, K, 3]`: the sampled vertices' offsets to the goal's, as predicted.
    pub to_goal: Tensor,
    /// `[B, K, 3]`: the current frame's sampled vertices and the goal's.
    pub current: Tensor,
    pub goal: Tensor,
    pub frame: Frame,
    /// `[1, 3]`: the hand's root joint at rest (translation = root − this).
    pub rest_root: Tensor,
}

impl Output {
    /// The predicted frames as world hand parameters `[B, F, 51]` (f64 on the CPU).
    pub fn world_poses(&self) -> Result<Tensor, RefinerError> {
        let s = self.rot.size();
        let (b, f) = (s[0], s[1]);
        let all = self.frame.hand(&self.rot, true);
        let transl = self.frame.point_back(&self.root) - self.rest_root.unsqueeze(1);
        Ok(to_pose(
            &all.narrow(-1, 0, 2).reshape([b * f, ROT6D]),
            &transl.reshape([b * f, 3]),
        )?
        .view([b, f, 51]))
    }
}

/// `n` points uniform in a ball of radius `r` `[n, 3]` (rejection-sampled, seeded).
fn ball_points(n: usize, r: f64, seed: u64) -> Tensor {
    let mut rng = SplitMix(seed);
    let mut pts = Vec::with_capacity(n * 3);
    while pts.len() < n * 3 {
        let p = [0, 1, 2].map(|_| 2.0 * rng.uniform() - 1.0);
        if p.iter().map(|x| x * x).sum::<f64>() <= 1.0 {
            pts.extend(p.map(|x| x * r));
        }
    }
    Tensor::from_slice(&pts).view([n as i64, 3])
}

impl Mnet {
    /// The input's width.
    fn input_width(cfg: &GoalConfig, k: i64) -> i64 {
        cfg.past as i64 * (ROT6D + 3) + 3 * k * 3 + k + cfg.basis as i64 * 3
    }

    /// A freshly initialised network for a hand of `vertices` vertices (weights from
    /// tch's generator: seed it first).
    pub fn new(cfg: &GoalConfig, vertices: i64, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let p = vs.root();
        let k = (cfg.vertices as i64).min(vertices).max(1);
        let picked: Vec<i64> = (0..k).map(|i| i * vertices / k).collect();
        let d = Self::input_width(cfg, k);
        let (h, n, f) = (cfg.hidden as i64, cfg.neurons as i64, cfg.future as i64);
        let out_pose = nn::linear(&p / "out_pose", h, f * ROT6D, zero());
        // The identity rotation's 6-D form, for every joint and frame.
        let eye = to_rot6d(&Tensor::zeros([1, 51], (Kind::Float, Device::Cpu))).repeat([f, 1]);
        tch::no_grad(|| {
            if let Some(bias) = &out_pose.bs {
                let mut bias = bias.shallow_clone();
                bias.copy_(&eye.view([-1]).to_device(device));
            }
        });
        Self {
            bn_in: nn::batch_norm1d(&p / "bn_in", d, Default::default()),
            blocks: [
                ResBlock::new(&p / "rb1", d, h, n),
                ResBlock::new(&p / "rb2", h + d, h / 2, n),
                ResBlock::new(&p / "rb3", h / 2, h / 2, n),
                ResBlock::new(&p / "rb4", h / 2, h, n),
            ],
            out_pose,
            out_transl: nn::linear(&p / "out_transl", h, f * 3, zero()),
            out_xyz: nn::linear(&p / "out_xyz", h, f * k * 3, zero()),
            out_goal: nn::linear(&p / "out_goal", h, f * k * 3, zero()),
            picked: Tensor::from_slice(&picked).to_device(device),
            basis: ball_points(cfg.basis, cfg.basis_radius, BASIS_SEED)
                .to_kind(Kind::Float)
                .to_device(device),
            vs,
            vertices,
            config: cfg.clone(),
        }
    }

    /// The sampled vertices `[B, K, 3]` of hand parameters `[B, 51]`.
    fn sampled(&self, layer: &HandLayer, pose: &Tensor) -> Result<Tensor, RefinerError> {
        Ok(hand_vertices(layer, pose)?.index_select(1, &self.picked))
    }

    /// The next `future` frames after the `past` frames `past` (`[B, P, 51]`, the
    /// current one last) towards `goal` (`[B, 51]`) on `field`'s rows; `train` selects
    /// batch statistics and dropout.
    pub fn forward(
        &self,
        layer: &HandLayer,
        field: &GridSdf,
        past: &Tensor,
        goal: &Tensor,
        train: bool,
    ) -> Result<Output, RefinerError> {
        let s = past.size();
        let (b, p) = (s[0], self.config.past as i64);
        if s != [b, p, 51] || goal.size() != [b, 51] || field.batch() != b {
            return Err(RefinerError::Input(format!(
                "MNet takes [B, {p}, 51] past frames and [B, 51] goals with one grid per sample; got {s:?}, {:?} and {} grids",
                goal.size(),
                field.batch()
            )));
        }
        if layer.num_vertices() != self.vertices {
            return Err(RefinerError::Input(format!(
                "this MNet was made for a hand of {} vertices, not {}",
                self.vertices,
                layer.num_vertices()
            )));
        }
        let (kind, dev) = (layer.kind(), layer.device());
        let past = past.to_kind(kind).to_device(dev);
        let goal = goal.to_kind(kind).to_device(dev);
        let rest_root = self.rest_root(layer)?;
        let cur = past.select(1, p - 1);
        let (x, vc, vg, frame, now, root_now) = tch::no_grad(|| -> Result<_, RefinerError> {
            let rots = rodrigues(&past.narrow(2, 3, 48).reshape([-1, 3])).view([b, p, 16, 3, 3]);
            let prev = past.select(1, p - 2);
            let v = self.sampled(layer, &Tensor::cat(&[&cur, &prev, &goal], 0))?;
            let (vc, vp, vg) = (v.narrow(0, 0, b), v.narrow(0, b, b), v.narrow(0, 2 * b, b));
            let centroid = vc.mean_dim(&[1i64][..], false, kind);
            let g_now = rots.select(1, p - 1).select(1, 0);
            let frame = Frame::new(&g_now, &centroid);
            let rots = frame.hand(&rots, false);
            let roots = frame.point(&(past.narrow(2, 0, 3) + rest_root.unsqueeze(0)));
            let to_goal = frame.vector(&(&vc - &vg));
            let near = (to_goal.norm_scalaropt_dim(2, [-1], false) * -5.0).exp();
            let pts = self
                .basis
                .to_kind(kind)
                .unsqueeze(0)
                .matmul(&g_now.transpose(1, 2))
                + centroid.unsqueeze(1);
            let x = Tensor::cat(
                &[
                    rots.narrow(-1, 0, 2).reshape([b, p * ROT6D]),
                    roots.reshape([b, p * 3]),
                    frame.point(&vc).reshape([b, -1]),
                    frame.vector(&(&vc - vp)).reshape([b, -1]),
                    to_goal.reshape([b, -1]),
                    near,
                    frame
                        .vector(&nearest_offsets(field, &pts)?)
                        .reshape([b, -1]),
                ],
                1,
            );
            let (vc, vg) = (frame.point(&vc), frame.point(&vg));
            Ok((
                x,
                vc,
                vg,
                frame,
                rots.select(1, p - 1),
                roots.select(1, p - 1),
            ))
        })?;
        let dr = self.config.dropout;
        let x0 = self.bn_in.forward_t(&x, train);
        let mut h = self.blocks[0].forward(&x0, train).dropout(dr, train);
        h = self.blocks[1]
            .forward(&Tensor::cat(&[&x0, &h], 1), train)
            .dropout(dr, train);
        h = self.blocks[2].forward(&h, train).dropout(dr, train);
        h = self.blocks[3].forward(&h, train);
        let (f, k) = (self.config.future as i64, self.picked.size()[0]);
        let off =
            rot6d_to_matrix(&self.out_pose.forward(&h).reshape([-1, 6])).reshape([b, f, 16, 3, 3]);
        let rot = off.matmul(&now.unsqueeze(1));
        let root = root_now.unsqueeze(1) + self.out_transl.forward(&h).view([b, f, 3]);
        let xyz = vc.unsqueeze(1) + self.out_xyz.forward(&h).view([b, f, k, 3]) * CM;
        let to_goal = (&vc - &vg).unsqueeze(1) + self.out_goal.forward(&h).view([b, f, k, 3]) * CM;
        Ok(Output {
            rot,
            root,
            xyz,
            to_goal,
            current: vc,
            goal: vg,
            frame,
            rest_root,
        })
    }

    /// The hand's root joint at rest `[1, 3]`.
    fn rest_root(&self, layer: &HandLayer) -> Result<Tensor, RefinerError> {
        let zero = Tensor::zeros([1, 51], (layer.kind(), layer.device()));
        Ok(tch::no_grad(|| layer.forward_pose(&zero))?
            .joints
            .select(1, 0))
    }

    /// The sampled vertices `[B, F, K, 3]` of a prediction's hand parameters, in its
    /// frame.
    fn posed(&self, layer: &HandLayer, out: &Output) -> Result<Tensor, RefinerError> {
        let s = out.rot.size();
        let (b, f) = (s[0], s[1]);
        let transl = &out.root - out.rest_root.unsqueeze(0);
        let v = pose_vertices(
            layer,
            &out.rot.narrow(-1, 0, 2).reshape([b * f, ROT6D]),
            &transl.reshape([b * f, 3]),
        )?
        .index_select(1, &self.picked);
        Ok(v.view([b, f, -1, 3]))
    }

    /// The trajectory from `start` to `goal` (`[B, 51]`), `frames + 1` poses `[B, T + 1,
    /// 51]` in the layer's kind: the roll-out, then straight to the goal within `reach`
    /// ([`Mnet::end_at_goal`]).
    pub fn roll_out(
        &self,
        layer: &HandLayer,
        field: &GridSdf,
        start: &Tensor,
        goal: &Tensor,
        frames: usize,
    ) -> Result<Tensor, RefinerError> {
        let rolled = self.predict_frames(layer, field, start, goal, frames)?;
        let goal = goal.to_kind(rolled.kind()).to_device(rolled.device());
        tch::no_grad(|| self.end_at_goal(layer, &rolled, &goal))
    }

    /// The network's own roll-out from `start` towards `goal`: `frames + 1` poses, the
    /// start first, each prediction's `future` frames appended in turn.
    pub fn predict_frames(
        &self,
        layer: &HandLayer,
        field: &GridSdf,
        start: &Tensor,
        goal: &Tensor,
        frames: usize,
    ) -> Result<Tensor, RefinerError> {
        let _g = tch::no_grad_guard();
        let (kind, dev) = (layer.kind(), layer.device());
        let start = start.to_kind(kind).to_device(dev);
        let goal = goal.to_kind(kind).to_device(dev);
        let (p, f) = (self.config.past as i64, self.config.future);
        let mut seq = vec![start.shallow_clone()];
        let mut hist = start.unsqueeze(1).repeat([1, p, 1]);
        while seq.len() < frames + 1 {
            let out = self.forward(layer, field, &hist, &goal, false)?;
            let next = out.world_poses()?.to_kind(kind).to_device(dev);
            let take = f.min(frames + 1 - seq.len());
            seq.extend((0..take as i64).map(|j| next.select(1, j)));
            let all = Tensor::cat(&[&hist, &next], 1);
            hist = all.narrow(1, all.size()[1] - p, p);
        }
        Ok(Tensor::stack(&seq, 1))
    }

    /// GOAL's end of a reach on rolled-out frames `[B, T + 1, 51]`: from the first frame
    /// within `reach` of the goal (else the one before the last), straight to the goal
    /// at the network's own vertex speed (at least 1/`future` of the remaining mean
    /// distance a frame), then held; the last frame is the goal.
    pub fn end_at_goal(
        &self,
        layer: &HandLayer,
        rolled: &Tensor,
        goal: &Tensor,
    ) -> Result<Tensor, RefinerError> {
        let s = rolled.size();
        let (b, t1) = (s[0], s[1]);
        let v = self
            .sampled(layer, &rolled.reshape([b * t1, 51]))?
            .view([b, t1, -1, 3]);
        let vg = self.sampled(layer, goal)?.unsqueeze(1);
        let dist = (&v - &vg).norm_scalaropt_dim(2, [-1], false);
        let to_f64 = |x: Tensor| -> Result<Vec<f64>, RefinerError> {
            Ok(Vec::<f64>::try_from(
                x.to_kind(Kind::Double).to_device(Device::Cpu).reshape([-1]),
            )?)
        };
        let nearest = to_f64(dist.amin(&[-1i64][..], false))?;
        let mean = to_f64(dist.mean_dim(&[-1i64][..], false, Kind::Double))?;
        let step =
            (v.narrow(1, 1, t1 - 1) - v.narrow(1, 0, t1 - 1)).norm_scalaropt_dim(2, [-1], false);
        let speed = to_f64(step.mean_dim(&[-1i64][..], false, Kind::Double))?;
        let t1u = t1 as usize;
        let mut weights = vec![0.0f64; b as usize * t1u];
        let mut from = vec![0i64; b as usize];
        for r in 0..b as usize {
            let row = |f: usize| r * t1u + f;
            let k = (0..t1u - 1)
                .find(|&f| nearest[row(f)] < self.config.reach)
                .unwrap_or(t1u - 2);
            from[r] = k as i64;
            let left = mean[row(k)].max(1e-9);
            let floor = left / self.config.future as f64;
            let mut covered = 0.0;
            for fr in k + 1..t1u {
                covered += speed[r * (t1u - 1) + fr - 1].max(floor);
                weights[row(fr)] = if fr + 1 == t1u {
                    1.0
                } else {
                    (covered / left).min(1.0)
                };
            }
        }
        let (kind, dev) = (rolled.kind(), rolled.device());
        let w = Tensor::from_slice(&weights)
            .view([b, t1, 1])
            .to_kind(kind)
            .to_device(dev);
        let idx = Tensor::from_slice(&from).to_device(dev);
        let anchor = rolled
            .gather(1, &idx.view([b, 1, 1]).expand([b, 1, 51], false), false)
            .squeeze_dim(1);
        let line = anchor.unsqueeze(1) + (goal - &anchor).unsqueeze(1) * &w;
        let frame = Tensor::arange(t1, (Kind::Int64, dev)).view([1, t1, 1]);
        let after = frame.gt_tensor(&idx.view([b, 1, 1]));
        Ok(line.where_self(&after, rolled))
    }

    /// The training windows of approaches `items` of `split`, each starting at frame
    /// `starts[i]`: the past frames `[n, P, 51]`, the future ones `[n, F, 51]` and the
    /// goals `[n, 51]` (each approach's last pose).
    fn windows(
        &self,
        batch: &Batch<'_>,
        starts: &[usize],
    ) -> Result<(Tensor, Tensor, Tensor), RefinerError> {
        let (p, f) = (self.config.past, self.config.future);
        let (mut past, mut fut, mut goal) = (Vec::new(), Vec::new(), Vec::new());
        for (&i, &c) in batch.items.iter().zip(starts) {
            let a = batch
                .split
                .approach
                .get(i)
                .filter(|a| a.len() >= 2)
                .ok_or_else(|| {
                    RefinerError::Input(format!("grasp {i} has no approach of at least 2 poses"))
                })?;
            let last = a.len() - 1;
            for j in 0..p {
                past.extend_from_slice(&a[(c + j + 1).saturating_sub(p).min(last)]);
            }
            for j in 1..=f {
                fut.extend_from_slice(&a[(c + j).min(last)]);
            }
            goal.extend_from_slice(&a[last]);
        }
        let n = starts.len() as i64;
        let kind = batch.layer.kind();
        let t = |v: Vec<f64>, shape: &[i64]| Tensor::from_slice(&v).view(shape).to_kind(kind);
        Ok((
            t(past, &[n, p as i64, 51]),
            t(fut, &[n, f as i64, 51]),
            t(goal, &[n, 51]),
        ))
    }

    /// The ground truth of a prediction `out` whose windows continue with `future`
    /// (`[n, F, 51]`), in its frame: the sampled vertices `[n, F, K, 3]`, the 16
    /// rotations `[n, F, 16, 3, 3]` and the root joint `[n, F, 3]`.
    fn truth(
        &self,
        layer: &HandLayer,
        out: &Output,
        future: &Tensor,
    ) -> Result<(Tensor, Tensor, Tensor), RefinerError> {
        let s = future.size();
        let (n, f) = (s[0], s[1]);
        let future = future.to_kind(out.xyz.kind()).to_device(out.xyz.device());
        tch::no_grad(|| {
            let v = self.sampled(layer, &future.reshape([n * f, 51]))?;
            let r = rodrigues(&future.narrow(2, 3, 48).reshape([-1, 3])).view([n, f, 16, 3, 3]);
            let r = out.frame.hand(&r, false);
            let root = out
                .frame
                .point(&(future.narrow(2, 0, 3) + out.rest_root.unsqueeze(0)));
            Ok((out.frame.point(&v.view([n, f, -1, 3])), r, root))
        })
    }

    /// GOAL's losses of a prediction `out` of windows that continue with `future`
    /// (`[n, F, 51]`).
    fn losses(
        &self,
        layer: &HandLayer,
        out: &Output,
        future: &Tensor,
    ) -> Result<Tensor, RefinerError> {
        let c = &self.config;
        let (v_gt, r_gt, root_gt) = self.truth(layer, out, future)?;
        let s = v_gt.size();
        let (n, f) = (s[0], s[1]);
        let kind = out.xyz.kind();
        let posed = self.posed(layer, out)?;
        let l1 = |a: &Tensor, b: &Tensor| (a - b).abs().mean(kind);
        let near_now = (&out.current - &out.goal)
            .norm_scalaropt_dim(2, [-1], false)
            .amin(&[-1i64][..], false);
        let w = (near_now.lt(0.3).to_kind(kind) + (&near_now * -10.0).exp()).view([n, 1, 1, 1]);
        let d_gt = &v_gt - out.goal.unsqueeze(1);
        let near_f = d_gt
            .norm_scalaropt_dim(2, [-1], false)
            .amin(&[-1i64][..], false);
        let wf = (near_f.lt(0.4).to_kind(kind) + (&near_f * -10.0).exp()).view([n, f, 1, 1]);
        Ok(l1(&posed, &v_gt) * c.vertex_weight
            + l1(&out.xyz, &v_gt) * c.xyz_weight
            + (l1(&(&posed * &w), &(&v_gt * &w)) * 0.5 + l1(&(&out.xyz * &w), &(&v_gt * &w)))
                * c.near_weight
            + (&out.rot - r_gt).square().mean(kind) * c.pose_weight
            + l1(&out.root, &root_gt) * c.transl_weight
            + l1(&(&out.to_goal * &wf), &(d_gt * &wf)) * c.goal_weight)
    }
}

/// Each point's offset to the nearest surface point of `field` (`[B, N, 3]` points, one
/// row each): −d ∇d/‖∇d‖ of the signed distance d (GOAL's basis-point "deltas").
pub fn nearest_offsets(field: &GridSdf, pts: &Tensor) -> Result<Tensor, RefinerError> {
    let d = field.lookup(pts)?.to_kind(pts.kind()).unsqueeze(-1);
    let n = refiners::contactopt::surface_normals(field, pts)?;
    Ok(-(d * n))
}

/// Mean distance (metres) of `a` to `b` (`[n, F, K, 3]`) per window `[n]`.
fn vertex_error(a: &Tensor, b: &Tensor) -> Tensor {
    (a - b)
        .norm_scalaropt_dim(2, [-1], false)
        .mean_dim(&[1i64, 2][..], false, Kind::Double)
}

impl Learner for Mnet {
    type Config = GoalConfig;
    type Aux = ();
    const NAME: &'static str = "GOAL's MNet";
    const FORMAT: &'static str = "tpgp-goal-mnet";
    const WEIGHTS: &'static str = "mnet.safetensors";
    const SIDECAR: &'static str = "mnet.json";
    const VAL_METRIC: &'static str = "mean error of the sampled vertices over the next `future` frames, windows every 5 frames of the validation approaches, mm (input: the straight line to the grasp, arriving when the ground truth does)";
    const USES_APPROACHES: bool = true;

    fn schedule(c: &GoalConfig) -> Schedule {
        refiners::schedule_of!(c)
    }
    fn check_config(c: &GoalConfig) -> Result<(), (String, String)> {
        refiners::train::check_section(|full| full.goal = c.clone())
    }

    /// `reach` is the roll-out's, not the network's.
    fn same_training(a: &GoalConfig, b: &GoalConfig) -> bool {
        GoalConfig {
            reach: 0.0,
            ..a.clone()
        } == GoalConfig {
            reach: 0.0,
            ..b.clone()
        }
    }

    fn create(cfg: &GoalConfig, layer: &HandLayer) -> Self {
        Mnet::new(cfg, layer.num_vertices(), layer.device())
    }

    fn var_store(&self) -> &nn::VarStore {
        &self.vs
    }

    fn var_store_mut(&mut self) -> &mut nn::VarStore {
        &mut self.vs
    }

    fn aux(&self, _: &HandLayer, _: &TrainData<'_>) -> Result<(), RefinerError> {
        Ok(())
    }

    /// A window drawn uniformly over each approach (from tch's generator, which the
    /// training seeds per epoch).
    fn loss(&self, _: &(), b: &Batch<'_>) -> Result<Tensor, RefinerError> {
        let u: Vec<f64> = Vec::try_from(Tensor::rand(
            [b.items.len() as i64],
            (Kind::Double, Device::Cpu),
        ))?;
        let starts: Vec<usize> = b
            .items
            .iter()
            .zip(&u)
            .map(|(&i, &u)| {
                let last = b.split.approach.get(i).map_or(1, |a| a.len().max(2) - 1);
                ((u * last as f64) as usize).min(last - 1)
            })
            .collect();
        let (past, fut, goal) = self.windows(b, &starts)?;
        let out = self.forward(b.layer, b.field, &past, &goal, true)?;
        self.losses(b.layer, &out, &fut)
    }

    fn val_error(&self, _: &(), b: &Batch<'_>) -> Result<(f64, f64), RefinerError> {
        let (mut net, mut line) = (0.0, 0.0);
        for (k, (&i, &row)) in b.items.iter().zip(b.rows).enumerate() {
            let a = b.split.approach.get(i).map_or(&[][..], |a| &a[..]);
            let last = a.len().saturating_sub(1);
            let starts: Vec<usize> = (0..last).step_by(VAL_STRIDE).collect();
            if starts.is_empty() {
                continue;
            }
            let (items, rows) = (vec![i; starts.len()], vec![row; starts.len()]);
            let field = b.field.repeat_row(k as i64, starts.len() as i64)?;
            let one = Batch {
                items: &items,
                rows: &rows,
                field: &field,
                ..*b
            };
            let (past, fut, goal) = self.windows(&one, &starts)?;
            let out = self.forward(b.layer, one.field, &past, &goal, false)?;
            let s = fut.size();
            let (n, f) = (s[0], s[1]);
            // Both errors in the prediction's frame (a rigid motion: the same distances).
            let v_gt = self.truth(b.layer, &out, &fut)?.0;
            let e_net = vertex_error(&self.posed(b.layer, &out)?, &v_gt);
            // The straight line from the current frame, arriving with the ground truth.
            let cur = past.select(1, past.size()[1] - 1);
            let w: Vec<f64> = starts
                .iter()
                .flat_map(|&c| {
                    (1..=f as usize).map(move |j| (j as f64 / (last - c) as f64).min(1.0))
                })
                .collect();
            let w = Tensor::from_slice(&w).view([n, f, 1]).to_kind(cur.kind());
            let lin = cur.unsqueeze(1) + (&goal - &cur).unsqueeze(1) * w;
            let v_lin = out.frame.point(
                &self
                    .sampled(b.layer, &lin.reshape([n * f, 51]))?
                    .view([n, f, -1, 3]),
            );
            let e_lin = vertex_error(&v_lin, &v_gt);
            net += f64::try_from(e_net.mean(Kind::Double))? * 1000.0;
            line += f64::try_from(e_lin.mean(Kind::Double))? * 1000.0;
        }
        Ok((net, line))
    }
}

/// A trained MNet as a planner: its roll-out from each start to the target, `frames`
/// frames (`planner.frames`). A row whose roll-out is not finite fails, with the
/// straight line in its place.
pub struct GoalPlanner<'a> {
    pub net: &'a Mnet,
    pub layer: &'a HandLayer,
    pub frames: usize,
}

impl TrajectoryPlanner for GoalPlanner<'_> {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        let b = check_problem(field, start, target)? as usize;
        let clock = Instant::now();
        let rolled = self
            .net
            .roll_out(self.layer, field, start, target, self.frames)?
            .to_kind(start.kind())
            .to_device(start.device());
        let bad: Vec<i64> = Vec::try_from(rolled.isfinite().logical_not().sum_dim_intlist(
            &[1i64, 2][..],
            false,
            Kind::Int64,
        ))
        .map_err(RefinerError::from)?;
        let finite: Vec<bool> = bad.iter().map(|&n| n == 0).collect();
        let (frames, status) = crate::keep_finite(
            &rolled,
            &finite,
            start,
            target,
            self.frames,
            "GOAL's roll-out",
        );
        Ok(Plan {
            frames,
            target: target.shallow_clone(),
            history: vec![Vec::new(); b],
            status,
            seconds: clock.elapsed().as_secs_f64(),
        })
    }
}
