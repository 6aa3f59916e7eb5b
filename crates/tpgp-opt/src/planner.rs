//! The TPGP planner: Adam over the timing parameters (a, l) of every pose dimension, with
//! joint target optimisation (JTO) alternating in the first N iterations (Sec. III-B/C).
//!
//! Two parameterisations of a frame, chosen by [`Planner::prior`]: with HPoser the
//! planner interpolates (θt, θg, Z) with Z = E(θp) the encoder mean and decodes every
//! frame's Z into θp (Eq. 5); without it ("w/o HPoser") it interpolates the 51 hand
//! parameters (θt, θg, θp) directly. JTO refines the target in the same
//! parameterisation. Inputs and outputs are always 51 hand parameters.

use std::time::Instant;

use tch::{Device, Kind, Tensor};

use crate::{Tracker, costs, mapping};
use mano::fused::{Deferred, FieldValues};
use mano::{DiffHand, Finger, HandModel};
use sdf::GridSdf;
use tensors::Adam;
use tpgp_config::{
    AttractionSet, FingerTiming, JtoConfig, PlannerConfig, RotationCentre, StaySpace, TimeBase,
};

/// Hand parameters per pose: translation, global orient, θp.
pub const DIM: i64 = 51;

/// C_obj's object points lie within this of the input target hand (metres): JTO moves a
/// target by a centimetre or two.
pub const OBJECT_REGION: f64 = 0.025;

/// About one C_obj point per cube of this side (metres): a finger (≈ 16 mm across)
/// crossing a wall holds a dozen.
pub const OBJECT_SPACING: f64 = 0.003;

/// Errors of the planner.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Hand(#[from] mano::ManoError),
    #[error(transparent)]
    Sdf(#[from] sdf::SdfError),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
}

/// Why a sample stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// The cost decreased by less than the early-stop threshold.
    Converged,
    /// The iteration budget ran out.
    MaxIterations,
    /// The cost or its gradient became NaN / infinite; the sample was frozen.
    Failed(String),
}

/// The result for a batch.
#[derive(Debug)]
pub struct Plan {
    /// `[B, T + 1, 51]`: the trajectory, ending at the refined target.
    pub frames: Tensor,
    /// `[B, 51]`: the target after JTO (without JTO: the input target, or with HPoser
    /// its reconstruction D(E(θp)) unless `planner.exact_ends`).
    pub target: Tensor,
    /// C_traj per iteration, per sample.
    pub history: Vec<Vec<f64>>,
    pub status: Vec<Status>,
    pub seconds: f64,
}

/// What is added to θp along a trajectory besides the planned frames: HPoser's
/// round-trip error at a problem's two ends, θp − D(E(θp)) of the start and of the input
/// target (`[B, 45]` each; zero without HPoser or without `planner.exact_ends`), and the
/// pre-shaping opening ([`Preshape`]). With `planner.exact_ends` the ends' error is added
/// back weighted 1 − x and x (linear in time, so it adds no third difference), so that
/// the trajectory starts exactly at the start and, without JTO, ends exactly at the
/// input target instead of its reconstruction (ours, not Eq. 5).
pub struct Ends {
    pub start: Tensor,
    pub target: Tensor,
    /// The opening of the target's fingers (`[B, 45]`), weighted by [`preshape_weight`]
    /// with its knots (`planner.preshape_knots`).
    pub open: Option<(Tensor, [f64; 2])>,
}

impl Ends {
    /// The residual at normalised times `x` (`[F]`): `[B, F, 45]`.
    pub fn along(&self, x: &Tensor) -> Tensor {
        let w = x.to_kind(self.start.kind()).view([1, -1, 1]);
        let ends = self.start.unsqueeze(1) * (1.0 - &w) + self.target.unsqueeze(1) * w;
        match &self.open {
            Some((o, knots)) => ends + o.unsqueeze(1) * preshape_weight(x, *knots).view([1, -1, 1]),
            None => ends,
        }
    }

    /// These ends with the target's residual replaced by `target` (`[B, 45]`).
    pub fn with_target(&self, target: Tensor) -> Ends {
        Ends {
            start: self.start.shallow_clone(),
            target,
            open: self.open.as_ref().map(|(o, k)| (o.shallow_clone(), *k)),
        }
    }

    fn rows(&self, idx: &Tensor) -> Ends {
        Ends {
            start: self.start.index_select(0, idx),
            target: self.target.index_select(0, idx),
            open: self
                .open
                .as_ref()
                .map(|(o, k)| (o.index_select(0, idx), *k)),
        }
    }
}

/// C_grasp's optional per-problem terms in [`Planner::joint_costs`], rows as its
/// problems'; the default has none (the paper's C_grasp).
#[derive(Debug, Default, Clone, Copy)]
pub struct GraspTerms<'t> {
    /// C_obj's object points `[B, K, 3]` ([`Planner::object_points`]).
    pub points: Option<&'t Tensor>,
    /// C_att's vertex mask `[B, K]` ([`Planner::attraction_mask`]).
    pub att_mask: Option<&'t Tensor>,
    /// The target frame's residual `[B, 45]` in place of the ends' (JTO's variable with
    /// `jto.refine_residual`; the frames before it follow `ends`, held constant); the
    /// stay term then measures the pair (refined, live).
    pub live: Option<&'t Tensor>,
}

/// The pre-shaping of [`PlannerConfig::preshape_open_deg`] (ours, not in the paper):
/// every finger joint of the target turned back about its rest flexion axis, the
/// difference added to θp along the way in with [`preshape_weight`] — by default 0 until
/// half-way, fully open at 80 %, closed onto the target at the end, as the benchmark's
/// ground-truth reach pre-shapes.
#[derive(Debug, Clone)]
pub struct Preshape {
    axes: [[f64; 3]; 15],
    angle: f64,
    knots: [f64; 2],
    /// Each finger's vertex ids (thumb first), for `planner.back_off`.
    fingers: Vec<Vec<i64>>,
}

impl Preshape {
    /// `None` where `config.preshape_open_deg` is 0.
    pub fn new(model: &HandModel, config: &PlannerConfig) -> Option<Self> {
        (config.preshape_open_deg > 0.0).then(|| Self {
            axes: model.rest_frames().map(|f| f.flexion_axis),
            angle: config.preshape_open_deg.to_radians(),
            knots: config.preshape_knots,
            fingers: Finger::ALL
                .iter()
                .map(|f| {
                    model
                        .finger_vertices(&[*f])
                        .into_iter()
                        .map(i64::from)
                        .collect()
                })
                .collect(),
        })
    }

    /// θp (`[45]` values) with finger `f`'s three joints (thumb first) opened by
    /// `angle` about their rest flexion axes.
    fn open_finger(&self, theta: &[f64], f: usize, angle: f64) -> [f64; 45] {
        let joints = Finger::ALL[f].joints();
        let axes: [[f64; 3]; 15] = std::array::from_fn(|j| {
            if joints.contains(&(j + 1)) {
                self.axes[j]
            } else {
                [0.0; 3]
            }
        });
        mano::open_fingers(theta, &axes, angle)
    }

    /// θp of `poses` (`[B, 51]`) opened, minus θp: `[B, 45]`.
    pub fn delta(&self, poses: &Tensor) -> Result<Tensor, PlanError> {
        let v: Vec<f64> = Vec::try_from(poses.to_kind(Kind::Double).flatten(0, -1))?;
        let out: Vec<f64> = v
            .chunks(DIM as usize)
            .flat_map(|t| {
                let theta = &t[6..];
                let open = mano::open_fingers(theta, &self.axes, self.angle);
                (0..45).map(move |k| open[k] - theta[k])
            })
            .collect();
        Ok(Tensor::from_slice(&out)
            .view([-1, 45])
            .to_kind(poses.kind())
            .to_device(poses.device()))
    }
}

/// The least-squares fit of a path sampled at `frames + 1` even times x ∈ [0, 1] by a
/// polynomial of `degree` in x with the path's own ends: `[T + 1, T + 1]` (f64, CPU), to
/// multiply the path `[…, T + 1, D]` by. The fit is the ends' linear interpolant plus the
/// projection of the rest onto x(1 − x)·x^k, k < degree − 1 (zero at both ends).
pub fn finger_path_fit(frames: usize, degree: usize) -> Tensor {
    let n = frames + 1;
    let m = degree.saturating_sub(1).max(1);
    let x: Vec<f64> = (0..n).map(|i| i as f64 / frames.max(1) as f64).collect();
    let mut ends = vec![0.0; n * n];
    for (i, &xi) in x.iter().enumerate() {
        ends[i * n] += 1.0 - xi;
        ends[i * n + n - 1] += xi;
    }
    let basis: Vec<f64> = x
        .iter()
        .flat_map(|&xi| (0..m).map(move |k| xi * (1.0 - xi) * xi.powi(k as i32)))
        .collect();
    let opts = (Kind::Double, tch::Device::Cpu);
    let a = Tensor::from_slice(&ends).view([n as i64, n as i64]);
    let phi = Tensor::from_slice(&basis).view([n as i64, m as i64]);
    let hat = phi
        .matmul(&phi.tr().matmul(&phi).inverse())
        .matmul(&phi.tr());
    &a + hat.matmul(&(Tensor::eye(n as i64, opts) - &a))
}

/// `p` (`[..., dim]`, translation then axis-angle first) with `sign`·R(θg)·`o` added
/// to its translation: +1 takes θt to the palm centre's position (less j₀), −1 back.
fn shift_by_rotation(p: &Tensor, o: &Tensor, sign: f64) -> Tensor {
    let size = p.size();
    let r = mano::layer::rodrigues(&p.narrow(-1, 3, 3).reshape([-1, 3]));
    let ro = r
        .matmul(&o.to_kind(p.kind()).view([1, 3, 1]))
        .reshape([&size[..size.len() - 1], &[3]].concat());
    Tensor::cat(
        &[
            p.narrow(-1, 0, 3) + ro * sign,
            p.narrow(-1, 3, size[size.len() - 1] - 3),
        ],
        -1,
    )
}

/// The pre-shaping's weight at normalised times `x` (`[F]`) for `knots` `[r, p]`
/// (`planner.preshape_knots`, `0 ≤ r < p < 1`): 0 until r, minimum-jerk up to 1 at p and
/// back to 0 at 1 (zero velocity and acceleration at each knot).
pub fn preshape_weight(x: &Tensor, knots: [f64; 2]) -> Tensor {
    let [r, p] = knots;
    let up = min_jerk(&((x - r) / (p - r)).clamp(0.0, 1.0));
    let down = min_jerk(&((x - p) / (1.0 - p)).clamp(0.0, 1.0));
    up - down
}

/// The minimum-jerk progress 10t³ − 15t⁴ + 6t⁵ at `t` in [0, 1]: zero velocity and
/// acceleration at both ends.
pub(crate) fn min_jerk(t: &Tensor) -> Tensor {
    t * t * t * (t.square() * 6.0 - t * 15.0 + 10.0)
}

/// Plans `B` problems as one tensor program. `start`, `target`: `[B, 51]`; `field`
/// holds one grid per sample; `attraction`: vertex ids for C_att (the thumb, index and
/// middle finger: [`attraction_vertices`] picks them by `jto.attraction`).
pub struct Planner<'a> {
    /// The hand: a MANO-topology [`mano::HandLayer`] or any other [`DiffHand`] (a URDF
    /// robot hand plans "w/o HPoser", without pre-shaping).
    pub layer: &'a dyn DiffHand,
    pub config: &'a PlannerConfig,
    pub jto: &'a JtoConfig,
    pub attraction: Tensor,
    /// HPoser: plan in its latent space; `None`: plan on θp ("w/o HPoser").
    pub prior: Option<&'a hposer::Hposer>,
    /// The fingers' pre-shaping ([`Preshape::new`]); `None`: the paper's trajectory.
    pub preshape: Option<Preshape>,
}

impl Planner<'_> {
    /// Refuses a planner with HPoser for a method that plans on θp (CHOMP, CEM).
    pub fn require_theta(&self, method: &str) -> Result<(), PlanError> {
        match self.prior {
            Some(_) => Err(PlanError::Input(format!(
                "{method} plans on θp: give it a planner without HPoser"
            ))),
            None => Ok(()),
        }
    }

    /// The hand's own values of a pose (after the wrist's 6): MANO's 45 θp, a robot's
    /// joint angles.
    pub fn theta_dim(&self) -> i64 {
        self.layer.pose_dim() - 6
    }

    /// Values per frame in the planning space: 6 + dz with HPoser, 51 without.
    pub fn dim(&self) -> i64 {
        6 + self.prior.map_or(self.theta_dim(), |p| p.dim_z)
    }

    /// Hand parameters `[..., 51]` → planning space `[..., dim]` (Z = encoder mean).
    pub fn encode(&self, poses: &Tensor) -> Tensor {
        match self.prior {
            None => poses.shallow_clone(),
            Some(p) => {
                let lead: Vec<i64> = poses.size()[..poses.dim() - 1].to_vec();
                let n = self.theta_dim();
                let theta = poses.narrow(-1, 6, n).reshape([-1, n]).to_kind(p.kind());
                let (mu, _) = p.encode(&theta, false);
                let z = mu
                    .to_kind(poses.kind())
                    .reshape([lead.as_slice(), &[p.dim_z]].concat());
                Tensor::cat(&[poses.narrow(-1, 0, 6), z], -1)
            }
        }
    }

    /// Planning space `[..., dim]` → hand parameters `[..., 51]` (θp = D(Z)),
    /// differentiable.
    pub fn decode(&self, f: &Tensor) -> Tensor {
        match self.prior {
            None => f.shallow_clone(),
            Some(p) => {
                let lead: Vec<i64> = f.size()[..f.dim() - 1].to_vec();
                let z = f
                    .narrow(-1, 6, p.dim_z)
                    .reshape([-1, p.dim_z])
                    .to_kind(p.kind());
                let theta = p
                    .decode(&z, false)
                    .to_kind(f.kind())
                    .reshape([lead.as_slice(), &[self.theta_dim()]].concat());
                Tensor::cat(&[f.narrow(-1, 0, 6), theta], -1)
            }
        }
    }

    /// [`Ends`] of the problems `start`, `target` (`[B, 51]` hand parameters) when they
    /// are to be kept exactly (`planner.exact_ends`, with HPoser); else `None`.
    pub fn ends(&self, start: &Tensor, target: &Tensor) -> Result<Option<Ends>, PlanError> {
        let exact = self.prior.is_some() && self.config.exact_ends;
        if !exact && self.preshape.is_none() {
            return Ok(None);
        }
        let kind = self.layer.kind();
        let open = match &self.preshape {
            Some(p) => Some((p.delta(target)?.to_kind(kind), p.knots)),
            None => None,
        };
        Ok(Some(tch::no_grad(|| {
            let n = self.theta_dim();
            let miss = |p: &Tensor| {
                let p = p.to_kind(kind);
                let theta = p.narrow(-1, 6, n);
                if exact {
                    (&theta - self.decode(&self.encode(&p)).narrow(-1, 6, n)).detach()
                } else {
                    theta.zeros_like()
                }
            };
            Ends {
                start: miss(start),
                target: miss(target),
                open,
            }
        })))
    }

    /// Planning-space frames `[B, F, dim]` → hand parameters `[B, F, 51]`: [`Self::decode`],
    /// plus `residual` (`[B, F, 45]`, [`Ends::along`]) on θp where given. A hand with
    /// bounded values (a robot's joint limits) planning through a prior is clamped into
    /// them: the decoder's poses lie within them, a residual added to them need not.
    pub fn hand_params(&self, f: &Tensor, residual: Option<&Tensor>) -> Tensor {
        let p = self.time_fingers(f, self.fit_fingers(self.decode(f)));
        let n = self.theta_dim();
        let p = match residual {
            None => p,
            Some(r) => Tensor::cat(&[p.narrow(-1, 0, 6), p.narrow(-1, 6, n) + r], -1),
        };
        match (self.prior, self.layer.pose_limits()) {
            (Some(_), Some((lo, hi))) => {
                let (lo, hi) = (lo.to_kind(p.kind()), hi.to_kind(p.kind()));
                let lo = lo.to_device(p.device());
                let hi = hi.to_device(p.device());
                p.clamp_tensor(Some(&lo), Some(&hi))
            }
            _ => p,
        }
    }

    /// With HPoser and `planner.finger_path_degree`, a whole trajectory's decoded θp
    /// (`[B, T + 1, 51]`) replaced by its polynomial fit ([`finger_path_fit`]); anything
    /// else unchanged. The target frame enters the other frames' fit held constant, so
    /// that JTO sees only C_grasp.
    fn fit_fingers(&self, p: Tensor) -> Tensor {
        let degree = self.config.finger_path_degree;
        let n = p.size()[1];
        if self.prior.is_none() || degree == 0 || p.dim() != 3 || n != self.config.frames as i64 + 1
        {
            return p;
        }
        let fit = finger_path_fit(self.config.frames, degree)
            .to_kind(p.kind())
            .to_device(p.device());
        let theta = p.narrow(-1, 6, self.theta_dim());
        let t = n - 1;
        let held = Tensor::cat(&[theta.narrow(1, 0, t), theta.narrow(1, t, 1).detach()], 1);
        let smooth = fit.matmul(&held);
        let smooth = Tensor::cat(&[smooth.narrow(1, 0, t), theta.narrow(1, t, 1)], 1);
        Tensor::cat(&[p.narrow(-1, 0, 6), smooth], -1)
    }

    /// With HPoser and [`FingerTiming::Latent`], a whole trajectory's decoded θp `p`
    /// (`[B, T + 1, 51]`, from the planning-space frames `f`) shifted per frame along the
    /// chord Δ between its first and last θp, by (q − c)·Δ: c the frame's progress along
    /// Δ, q the latent code's progress along its own chord. The ends do not move (q = c
    /// = 0 and 1 there); as in [`Self::fit_fingers`] the target frame enters the other
    /// frames' shifts held constant.
    fn time_fingers(&self, f: &Tensor, p: Tensor) -> Tensor {
        let n = p.size()[1];
        if self.prior.is_none()
            || self.config.finger_timing == FingerTiming::Decoded
            || p.dim() != 3
            || n != self.config.frames as i64 + 1
        {
            return p;
        }
        let progress = |v: &Tensor| {
            let first = v.narrow(1, 0, 1);
            let chord = v.narrow(1, n - 1, 1).detach() - &first;
            let along = ((v - &first) * &chord).sum_dim_intlist(&[-1i64][..], true, v.kind());
            let len2 = chord.square().sum_dim_intlist(&[-1i64][..], true, v.kind());
            (along / (len2 + 1e-12), chord)
        };
        let theta = p.narrow(-1, 6, self.theta_dim());
        let (c, chord) = progress(&theta);
        let (q, _) = progress(&f.narrow(-1, 6, f.size()[2] - 6));
        let shifted = &theta + (q - c) * chord;
        // The last frame exactly as decoded (its shift is zero up to rounding).
        let shifted = Tensor::cat(&[shifted.narrow(1, 0, n - 1), theta.narrow(1, n - 1, 1)], 1);
        Tensor::cat(&[p.narrow(-1, 0, 6), shifted], -1)
    }

    /// TPGP's frames in the planning space (`[B, T + 1, dim]`) from `start` to `target`
    /// (`[B, dim]`) under (a, l): Eq. 2–4 ([`mapping::trajectory`]) on every value, the
    /// translation being θt's or, with [`RotationCentre::Palm`], the palm centre's; with
    /// `planner.approach_bend` β > 0 the translation runs along the quadratic Bézier
    /// curve through a point β·|Δ| beyond the target against its palm normal (each
    /// coordinate at its own F(x)), so that the hand arrives palm first; F is evaluated
    /// at `planner.time_base`'s times.
    pub fn path(
        &self,
        start: &Tensor,
        target: &Tensor,
        a: &Tensor,
        l: &Tensor,
        x: &Tensor,
    ) -> Tensor {
        let (centre, normal) = self.rest_palm();
        let palm = self.config.rotation_centre == RotationCentre::Palm;
        let o = palm.then(|| centre - self.layer.wrist_centre());
        let shift = |p: &Tensor, sign: f64| match &o {
            Some(o) => shift_by_rotation(p, o, sign),
            None => p.shallow_clone(),
        };
        let (s, t) = (shift(start, 1.0), shift(target, 1.0));
        let times = match self.config.time_base {
            TimeBase::Uniform => x.shallow_clone(),
            TimeBase::MinJerk => min_jerk(x),
            TimeBase::EaseOut => 1.0 - (-x + 1.0).square(),
        };
        let mut m = mapping::mapping(&times, a, l, self.config.into());
        let arrive = self.config.wrist_arrival;
        if arrive < 1.0 {
            // The wrist's six values run on their own clock, done at x = arrive.
            let early = (&times / arrive).clamp(0.0, 1.0);
            let w = mapping::mapping(
                &early,
                &a.narrow(-1, 0, 6),
                &l.narrow(-1, 0, 6),
                self.config.into(),
            );
            m = Tensor::cat(&[w, m.narrow(-1, 6, m.size()[2] - 6)], -1);
        }
        let mut f = (&t - &s).unsqueeze(1) * &m + s.unsqueeze(1);
        let beta = self.config.approach_bend;
        if beta > 0.0 {
            let (s3, t3) = (s.narrow(-1, 0, 3), t.narrow(-1, 0, 3));
            let reach = (&t3 - &s3).norm_scalaropt_dim(2, [-1], true);
            let r = mano::layer::rodrigues(&target.narrow(-1, 3, 3));
            let n = r
                .matmul(&normal.to_kind(target.kind()).view([1, 3, 1]))
                .squeeze_dim(-1);
            let via = &t3 - n * reach * beta;
            let m3 = m.narrow(-1, 0, 3);
            let u: Tensor = 1.0 - &m3;
            let bent = &u * &u * s3.unsqueeze(1)
                + &u * &m3 * via.unsqueeze(1) * 2.0
                + &m3 * &m3 * t3.unsqueeze(1);
            f = Tensor::cat(&[bent, f.narrow(-1, 3, f.size()[2] - 3)], -1);
        }
        shift(&f, -1.0)
    }

    /// The rest hand's palm centre and normal (`[3]` each, [`DiffHand::palm`]'s; MANO's: the
    /// wrist and the four MCPs' mean; out of the palm side). The finger pose moves
    /// neither, so a pose's are these under its θg and θt.
    fn rest_palm(&self) -> (Tensor, Tensor) {
        let (c, n) = self.layer.palm(&self.layer.rest_joints().unsqueeze(0));
        (c.squeeze_dim(0), n.squeeze_dim(0))
    }

    /// The hand layer on poses `[..., P]` (translation, global orient, the hand's own:
    /// θp for MANO's 51).
    pub fn hand(&self, f: &Tensor) -> Result<mano::Posed, PlanError> {
        Ok(self.layer.pose(f)?)
    }

    /// Carries the gradients that the costs' backward left on the outputs of
    /// [`Self::joint_costs`]' deferred hand passes on to what made their poses.
    pub fn finish_backward(&self, pending: Vec<Deferred>) -> Result<(), PlanError> {
        if let Some(fused) = self.layer.fused() {
            for d in pending {
                d.backward(fused)?;
            }
        }
        Ok(())
    }

    /// Signed distances of all vertices of `[B, F, dim]` frames → `[B, F, V]`, joints
    /// and the vertices `[B, F, V, 3]`.
    fn distances(
        &self,
        field: &GridSdf,
        f: &Tensor,
        residual: Option<&Tensor>,
        pending: Option<&mut Vec<Deferred>>,
    ) -> Result<(Tensor, Tensor, Tensor), PlanError> {
        self.posed_distances(field, &self.hand_params(f, residual), pending)
    }

    /// Signed distances `[B, F, V]`, joints `[B, F, J, 3]` and vertices `[B, F, V, 3]` of
    /// hand poses `[B, F, P]`; where `pending` is given, through the hand's CPU pass with
    /// the lookup inside it where both allow it, its backward left to
    /// [`Self::finish_backward`].
    pub fn posed_distances(
        &self,
        field: &GridSdf,
        pose: &Tensor,
        pending: Option<&mut Vec<Deferred>>,
    ) -> Result<(Tensor, Tensor, Tensor), PlanError> {
        let (b, fr) = (pose.size()[0], pose.size()[1]);
        // The hand's CPU pass with the field evaluated inside it, where both allow it.
        if pending.is_some()
            && let Some(fused) = self.layer.fused()
            && pose.device() == Device::Cpu
            && field.kind() == self.layer.kind()
            && let Some((posed, deferred)) =
                fused.pose_in(pose, self.layer.kind(), &Field(field))?
        {
            if let Some(list) = pending {
                list.push(deferred);
            }
            return Ok((posed.values, posed.joints, posed.vertices));
        }
        // Elsewhere (CUDA, a hand or field without the CPU pass) libtorch's, whole.
        let out = self.hand(pose)?;
        let d = field
            .lookup(&out.vertices.reshape([b, -1, 3]))?
            .reshape([b, fr, -1]);
        Ok((d, out.joints, out.vertices))
    }

    /// The object's surface points for C_obj ([`costs::object_penetration`]) near each
    /// problem's input target (`target`: `[B, 51]` hand parameters): those of its grid
    /// within [`OBJECT_REGION`] of the target hand's vertices, about one per
    /// [`OBJECT_SPACING`], `[B, K, 3]` with rows padded by far-away points. `None`
    /// without JTO or with `jto.object_penetration` = 0.
    pub fn object_points(
        &self,
        field: &GridSdf,
        target: &Tensor,
    ) -> Result<Option<Tensor>, PlanError> {
        if !self.jto.enabled || self.jto.object_penetration == 0.0 {
            return Ok(None);
        }
        let kind = self.layer.kind();
        let verts = tch::no_grad(|| self.hand(&target.to_kind(kind)))?.vertices;
        let b = verts.size()[0] as usize;
        let all: Vec<f64> = Vec::try_from(verts.to_kind(Kind::Double).flatten(0, -1))?;
        let per = all.len() / b.max(1);
        let r2 = OBJECT_REGION * OBJECT_REGION;
        let mut rows = Vec::with_capacity(b);
        for i in 0..b {
            let v: Vec<[f64; 3]> = all[i * per..(i + 1) * per]
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect();
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for p in &v {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k] - OBJECT_REGION);
                    hi[k] = hi[k].max(p[k] + OBJECT_REGION);
                }
            }
            let near: Vec<[f64; 3]> = field
                .surface_points(i, (lo, hi), OBJECT_SPACING)?
                .into_iter()
                .filter(|o| {
                    v.iter()
                        .any(|p| (0..3).map(|k| (p[k] - o[k]).powi(2)).sum::<f64>() < r2)
                })
                .collect();
            rows.push(near);
        }
        let k = rows.iter().map(Vec::len).max().unwrap_or(0).max(1);
        let flat: Vec<f64> = rows
            .iter()
            .flat_map(|r| {
                r.iter()
                    .copied()
                    .chain(std::iter::repeat([1e3; 3]))
                    .take(k)
                    .flatten()
            })
            .collect();
        Ok(Some(
            Tensor::from_slice(&flat)
                .view([b as i64, k as i64, 3])
                .to_kind(kind)
                .to_device(target.device()),
        ))
    }

    /// Per-frame C_ptr `ptr` (`[B, F]`) plus `planner.skeleton` × the depth of the hand's
    /// bone points ([`DiffHand::skeleton`] of `joints` `[B, F, J, 3]` and `vertices`
    /// `[B, F, V, 3]`) inside the object less `planner.skeleton_margin`; `ptr` itself when
    /// the weight is 0 or the hand has no skeleton.
    fn with_skeleton(
        &self,
        field: &GridSdf,
        ptr: Tensor,
        joints: &Tensor,
        vertices: &Tensor,
    ) -> Result<Tensor, PlanError> {
        if self.config.skeleton == 0.0 {
            return Ok(ptr);
        }
        let Some(points) = self.layer.skeleton(joints, vertices) else {
            return Ok(ptr);
        };
        let (b, f) = (ptr.size()[0], ptr.size()[1]);
        let d = field
            .lookup(&points.reshape([b, -1, 3]).to_kind(field.kind()))?
            .reshape([b, f, -1])
            .to_kind(ptr.kind());
        Ok(ptr + costs::penetration(&(d - self.config.skeleton_margin)) * self.config.skeleton)
    }

    /// `[B, K]`: 1 for the attraction vertices within `jto.attraction_within` of the
    /// surface at the input `target` (`[B, P]` hand parameters), 0 for the rest; `None`
    /// where every one is pulled (the key at 0, or JTO off).
    pub fn attraction_mask(
        &self,
        field: &GridSdf,
        target: &Tensor,
    ) -> Result<Option<Tensor>, PlanError> {
        let within = self.jto.attraction_within;
        if !self.jto.enabled || within == 0.0 {
            return Ok(None);
        }
        let kind = self.layer.kind();
        let d =
            tch::no_grad(|| self.posed_distances(field, &target.to_kind(kind).unsqueeze(1), None))?
                .0;
        let att = d.select(1, 0).index_select(1, &self.attraction);
        Ok(Some(att.abs().lt(within).to_kind(kind).detach()))
    }

    /// C_grasp `g` plus ω_obj·C_obj of the posed target vertices `[B, V, 3]` against
    /// `points` where given, differentiable through the vertices and their normals.
    fn with_object_term(
        &self,
        g: Tensor,
        vertices: &Tensor,
        points: Option<&Tensor>,
    ) -> Result<Tensor, PlanError> {
        Ok(match points {
            Some(o) => {
                let normals = self.layer.vertex_normals(vertices)?;
                g + costs::object_penetration(o, vertices, &normals) * self.jto.object_penetration
            }
            None => g,
        })
    }

    /// C_traj of the trajectory given by (a, l), with `start`, `target`, `a`, `l` in the
    /// planning space (`[B, dim]`) — also what the tests and benchmarks use.
    pub fn trajectory_cost(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
        a: &Tensor,
        l: &Tensor,
    ) -> Result<Tensor, PlanError> {
        let x = mapping::times(self.config.frames, a.kind(), a.device());
        let f = self.path(start, target, a, l, &x);
        let (_, ptr, dir, joints, _) = self.frame_terms(field, &f, None, None)?;
        let c = costs::trajectory_cost(&ptr, &dir, &costs::regulariser(a, l), self.config.gamma);
        Ok(if self.config.smoothness > 0.0 {
            c + costs::smoothness(&joints) * self.config.smoothness
        } else {
            c
        })
    }

    /// Per-frame C_ptr and C_dir (`[B, F]` each) of frames `[B, F, dim]` in the planning
    /// space, C_dir against the last frame's palm normal (held constant) — the costs
    /// every planner here is judged by.
    pub fn frame_costs(&self, field: &GridSdf, f: &Tensor) -> Result<(Tensor, Tensor), PlanError> {
        self.frame_costs_deferred(field, f, None)
    }

    /// [`Self::frame_costs`] with the hand pass's backward deferred to `pending` where
    /// given ([`Self::finish_backward`] after the costs' backward).
    pub fn frame_costs_deferred(
        &self,
        field: &GridSdf,
        f: &Tensor,
        pending: Option<&mut Vec<Deferred>>,
    ) -> Result<(Tensor, Tensor), PlanError> {
        let (_, ptr, dir, _, _) = self.frame_terms(field, f, None, pending)?;
        Ok((ptr, dir))
    }

    /// Signed distances `[B, F, V]`, C_ptr and C_dir (`[B, F]`), joints `[B, F, 16, 3]`
    /// and vertices `[B, F, V, 3]` of frames `[B, F, dim]`.
    #[allow(clippy::type_complexity)]
    fn frame_terms(
        &self,
        field: &GridSdf,
        f: &Tensor,
        residual: Option<&Tensor>,
        pending: Option<&mut Vec<Deferred>>,
    ) -> Result<(Tensor, Tensor, Tensor, Tensor, Tensor), PlanError> {
        let (d, joints, vertices) = self.distances(field, f, residual, pending)?;
        let ptr = if self.config.clearance > 0.0 {
            let x = mapping::times((f.size()[1] - 1) as usize, d.kind(), d.device());
            let m = costs::clearance_margin(&x, self.config.clearance, self.config.clearance_ramp);
            costs::penetration(&(&d - m.view([1, -1, 1])))
        } else {
            costs::penetration(&d)
        };
        let ptr = self.with_skeleton(field, ptr, &joints, &vertices)?;
        let (_, normals) = self.layer.palm(&joints);
        let last = f.size()[1] - 1;
        let dir = costs::direction(
            &normals,
            &normals.select(1, last).detach(),
            self.config.palm_cos_threshold(),
        );
        Ok((d, ptr, dir, joints, vertices))
    }

    /// C_grasp (Eq. 7) of refined targets (planning space) against the original ones as
    /// [`Self::stay_reference`] gives them, without exact ends; plus ω_obj·C_obj against
    /// `points` ([`Self::object_points`]) where given.
    pub fn grasp_cost(
        &self,
        field: &GridSdf,
        refined: &Tensor,
        original: &Tensor,
        points: Option<&Tensor>,
    ) -> Result<Tensor, PlanError> {
        self.grasp_cost_deferred(field, refined, original, points, None, None)
    }

    /// [`Self::grasp_cost`] of the hands `residual` (`[B, 45]`, added to the decoded θp
    /// as [`Self::hand_params`] adds it; with HPoser the input's round-trip error) makes,
    /// with the hand pass's backward deferred to `pending` where given
    /// ([`Self::finish_backward`] after the cost's backward).
    pub fn grasp_cost_deferred(
        &self,
        field: &GridSdf,
        refined: &Tensor,
        original: &Tensor,
        points: Option<&Tensor>,
        residual: Option<&Tensor>,
        pending: Option<&mut Vec<Deferred>>,
    ) -> Result<Tensor, PlanError> {
        let frame_residual = residual.map(|r| r.unsqueeze(1));
        let (d, joints, vertices) = self.distances(
            field,
            &refined.unsqueeze(1),
            frame_residual.as_ref(),
            pending,
        )?;
        let ptr = self.with_skeleton(field, costs::penetration(&d), &joints, &vertices)?;
        let d = d.squeeze_dim(1);
        let att = d.index_select(1, &self.attraction);
        let g = costs::grasp_cost(
            &ptr.squeeze_dim(1),
            &costs::attraction(&att),
            &self.stay_point(refined, residual),
            original,
            self.jto.omega,
        );
        self.with_object_term(g, &vertices.squeeze_dim(1), points)
    }

    /// What C_grasp's stay term measures of a refined target (`[B, dim]`): itself (the
    /// planning space), or with `jto.stay_space = "pose"` and HPoser its hand parameters
    /// `[B, 51]` — θp decoded, plus the target's `residual` (`[B, 45]`: that of
    /// [`Ends`]) — to be compared with the input target's ([`Self::stay_reference`]).
    fn stay_point(&self, refined: &Tensor, residual: Option<&Tensor>) -> Tensor {
        if self.prior.is_none() || self.jto.stay_space == StaySpace::Planning {
            return refined.shallow_clone();
        }
        let residual = residual.map(|r| r.unsqueeze(1));
        self.hand_params(&refined.unsqueeze(1), residual.as_ref())
            .squeeze_dim(1)
    }

    /// The input target as the stay term measures a refined one: `original` (planning
    /// space) or, in pose space, `target` itself (`[B, 51]`).
    pub fn stay_reference(&self, original: &Tensor, target: &Tensor) -> Tensor {
        if self.prior.is_none() || self.jto.stay_space == StaySpace::Planning {
            original.shallow_clone()
        } else {
            target.to_kind(original.kind())
        }
    }

    /// C_traj and, when `refine`, C_grasp (`[B]` each) from one pass over the T + 1
    /// frames: frames 0..T−1 follow (a, l) towards the refined target held constant,
    /// frame T is the refined target itself. The trajectory step thus leaves fᵀ
    /// unchanged and JTO sees only C_grasp, exactly as two separate passes would, at
    /// the cost of one. `ends`: [`Self::ends`] of these problems (`None`: Eq. 5's
    /// decoded ends); `original`: the input target as the stay term measures it
    /// ([`Self::stay_reference`]; with `terms.live`, the input's code and residual side
    /// by side); `terms`: C_grasp's optional per-problem terms ([`GraspTerms`]).
    /// `pending`: where given, the hand pass runs on the CPU where it can and its
    /// backward waits there for [`Self::finish_backward`] (what the planner does).
    #[allow(clippy::too_many_arguments)]
    pub fn joint_costs(
        &self,
        field: &GridSdf,
        start: &Tensor,
        refined: &Tensor,
        original: &Tensor,
        a: &Tensor,
        l: &Tensor,
        refine: bool,
        ends: Option<&Ends>,
        terms: GraspTerms<'_>,
        pending: Option<&mut Vec<Deferred>>,
    ) -> Result<(Tensor, Option<Tensor>), PlanError> {
        let t = self.config.frames as i64;
        let x = mapping::times(self.config.frames, a.kind(), a.device());
        let f = self.path(start, &refined.detach(), a, l, &x);
        let f = Tensor::cat(&[f.narrow(1, 0, t), refined.unsqueeze(1)], 1);
        let live = terms.live;
        let residual = ends.map(|e| {
            let r = e.along(&x);
            match live {
                // The target frame's residual is JTO's variable; the path keeps its value.
                Some(v) => {
                    let end = r.narrow(1, t, 1) - e.target.unsqueeze(1) + v.unsqueeze(1);
                    Tensor::cat(&[r.narrow(1, 0, t), end], 1)
                }
                None => r,
            }
        });
        let (d, ptr, dir, joints, vertices) =
            self.frame_terms(field, &f, residual.as_ref(), pending)?;
        let mut traj =
            costs::trajectory_cost(&ptr, &dir, &costs::regulariser(a, l), self.config.gamma);
        if self.config.smoothness > 0.0 {
            // The target frame's joints enter C_smooth held fixed: JTO sees only C_grasp.
            let fixed_end = Tensor::cat(
                &[joints.narrow(1, 0, t), joints.narrow(1, t, 1).detach()],
                1,
            );
            traj += costs::smoothness(&fixed_end) * self.config.smoothness;
        }
        let grasp = if refine {
            let last = d.select(1, t);
            let att = last.index_select(1, &self.attraction);
            let att = match terms.att_mask {
                Some(m) => att * m,
                None => att,
            };
            let stay = match live {
                Some(v) if self.jto.stay_space == StaySpace::Planning => {
                    Tensor::cat(&[refined, v], 1)
                }
                Some(v) => self.stay_point(refined, Some(v)),
                None => self.stay_point(refined, ends.map(|e| &e.target)),
            };
            let g = costs::grasp_cost(
                &ptr.select(1, t),
                &costs::attraction(&att),
                &stay,
                original,
                self.jto.omega,
            );
            Some(self.with_object_term(g, &vertices.select(1, t), terms.points)?)
        } else {
            None
        };
        Ok((traj, grasp))
    }

    /// Plans every problem. Each iteration runs only the samples still active (those
    /// stopped are dropped from the tensors, not masked), so a batch costs the sum of
    /// its samples' iterations, not B × the slowest one's; samples never interact.
    pub fn plan(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        let b = check_problem_dim(field, start, target, self.layer.pose_dim())?;
        let clock = Instant::now();
        let kind = self.layer.kind();
        let dev = start.device();
        let dim = self.dim();
        // A hand with bounded values (a robot's joint limits) keeps its refined target
        // within them: each JTO step is projected back (planning space = pose space
        // there, no prior).
        // With a prior the planning space is its latent code: the decoded poses are kept
        // within the limits by the prior's own output (a joint-space prior) and
        // `hand_params`' clamp.
        let limits = match (self.layer.pose_limits(), self.prior) {
            (Some((lo, hi)), None) => Some((
                lo.to_kind(kind).to_device(dev).unsqueeze(0),
                hi.to_kind(kind).to_device(dev).unsqueeze(0),
            )),
            (Some(_), Some(p)) if matches!(p.space, hposer::model::Space::Mano) => {
                return Err(PlanError::Input(
                    "a hand with bounded pose values plans with a joint-space prior (its own HPoser), not MANO's".into(),
                ));
            }
            _ => None,
        };
        if let Some(p) = self.prior
            && p.theta_dim() != self.theta_dim()
        {
            return Err(PlanError::Input(format!(
                "the prior's poses have {} values, the hand's {} (a prior of another hand?)",
                p.theta_dim(),
                self.theta_dim()
            )));
        }
        let ends = self.ends(start, target)?;
        let (start, original) = tch::no_grad(|| {
            (
                self.encode(&start.to_kind(kind)).detach(),
                self.encode(&target.to_kind(kind)).detach(),
            )
        });
        // `jto.refine_residual`: JTO's second variable, the target's residual.
        let mut residual = match &ends {
            Some(e) if self.jto.enabled && self.jto.refine_residual && self.prior.is_some() => {
                Some(TargetRefiner::new(&e.target, self.config.lr, [1.0; 2]))
            }
            _ => None,
        };
        let stay = self.stay_reference(&original, target);
        let stay = match (&residual, &ends) {
            (Some(_), Some(e)) if self.jto.stay_space == StaySpace::Planning => {
                Tensor::cat(&[&stay, &e.target], 1)
            }
            _ => stay,
        };
        let points = self.object_points(field, target)?;
        let att_mask = self.attraction_mask(field, target)?;
        let mut al = Tensor::from_slice(&self.config.initial_logits(dim as usize))
            .to_kind(kind)
            .to_device(dev)
            .view([1, 2 * dim])
            .repeat([b, 1]);
        let mut refiner = TargetRefiner::new(&original, self.config.lr, self.jto.steps());
        if let Some((lo, hi)) = limits {
            refiner = refiner.within(lo, hi);
        }
        let mut opt_al = Adam::new(&al, self.config.lr);
        let mut tr = Tracker::new(b as usize, self.config.early_stop);
        let mut rows: Vec<i64> = (0..b).collect();
        // The active rows' indices, grids and ends, rebuilt only when the rows change.
        let mut sub: Option<(Tensor, GridSdf, Option<Ends>)> = None;
        // `max_iters` steps, each evaluated: the last evaluation takes no step.
        for it in 0..=self.config.max_iters {
            let now = tr.active_rows();
            if now.is_empty() {
                break;
            }
            if now != rows {
                rows = now;
                sub = if rows.len() as i64 == b {
                    None
                } else {
                    let idx = Tensor::from_slice(&rows).to_device(dev);
                    let e = ends.as_ref().map(|e| e.rows(&idx));
                    Some((idx, field.select_rows(&rows)?, e))
                };
            }
            let pick = |t: &Tensor| match &sub {
                Some((idx, ..)) => t.index_select(0, idx),
                None => t.shallow_clone(),
            };
            let (f_now, ends_now) = match &sub {
                Some((_, f, e)) => (f, e.as_ref()),
                None => (field, ends.as_ref()),
            };
            let refine = self.jto.enabled && it < self.jto.iters;
            let p = pick(&al).detach().set_requires_grad(true);
            let r = pick(refiner.refined()).detach().set_requires_grad(refine);
            let live = residual
                .as_ref()
                .map(|v| pick(v.refined()).detach().set_requires_grad(refine));
            // The frames before the target follow the refined residual, held constant.
            let ends_iter = match (&live, ends_now) {
                (Some(v), Some(e)) => Some(e.with_target(v.detach())),
                _ => None,
            };
            let ends_now = ends_iter.as_ref().or(ends_now);
            let (a, l) = (p.narrow(1, 0, dim), p.narrow(1, dim, dim));
            let mut pending = Vec::new();
            let (pts, mask) = (points.as_ref().map(pick), att_mask.as_ref().map(pick));
            let terms = GraspTerms {
                points: pts.as_ref(),
                att_mask: mask.as_ref(),
                live: live.as_ref(),
            };
            let (c, g) = self.joint_costs(
                f_now,
                &pick(&start),
                &r,
                &pick(&stay),
                &a,
                &l,
                refine,
                ends_now,
                terms,
                Some(&mut pending),
            )?;
            let total = match &g {
                Some(g) => &c + g,
                None => c.shallow_clone(),
            };
            total.sum(kind).backward();
            self.finish_backward(pending)?;
            let costs: Vec<f64> = Vec::try_from(c.detach().to_kind(Kind::Double))?;
            let grasp: Option<Vec<f64>> = match &g {
                Some(g) => Some(Vec::try_from(g.detach().to_kind(Kind::Double))?),
                None => None,
            };
            let mut grads = vec![p.grad()];
            if refine {
                grads.push(r.grad());
                if let Some(v) = &live {
                    grads.push(v.grad());
                }
            }
            let bad: Vec<bool> = Vec::try_from(
                Tensor::cat(&grads, 1)
                    .isfinite()
                    .logical_not()
                    .any_dim(1, false),
            )?;
            for (k, &i) in rows.iter().enumerate() {
                let i = i as usize;
                if !costs[k].is_finite() || bad[k] {
                    tr.fail(i, "cost or gradient", it);
                } else if grasp.as_ref().is_some_and(|g| !g[k].is_finite()) {
                    tr.fail(i, "grasp cost", it);
                } else {
                    tr.record(i, costs[k]);
                }
            }
            // Early stop per sample (once the target is no longer being refined) before
            // the step, and no step after the last evaluation: what a plan returns is
            // what its last recorded cost was evaluated at.
            for (k, &i) in rows.iter().enumerate() {
                tr.settle(i as usize, costs[k], !refine);
            }
            if it == self.config.max_iters {
                break;
            }
            let mask = tr.mask(dev);
            let scatter = |g: &Tensor, width: i64| match &sub {
                Some((idx, ..)) => Tensor::zeros([b, width], (kind, dev)).index_copy(0, idx, g),
                None => g.shallow_clone(),
            };
            al = opt_al.step(
                &al,
                &scatter(&grads[0].nan_to_num(0.0, 0.0, 0.0), 2 * dim),
                &mask,
            );
            if refine {
                refiner.apply(&scatter(&grads[1].nan_to_num(0.0, 0.0, 0.0), dim), &mask);
                if let Some(v) = residual.as_mut() {
                    let n = self.theta_dim();
                    v.apply(&scatter(&grads[2].nan_to_num(0.0, 0.0, 0.0), n), &mask);
                }
            }
        }
        // The ends the returned frames follow: the refined residual at the target.
        let ends = match (&residual, &ends) {
            (Some(v), Some(e)) => Some(e.with_target(v.refined().detach())),
            _ => ends,
        };
        let x = mapping::times(self.config.frames, kind, dev);
        let refined = refiner.refined();
        let (frames, target) = tch::no_grad(|| {
            let f = self.path(
                &start,
                refined,
                &al.narrow(1, 0, dim),
                &al.narrow(1, dim, dim),
                &x,
            );
            let one = Tensor::ones([1], (kind, dev));
            let along = |w: &Tensor| ends.as_ref().map(|e| e.along(w));
            (
                self.hand_params(&f, along(&x).as_ref()),
                self.hand_params(&refined.unsqueeze(1), along(&one).as_ref())
                    .squeeze_dim(1),
            )
        });
        let (frames, target) = match (
            &self.preshape,
            self.jto.enabled && self.config.back_off > 0.0,
        ) {
            (Some(p), true) => self.back_off(p, field, &frames, &target)?,
            _ => (frames, target),
        };
        Ok(Plan {
            frames: frames.detach(),
            target: target.detach(),
            history: tr.history,
            status: tr.status,
            seconds: clock.elapsed().as_secs_f64(),
        })
    }

    /// `planner.back_off` (ours): each finger of the refined target `[B, 51]` opened
    /// about its joints' flexion axes by the least angle (bisected in
    /// [0, `preshape_open_deg`]) that leaves none of its vertices deeper than
    /// `back_off` inside the object, the change added to the trajectory `[B, T + 1, 51]`
    /// along the ramp i / T (which adds no third difference): the hand arrives touching
    /// where JTO pressed in, and the lift test's squeeze makes the grip.
    fn back_off(
        &self,
        p: &Preshape,
        field: &GridSdf,
        frames: &Tensor,
        target: &Tensor,
    ) -> Result<(Tensor, Tensor), PlanError> {
        tch::no_grad(|| {
            let kind = self.layer.kind();
            let dev = target.device();
            let b = target.size()[0] as usize;
            let t: Vec<f64> = Vec::try_from(target.to_kind(Kind::Double).flatten(0, -1))?;
            let depth = self.config.back_off;
            // Per (sample, finger) the bracket [lo, hi] of opening angles.
            let mut lo = vec![[0.0f64; 5]; b];
            let mut hi = vec![[p.angle; 5]; b];
            let deepest = |angles: &[[f64; 5]]| -> Result<Vec<[f64; 5]>, PlanError> {
                // Every (sample, finger) pose with that finger opened, in one pass.
                let mut poses = Vec::with_capacity(b * 5 * 51);
                for (i, a) in angles.iter().enumerate() {
                    let row = &t[i * 51..(i + 1) * 51];
                    for (f, &ang) in a.iter().enumerate() {
                        poses.extend_from_slice(&row[..6]);
                        poses.extend_from_slice(&p.open_finger(&row[6..], f, ang));
                    }
                }
                let poses = Tensor::from_slice(&poses)
                    .view([b as i64, 5, 51])
                    .to_kind(kind)
                    .to_device(dev);
                let v = self.hand(&poses)?.vertices;
                let d = field
                    .lookup(&v.reshape([b as i64, -1, 3]))?
                    .reshape([b as i64, 5, -1]);
                let mut out = vec![[0.0; 5]; b];
                for (f, ids) in p.fingers.iter().enumerate() {
                    let df = d
                        .select(1, f as i64)
                        .index_select(1, &Tensor::from_slice(ids).to_device(dev));
                    let m: Vec<f64> =
                        Vec::try_from((-df).amax(&[1i64][..], false).to_kind(Kind::Double))?;
                    for (i, x) in m.into_iter().enumerate() {
                        out[i][f] = x;
                    }
                }
                Ok(out)
            };
            let at_zero = deepest(&lo)?;
            for _ in 0..8 {
                let mid: Vec<[f64; 5]> = (0..b)
                    .map(|i| std::array::from_fn(|f| 0.5 * (lo[i][f] + hi[i][f])))
                    .collect();
                let m = deepest(&mid)?;
                for i in 0..b {
                    for f in 0..5 {
                        if m[i][f] <= depth {
                            hi[i][f] = mid[i][f];
                        } else {
                            lo[i][f] = mid[i][f];
                        }
                    }
                }
            }
            let mut out = t.clone();
            for i in 0..b {
                for f in 0..5 {
                    if at_zero[i][f] > depth {
                        let row = &out[i * 51..(i + 1) * 51];
                        let opened = p.open_finger(&row[6..], f, hi[i][f]);
                        out[i * 51 + 6..(i + 1) * 51].copy_from_slice(&opened);
                    }
                }
            }
            let new = Tensor::from_slice(&out)
                .view([b as i64, 51])
                .to_kind(target.kind())
                .to_device(dev);
            let n = frames.size()[1];
            let ramp = Tensor::arange(n, (frames.kind(), dev)) / (n - 1) as f64;
            let frames = frames + (&new - target).unsqueeze(1) * ramp.view([1, -1, 1]);
            Ok((frames, new))
        })
    }

    /// The paper's C_ptr (no clearance margin) of planned frames `[B, T + 1, 51]` (hand
    /// parameters), averaged over the approach frames 0..T−1: what [`MultiStart`] ranks
    /// its plans by (`[B]`, metres).
    pub fn approach_penetration(
        &self,
        field: &GridSdf,
        frames: &Tensor,
    ) -> Result<Vec<f64>, PlanError> {
        tch::no_grad(|| {
            let (b, f) = (frames.size()[0], frames.size()[1]);
            let posed = self.hand(&frames.to_kind(self.layer.kind()))?;
            let v = posed.vertices;
            let d = field.lookup(&v.reshape([b, -1, 3]))?.reshape([b, f, -1]);
            let ptr = self
                .with_skeleton(field, costs::penetration(&d), &posed.joints, &v)?
                .narrow(1, 0, f - 1);
            Ok(Vec::try_from(ptr.mean_dim(
                &[1i64][..],
                false,
                Kind::Double,
            ))?)
        })
    }

    /// The linear-interpolation trajectory between the same endpoints (F(x) = x), for
    /// comparison: `[B, T + 1, 51]`.
    pub fn linear(&self, start: &Tensor, target: &Tensor) -> Tensor {
        mapping::linear(start, target, self.config.frames)
    }
}

/// A grid SDF as the hand's CPU pass evaluates it ([`mano::fused::PointField`]).
struct Field<'a>(&'a GridSdf);

impl mano::fused::PointField for Field<'_> {
    fn eval_f32(&self, pts: &[f32], n: usize) -> Result<FieldValues<f32>, String> {
        self.0.evaluate_f32(pts, n).map_err(|e| e.to_string())
    }
    fn eval_f64(&self, pts: &[f64], n: usize) -> Result<FieldValues<f64>, String> {
        self.0.evaluate_f64(pts, n).map_err(|e| e.to_string())
    }
}

/// JTO's attraction vertices (C_att, Eq. 7) as vertex ids for [`Planner::attraction`]:
/// of the thumb, index and middle finger, their palmar side
/// ([`HandModel::palmar_vertices`]), every vertex ([`HandModel::finger_vertices`]), their
/// last phalanges, or those phalanges' palmar side; or the palmar side of all five.
pub fn attraction_vertices(model: &HandModel, set: AttractionSet) -> Tensor {
    let fingers = [Finger::Thumb, Finger::Index, Finger::Middle];
    let ids: Vec<i64> = match set {
        AttractionSet::Five => model.palmar_vertices(&Finger::ALL, false),
        AttractionSet::Fingers => model.finger_vertices(&fingers),
        AttractionSet::Tips => model.fingertip_vertices(&fingers),
        AttractionSet::Palmar => model.palmar_vertices(&fingers, false),
        AttractionSet::Pads => model.palmar_vertices(&fingers, true),
    }
    .into_iter()
    .map(i64::from)
    .collect();
    Tensor::from_slice(&ids)
}

/// Joint target optimisation (Eq. 7) as a reusable step: Adam on the target in the
/// planning space, the same for TPGP and for the baselines that add JTO.
pub struct TargetRefiner {
    original: Tensor,
    refined: Tensor,
    adam: Adam,
    /// `[1, dim]` step factors: `translation_step` on θt (the first 3 values), 1 elsewhere.
    step: Option<Tensor>,
    /// `[1, dim]` bounds every step is projected into ([`Self::within`]).
    bounds: Option<(Tensor, Tensor)>,
    /// `[B, 45]` added to the decoded θp of every refined target C_grasp sees
    /// ([`Self::with_residual`]).
    residual: Option<Tensor>,
}

impl TargetRefiner {
    /// Starts at `original` (`[B, dim]`, planning space, θt then θg first); Adam with
    /// `lr`, its steps on θt and θg scaled by `steps` (`jto.translation_step`,
    /// `jto.orient_step`: [`JtoConfig::steps`]).
    pub fn new(original: &Tensor, lr: f64, steps: [f64; 2]) -> Self {
        let original = original.detach();
        let step = (steps != [1.0; 2]).then(|| {
            let mut w = vec![1.0; original.size()[1] as usize];
            for (k, x) in w.iter_mut().take(6).enumerate() {
                *x = steps[k / 3];
            }
            Tensor::from_slice(&w)
                .view([1, -1])
                .to_kind(original.kind())
                .to_device(original.device())
        });
        Self {
            adam: Adam::new(&original, lr),
            refined: original.shallow_clone(),
            original,
            step,
            bounds: None,
            residual: None,
        }
    }

    /// C_grasp taken of the hands with `residual` (`[B, 45]`) added to the decoded θp
    /// ([`Planner::hand_params`]): with HPoser, the input's round-trip error, so that
    /// the cost is that of the grasp the refined code and the residual make together.
    pub fn with_residual(mut self, residual: Tensor) -> Self {
        self.residual = Some(residual.detach());
        self
    }

    pub fn refined(&self) -> &Tensor {
        &self.refined
    }

    /// One Adam step on C_grasp for the running samples of `tracker`; a sample whose cost
    /// or gradient is not finite is stopped with a [`Status::Failed`].
    /// `points`: C_obj's ([`Planner::object_points`]), or `None`.
    pub fn step(
        &mut self,
        planner: &Planner<'_>,
        field: &GridSdf,
        points: Option<&Tensor>,
        tracker: &mut Tracker,
        it: usize,
    ) -> Result<(), PlanError> {
        let stay = self.original.shallow_clone();
        self.step_against(planner, field, &stay, points, tracker, it)
    }

    /// [`Self::step`] with the stay term measured against `stay`
    /// ([`Planner::stay_reference`]) instead of the input target in the planning space.
    pub fn step_against(
        &mut self,
        planner: &Planner<'_>,
        field: &GridSdf,
        stay: &Tensor,
        points: Option<&Tensor>,
        tracker: &mut Tracker,
        it: usize,
    ) -> Result<(), PlanError> {
        let kind = self.refined.kind();
        let r = self.refined.detach().set_requires_grad(true);
        let mut pending = Vec::new();
        let g = planner.grasp_cost_deferred(
            field,
            &r,
            stay,
            points,
            self.residual.as_ref(),
            Some(&mut pending),
        )?;
        g.sum(kind).backward();
        planner.finish_backward(pending)?;
        let grad = r.grad();
        let bad: Vec<bool> = Vec::try_from(grad.isfinite().logical_not().any_dim(1, false))?;
        let gv: Vec<f64> = Vec::try_from(g.detach().to_kind(Kind::Double))?;
        for i in 0..tracker.active.len() {
            if tracker.active[i] && (bad[i] || !gv[i].is_finite()) {
                tracker.fail(i, "grasp cost or gradient", it);
            }
        }
        self.apply(
            &grad.nan_to_num(0.0, 0.0, 0.0),
            &tracker.mask(self.refined.device()),
        );
        Ok(())
    }

    /// One Adam step with a gradient computed elsewhere (`[B, dim]`, finite), for the
    /// samples where `mask` (`[B]` bool) is set.
    pub fn apply(&mut self, grad: &Tensor, mask: &Tensor) {
        let stepped = self.adam.step(&self.refined, grad, mask);
        self.refined = match &self.step {
            Some(w) => &self.refined + (stepped - &self.refined) * w,
            None => stepped,
        };
        if let Some((lo, hi)) = &self.bounds {
            self.refined = self.refined.clamp_tensor(Some(lo), Some(hi));
        }
    }

    /// Keeps the refined targets within `lo`, `hi` (`[1, dim]`, ±∞ where unbounded):
    /// every step is projected back (a robot's joint limits).
    pub fn within(mut self, lo: Tensor, hi: Tensor) -> Self {
        self.bounds = Some((lo, hi));
        self
    }
}

/// The interface every planner shares (TPGP, the baselines): `B` problems, one grid per
/// sample, start and target `[B, 51]` → a [`Plan`] with `[B, T + 1, 51]` frames.
pub trait TrajectoryPlanner {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError>;
}

impl TrajectoryPlanner for Planner<'_> {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        self.plan(field, start, target)
    }
}

/// TPGP under several approach bends (`planner.approach_bend`, then
/// `planner.extra_bends`; ours): `planners` are the same planner under each bend's
/// config. With `probes` empty (`bend_choice = "planned"`) every bend is planned and per
/// sample the plan whose approach frames penetrate least
/// ([`Planner::approach_penetration`]) is kept; with `probes` (the same planners with no
/// optimisation step, `bend_choice = "initial"`) the bends are ranked by their initial
/// paths and each sample is planned under its best bend only. Ties keep the earlier
/// bend; a failed plan never wins. The plan's time is the sum of the planners' and
/// probes' times.
pub struct MultiStart<'a> {
    pub planners: Vec<Planner<'a>>,
    pub probes: Vec<Planner<'a>>,
}

/// Per-sample scores with failures (and NaN) ranked last.
fn ranked(score: Vec<f64>, status: &[Status]) -> Vec<f64> {
    score
        .into_iter()
        .zip(status)
        .map(|(s, st)| match st {
            Status::Failed(_) => f64::INFINITY,
            _ if s.is_nan() => f64::INFINITY,
            _ => s,
        })
        .collect()
}

/// Per sample, the index of the lowest score (the earlier on a tie).
fn best_of(scores: &[Vec<f64>]) -> Vec<usize> {
    (0..scores.first().map_or(0, Vec::len))
        .map(|i| (0..scores.len()).fold(0, |b, k| if scores[k][i] < scores[b][i] { k } else { b }))
        .collect()
}

impl MultiStart<'_> {
    /// Assembles per-sample rows of `plans` (`pick[i]`: which plan sample i takes).
    fn assemble(mut plans: Vec<Plan>, pick: &[usize]) -> Plan {
        let seconds = plans.iter().map(|p| p.seconds).sum();
        let dev = plans[0].frames.device();
        let mut frames = plans[0].frames.shallow_clone();
        let mut target = plans[0].target.shallow_clone();
        for (k, p) in plans.iter().enumerate().skip(1) {
            let take: Vec<bool> = pick.iter().map(|&j| j == k).collect();
            let mask = Tensor::from_slice(&take).to_device(dev);
            frames = p.frames.where_self(&mask.view([-1, 1, 1]), &frames);
            target = p.target.where_self(&mask.view([-1, 1]), &target);
        }
        let mut history = Vec::with_capacity(pick.len());
        let mut status = Vec::with_capacity(pick.len());
        for (i, &k) in pick.iter().enumerate() {
            history.push(std::mem::take(&mut plans[k].history[i]));
            status.push(plans[k].status[i].clone());
        }
        Plan {
            frames,
            target,
            history,
            status,
            seconds,
        }
    }
}

impl TrajectoryPlanner for MultiStart<'_> {
    fn plan_batch(
        &self,
        field: &GridSdf,
        start: &Tensor,
        target: &Tensor,
    ) -> Result<Plan, PlanError> {
        if self.planners.is_empty()
            || (!self.probes.is_empty() && self.probes.len() != self.planners.len())
        {
            return Err(PlanError::Input(format!(
                "a multi-start planner needs at least one bend and a probe per bend or none ({} planners, {} probes)",
                self.planners.len(),
                self.probes.len()
            )));
        }
        if self.probes.is_empty() {
            let mut plans = Vec::new();
            let mut scores = Vec::new();
            for p in &self.planners {
                let plan = p.plan(field, start, target)?;
                scores.push(ranked(
                    p.approach_penetration(field, &plan.frames)?,
                    &plan.status,
                ));
                plans.push(plan);
            }
            return Ok(Self::assemble(plans, &best_of(&scores)));
        }
        let mut probed = 0.0;
        let mut scores = Vec::new();
        for p in &self.probes {
            let plan = p.plan(field, start, target)?;
            probed += plan.seconds;
            scores.push(ranked(
                p.approach_penetration(field, &plan.frames)?,
                &plan.status,
            ));
        }
        let pick = best_of(&scores);
        let b = start.size()[0];
        let dev = start.device();
        let mut frames: Option<Tensor> = None;
        let mut refined: Option<Tensor> = None;
        let mut history = vec![Vec::new(); b as usize];
        let mut status = vec![Status::MaxIterations; b as usize];
        let mut seconds = probed;
        for (k, p) in self.planners.iter().enumerate() {
            let rows: Vec<i64> = (0..b).filter(|&i| pick[i as usize] == k).collect();
            if rows.is_empty() {
                continue;
            }
            let idx = Tensor::from_slice(&rows).to_device(dev);
            let sub = field.select_rows(&rows)?;
            let plan = p.plan(
                &sub,
                &start.index_select(0, &idx),
                &target.index_select(0, &idx),
            )?;
            seconds += plan.seconds;
            let put = |all: Option<Tensor>, part: &Tensor| {
                let base = all.unwrap_or_else(|| {
                    let mut shape = part.size();
                    shape[0] = b;
                    Tensor::zeros(shape, (part.kind(), dev))
                });
                base.index_copy(0, &idx, part)
            };
            frames = Some(put(frames, &plan.frames));
            refined = Some(put(refined, &plan.target));
            for ((&i, h), st) in rows.iter().zip(plan.history).zip(plan.status) {
                history[i as usize] = h;
                status[i as usize] = st;
            }
        }
        match (frames, refined) {
            (Some(frames), Some(target)) => Ok(Plan {
                frames,
                target,
                history,
                status,
                seconds,
            }),
            _ => Err(PlanError::Input(
                "a multi-start planner was given no problems".into(),
            )),
        }
    }
}

/// Checks the shapes every planner expects of MANO-topology problems (`[B, 51]`).
pub fn check_problem(field: &GridSdf, start: &Tensor, target: &Tensor) -> Result<i64, PlanError> {
    check_problem_dim(field, start, target, DIM)
}

/// [`check_problem`] for poses of `dim` values (a hand's [`DiffHand::pose_dim`]).
pub fn check_problem_dim(
    field: &GridSdf,
    start: &Tensor,
    target: &Tensor,
    dim: i64,
) -> Result<i64, PlanError> {
    let s = start.size();
    if s.len() != 2 || s[1] != dim || target.size() != s || field.batch() != s[0] {
        return Err(PlanError::Input(format!(
            "start and target must be [B, {dim}] with one grid per sample; got {s:?}, {:?} and {} grids",
            target.size(),
            field.batch()
        )));
    }
    Ok(s[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(set: AttractionSet) -> Vec<i64> {
        Vec::<i64>::try_from(attraction_vertices(mano::open_hand(), set)).unwrap()
    }

    #[test]
    fn translation_and_orient_steps_scale_only_their_values() {
        let original = Tensor::zeros([2, 8], (Kind::Double, tch::Device::Cpu));
        let mask = Tensor::from_slice(&[true, false]);
        let grad = Tensor::ones([2, 8], (Kind::Double, tch::Device::Cpu));
        for steps in [[1.0, 1.0], [0.1, 1.0], [1.0, 0.01], [0.5, 0.2]] {
            let mut r = TargetRefiner::new(&original, 0.02, steps);
            r.apply(&grad, &mask);
            let moved = Vec::<f64>::try_from(r.refined().get(0)).unwrap();
            // Adam's first step is lr against the gradient's sign in every value.
            for (k, m) in moved.iter().enumerate() {
                let want = match k {
                    0..3 => -0.02 * steps[0],
                    3..6 => -0.02 * steps[1],
                    _ => -0.02,
                };
                assert!((m - want).abs() < 1e-9, "{steps:?}, value {k}: {m}");
            }
            let idle = Vec::<f64>::try_from(r.refined().get(1)).unwrap();
            assert!(idle.iter().all(|&m| m == 0.0), "masked sample moved");
        }
    }

    #[test]
    fn attraction_sets_are_the_three_fingers_their_palmar_side_or_their_tips() {
        let model = mano::open_hand();
        let (fingers, tips) = (ids(AttractionSet::Fingers), ids(AttractionSet::Tips));
        let tip = |f: Finger| i64::from(model.tip_ids[f.tip_slot()]);
        for f in [Finger::Thumb, Finger::Index, Finger::Middle] {
            assert!(fingers.contains(&tip(f)) && tips.contains(&tip(f)), "{f:?}");
        }
        for f in [Finger::Ring, Finger::Little] {
            assert!(!fingers.contains(&tip(f)), "{f:?}");
        }
        assert!(tips.iter().all(|i| fingers.contains(i)));
        let (palmar, pads) = (ids(AttractionSet::Palmar), ids(AttractionSet::Pads));
        assert!(palmar.iter().all(|i| fingers.contains(i)) && palmar.len() < fingers.len());
        assert!(pads.iter().all(|i| palmar.contains(i) && tips.contains(i)));
        // All five fingers' palmar side: the three's and the ring and little finger's.
        let five = ids(AttractionSet::Five);
        assert!(palmar.iter().all(|i| five.contains(i)));
        let others = model.palmar_vertices(&[Finger::Ring, Finger::Little], false);
        assert_eq!(five.len(), palmar.len() + others.len());
        assert!(others.iter().all(|&i| five.contains(&i64::from(i))));
        // Three fingers of the open hand: about a third of its vertices; their last
        // phalanges a fraction of that.
        let n = model.num_vertices();
        assert!(
            fingers.len() > n / 4 && fingers.len() < n / 2,
            "{}",
            fingers.len()
        );
        assert!(tips.len() * 3 < fingers.len(), "{} tips", tips.len());
        // A last-phalanx vertex lies nearer its finger's distal joint than that finger's
        // middle joint (rest pose).
        let j = model.rest_joints();
        let d = |a: [f64; 3], b: [f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
        for &i in &tips {
            let v = model.v_template[i as usize];
            let distal = [Finger::Thumb, Finger::Index, Finger::Middle]
                .iter()
                .any(|f| d(v, j[f.joints()[2]]) < d(v, j[f.joints()[1]]));
            assert!(distal, "tip vertex {i} is not on a last phalanx");
        }
    }
}
