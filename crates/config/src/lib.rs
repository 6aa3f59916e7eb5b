//! Experiment configuration for tpgp-rs.
//!
//! One [`Config`] holds every hyper-parameter the paper states (and the protocol choices
//! this project adds, see docs/protocol.md), grouped by the crate that uses it. Parsing is strict: an unknown key
//! is an error, not a silently ignored typo, and every value is range-checked with an
//! error that names its key (`planner.lr`). Missing keys take the paper's values, so an
//! ablation config only writes what it changes.
//!
//! All lengths are metres, angles degrees where the name says `_deg`, otherwise radians.
//!
//! ```
//! let cfg = tpgp_config::Config::from_toml_str("[planner]\nframes = 20\n", "inline").unwrap();
//! assert_eq!(cfg.planner.frames, 20);
//! assert_eq!(cfg.planner.sigma, 10.0); // the paper's value
//! assert!(tpgp_config::Config::from_toml_str("[planner]\nframes = 1\n", "inline").is_err());
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// A configuration error, naming the file and (for bad values) the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config {path}: `{key}` {message}")]
    Invalid {
        path: PathBuf,
        key: String,
        message: String,
    },
}

/// Everything an experiment needs to be reproduced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Seed of every random draw (noise, sampling, initialisation, shuffling).
    pub seed: u64,
    /// `cpu`, `cuda` or `cuda:N`.
    pub device: String,
    pub planner: PlannerConfig,
    pub jto: JtoConfig,
    pub hposer: HposerConfig,
    pub metrics: MetricsConfig,
    pub sim: SimConfig,
    pub data: DataConfig,
    pub grid: GridConfig,
    pub synth: SynthConfig,
    pub chomp: ChompConfig,
    pub cem: CemConfig,
    /// RefineNet's training (ours: a reimplementation of GrabNet's refiner); left out of
    /// the written config while it is the default, so that runs recorded before it
    /// existed still resume.
    #[serde(skip_serializing_if = "RefinenetConfig::is_default")]
    pub refinenet: RefinenetConfig,
    /// GraspTTA's ContactNet and test-time adaptation (ours: a reimplementation); left
    /// out of the written config while it is the default, as `refinenet` is.
    #[serde(skip_serializing_if = "GraspttaConfig::is_default")]
    pub grasptta: GraspttaConfig,
    /// ContactOpt's DeepContact and grasp optimisation (ours: a reimplementation); left
    /// out of the written config while it is the default, as `refinenet` is.
    #[serde(skip_serializing_if = "ContactoptConfig::is_default")]
    pub contactopt: ContactoptConfig,
    /// GOAL's motion network MNet, its hand part (ours: a reimplementation); left out of
    /// the written config while it is the default, as `refinenet` is.
    #[serde(skip_serializing_if = "GoalConfig::is_default")]
    pub goal: GoalConfig,
    /// TOCH's correspondence-field denoiser and its fitting (ours: a reimplementation);
    /// left out of the written config while it is the default, as `refinenet` is.
    #[serde(skip_serializing_if = "TochConfig::is_default")]
    pub toch: TochConfig,
}

/// TPGP trajectory optimisation (paper Sec. III-B, IV-A).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// T: the trajectory has T + 1 poses, x_i = i / T.
    pub frames: usize,
    /// σ of the mapping function F (Eq. 1).
    pub sigma: f64,
    /// F's accelerating term: the paper's x^(1/σ) or its smooth counterpart.
    pub accel_term: AccelTerm,
    /// (γ0, γ1): weights of the penetration and palm-direction costs (Eq. 6).
    pub gamma: [f64; 2],
    /// C_dir penalises palm normals further than this from the target's; ε = cos(angle).
    pub palm_max_angle_deg: f64,
    /// Adam learning rate.
    pub lr: f64,
    /// Maximum optimisation steps.
    pub max_iters: usize,
    /// Stop when the cost decreases by less than this in one step.
    pub early_stop: f64,
    /// Interpolate in HPoser's latent space (true) or in θp directly (the "w/o HPoser" ablation).
    pub use_hposer: bool,
    /// Initial value of every a and l (the paper does not say): −4 gives S ≈ 0.018, a
    /// start near the linear path. Larger values make the x^(1/σ) term, whose slope is
    /// unbounded at x = 0, jump in the first frames (−2 raised SE fivefold over −4);
    /// at −6 the first cost decrease is below the early-stop threshold and the
    /// variant without JTO stops at once.
    pub init_logit: f64,
    /// Initial value of every a (the accelerating term) where it differs from
    /// `init_logit` (ours, not in the paper). With the paper's root term, whose slope is
    /// unbounded at x = 0, −8 (S ≈ 3·10⁻⁴) halved the mean SE on the validation split;
    /// with the default ease-out term it is not needed. Absent (the default):
    /// `init_logit`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_logit_accel: Option<f64>,
    /// With HPoser: add back the prior's round-trip error at the start and the input
    /// target, linearly in time, so that the trajectory starts exactly at the start and
    /// (without JTO) ends exactly at the target, not at its reconstruction D(E(θp)) as
    /// Eq. 5 has it (ours; chosen on the validation split, where decoding the target
    /// cost 13 GSR points). False: Eq. 5.
    pub exact_ends: bool,
    /// Clearance of the path (ours, not in the paper; 0: the paper's C_ptr): in C_ptr of
    /// the frames before the target, a vertex counts as penetrating once it is within
    /// this distance of the surface (metres), the margin shrinking linearly to 0 over the
    /// last `clearance_ramp` of the approach. Contact that comes before the hand arrives
    /// pushes the object in the lift test; the paper's C_ptr costs nothing until a
    /// vertex is inside.
    #[serde(skip_serializing_if = "is_zero")]
    pub clearance: f64,
    /// The fraction of the approach (in normalised time) over which the clearance
    /// margin shrinks to 0 at the target.
    pub clearance_ramp: f64,
    /// Weight of the skeleton's penetration in C_ptr (ours, not in the paper; 0: off):
    /// points along every bone of the fingers and palm (from the wrist through each
    /// finger's joints to its tip) count their depth inside the object less
    /// `skeleton_margin`, added to the vertices' C_ptr in every frame and in JTO's
    /// C_grasp. A finger can cross a wall thinner than itself with no vertex deeper than
    /// half the wall (a bowl's, a mug's); its bones cannot.
    #[serde(skip_serializing_if = "is_zero")]
    pub skeleton: f64,
    /// How far a bone point may be from the surface before it counts (metres): positive
    /// counts a bone within this distance of the surface, i.e. the finger's flesh that
    /// deep inside it.
    #[serde(skip_serializing_if = "is_zero")]
    pub skeleton_margin: f64,
    /// When the wrist arrives (ours; 1, the default: with everything else): the wrist's
    /// translation and rotation follow their own F at normalised time x / this, so the
    /// hand stands at the target from then on while the fingers finish closing.
    pub wrist_arrival: f64,
    /// After JTO (ours; 0: off): each finger of the refined target opened by the least
    /// angle that leaves none of its vertices deeper than this inside the object
    /// (metres), the change ramped into the trajectory.
    #[serde(skip_serializing_if = "is_zero")]
    pub back_off: f64,
    /// Weight of a smoothness term in C_traj (ours, not in the paper; 0: off): the mean
    /// third difference of the joints, in metres per (approach duration)³.
    #[serde(skip_serializing_if = "is_zero")]
    pub smoothness: f64,
    /// Pre-shaping (ours, not in the paper; 0: off, the paper's): on the way in the
    /// fingers open this far past the target (degrees about each joint's flexion axis),
    /// most at 80 % of the approach, and close onto it by the end, as the benchmark's
    /// ground-truth reach does (`data.preshape_open_deg`). 20 by default, chosen on the
    /// validation split (knock-overs from 30 to 17 %).
    pub preshape_open_deg: f64,
    /// When the pre-shaping opens and closes, in normalised time `[r, p]`: the fingers
    /// start to open at r, are fully open at p and closed onto the target at 1
    /// (minimum-jerk in each part; `0 ≤ r < p < 1`). The closing's jerk grows as
    /// 1 / (1 − p)³.
    pub preshape_knots: [f64; 2],
    /// With HPoser (ours, not in the paper; 0: off): the decoded fingers' path θp(x) is
    /// replaced by its least-squares fit with a polynomial of this degree in time that
    /// keeps both ends, removing the decoder's curvature along the latent path (≥ 2).
    /// 5 by default, chosen on the validation split (SE a third lower, GSR unchanged).
    pub finger_path_degree: usize,
    /// When the decoded fingers close along the way with HPoser ([`FingerTiming`]).
    #[serde(default, skip_serializing_if = "FingerTiming::is_decoded")]
    pub finger_timing: FingerTiming,
    /// What the wrist rotation turns about along the way ([`RotationCentre`]); the
    /// ends are the same either way. The palm by default, chosen on the validation
    /// split with `approach_bend`.
    pub rotation_centre: RotationCentre,
    /// Bend of the translation's path (ours, not in the paper; 0: the paper's
    /// straight line): the quadratic Bézier curve from the start to the target through a
    /// point this many reach lengths beyond the target against its palm normal, so that
    /// the hand comes in palm first, along the approach direction a grasp planner's
    /// pre-grasp offset gives (the benchmark's reach uses 0.5 of the object's outward
    /// direction). Each translation coordinate keeps its own F(x). 0.5 by default (with
    /// [`RotationCentre::Palm`]), chosen on the validation split.
    pub approach_bend: f64,
    /// More approach bends to plan from (ours, not in the paper; empty: one plan):
    /// TPGP's variants plan each problem once per bend (`approach_bend` first, then
    /// these) and keep, per sample, the plan whose approach frames (0..T−1) penetrate
    /// the object least (the paper's C_ptr, without the clearance margin; ties keep the
    /// earlier bend). The baselines plan once.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra_bends: Vec<f64>,
    /// How a bend is chosen among `approach_bend` and `extra_bends` ([`BendChoice`]).
    #[serde(default, skip_serializing_if = "BendChoice::is_planned")]
    pub bend_choice: BendChoice,
    /// Where along time F is evaluated ([`TimeBase`]); pre-shaping and the clearance
    /// stay on x_i.
    pub time_base: TimeBase,
    /// Frames of the closing segment of the methods that plan to a pre-grasp and then
    /// close onto a grasp refined from it (`tpgp-refinenet-close`, ours): poses added
    /// after the plan, on a minimum-jerk profile. Unused by every other method.
    #[serde(
        default = "default_close_frames",
        skip_serializing_if = "is_default_close"
    )]
    pub close_frames: usize,
}

fn default_close_frames() -> usize {
    5
}

fn is_default_close(k: &usize) -> bool {
    *k == default_close_frames()
}

fn one() -> f64 {
    1.0
}

fn is_one(x: &f64) -> bool {
    *x == 1.0
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// The accelerating (front-loading) term of the mapping function F (Eq. 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AccelTerm {
    /// x^(1/σ), the paper's: its slope is unbounded at x = 0, so any weight on it
    /// jolts the first frames.
    Root,
    /// 1 − (1 − x)^σ (ours): the decelerating term x^σ mirrored in time — as
    /// front-loaded, its slope σ at x = 0, its third derivative bounded.
    EaseOut,
}

/// The point the wrist rotation of TPGP's trajectory turns about, whose position the
/// mapping function interpolates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RotationCentre {
    /// The paper's: θt, the root joint's translation, is interpolated and the hand turns
    /// about the wrist, so the fingers, 10–18 cm out, swing sideways while the wrist
    /// still turns near the object.
    Wrist,
    /// Ours: the palm centre's position is interpolated and the hand turns about it
    /// (θt = P − R(θg)·(c − j₀), c the rest palm centre, j₀ the wrist), as a person's
    /// reach transports the palm.
    Palm,
}

/// How TPGP picks its approach bend per sample when `planner.extra_bends` gives more
/// than one (ours).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BendChoice {
    /// Plan under every bend and keep the plan whose approach penetrates least (the
    /// planning time times the number of bends).
    #[default]
    Planned,
    /// Rank the bends by their initial paths' approach penetration (before any
    /// optimisation step) and plan under the best one only.
    Initial,
}

impl BendChoice {
    fn is_planned(&self) -> bool {
        *self == BendChoice::Planned
    }
}

/// How far the fingers have closed at each frame of a trajectory planned through HPoser
/// (ours).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FingerTiming {
    /// As decoded: the decoder's image of the latent path, whose fingers close ahead of
    /// the latent code's own progress (the paper's).
    #[default]
    Decoded,
    /// Each frame's decoded θp moved along the chord between the path's two ends until
    /// its progress along that chord equals the latent code's progress along its own:
    /// the decoder keeps the shape of the finger path, the latent clocks its timing.
    Latent,
}

impl FingerTiming {
    fn is_decoded(&self) -> bool {
        *self == FingerTiming::Decoded
    }
}

/// The times the mapping function F is evaluated at along TPGP's trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeBase {
    /// The paper's x_i = i / T: near the straight line's start (S ≈ 0) the hand moves at
    /// constant speed and stops at the target at full speed.
    Uniform,
    /// Ours: F evaluated at s(x_i) = 10x³ − 15x⁴ + 6x⁵, the minimum-jerk progress of a
    /// person's reach, so the hand leaves the start and arrives at the target at rest.
    MinJerk,
    /// Ours: F evaluated at s(x_i) = 1 − (1 − x_i)², so the hand leaves at twice the
    /// mean speed and slows down evenly to rest at the target (no jerk of its own).
    EaseOut,
}

/// Joint target optimisation (Eq. 7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JtoConfig {
    pub enabled: bool,
    /// (ω0, ω1, ω2): penetration, attraction, stay-close weights.
    pub omega: [f64; 3],
    /// N: the target is refined in the first N iterations only.
    pub iters: usize,
    /// Which vertices C_att pulls onto the surface (default: the palmar side of the
    /// thumb, index and middle finger).
    pub attraction: AttractionSet,
    /// Adam's step on the target's translation θt as a fraction of the shared
    /// `planner.lr` (ours, 0.1 by default: up to 2 mm a step; 1 is the paper's one
    /// learning rate for everything, which on a translation in metres is up to 2 cm a
    /// step and moved the refined palm a median 3.1 cm from a target 1.6 cm off the
    /// ground truth; chosen on the validation split, docs/results.md).
    pub translation_step: f64,
    /// Ours: the same for the target's global orientation θg (1 = the paper's); with a
    /// small value JTO leaves the wrist's orientation where the input had it.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub orient_step: f64,
    /// Where the stay-close term ‖P − P̂‖ is measured ([`StaySpace`]).
    pub stay_space: StaySpace,
    /// ω_obj (ours, not in the paper): the weight of C_obj, the depth of the object's
    /// surface points inside the hand, added to C_grasp — the object-side penetration
    /// test that sees thin walls (bowls, mugs, plates), which C_ptr on the hand's
    /// vertices alone lets fingers cross. 0: the paper's C_grasp.
    pub object_penetration: f64,
    /// Ours (0: off, the paper's C_att): only the attraction vertices within this
    /// distance of the object's surface at the input target are pulled onto it
    /// (metres) — the contacts the input grasp itself makes — so that JTO refines a
    /// fingertip grasp's contacts instead of pressing all of each finger's palmar side
    /// onto the object. TPGP's own JTO only (not JTO alone or CHOMP's). Measured on
    /// the validation split and not chosen: the grip this PD hand gets comes from the
    /// vertices pressed in (docs/results.md).
    #[serde(skip_serializing_if = "is_zero")]
    pub attraction_within: f64,
    /// Ours (false: the paper's P̂ in the planning space): with HPoser and exact ends,
    /// JTO also refines the target's round-trip residual θp − D(E(θp)) — the fingers in
    /// θp, each joint, where the latent code moves them only along the decoder's
    /// directions — its change counted in the stay term with the latent code's.
    /// Measured on the validation split and not chosen (docs/results.md).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub refine_residual: bool,
}

/// Where JTO's stay-close term ‖P − P̂‖ (Eq. 7) measures the refined target's distance
/// from the input one. The two differ only with HPoser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StaySpace {
    /// The paper's P: the planning space — with HPoser θt, θg and the latent Z, whose
    /// units are not radians (a unit of Z can move many joints a long way).
    Planning,
    /// Ours: the hand parameters (θt, θg, θp with θp decoded), the same units with and
    /// without HPoser, so ω2 weighs the same distance in both.
    Pose,
}

/// The vertex set of JTO's attraction term C_att (Eq. 7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AttractionSet {
    /// The palmar side of the thumb, index and middle finger, the default: the surface
    /// that closes on an object (vertices whose rest normal is within 60° of their
    /// link's flexion direction; `mano::HandModel::palmar_vertices`). Chosen on the
    /// validation split (README, "JTO's attraction set").
    Palmar,
    /// Every vertex of those fingers, the back included (the paper's words read
    /// literally; the default of the previous build: the back pulls the front inside).
    Fingers,
    /// The last phalanx of each of those fingers (earlier builds: its refined grasps
    /// barely penetrate but slip under the PD lift test).
    Tips,
    /// The palmar side of their last phalanges: the finger pads, like GraspTTA's
    /// fingertip contact regions.
    Pads,
    /// Ours: the palmar side of all five fingers — the ring and little finger close on
    /// an object too in a power grasp.
    Five,
}

/// RefineNet (GrabNet, Taheri et al. 2020), reimplemented: an MLP on the hand vertices'
/// signed distances to the object and the hand's 16 rotations (6-D) and translation,
/// adding an update to them `iters` times; trained on the train split's ground-truth
/// grasps perturbed with the benchmark's own noise model (`[data]`), drawn afresh each
/// epoch. GrabNet's sizes, losses and optimiser unless stated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefinenetConfig {
    /// Width of each residual block's output (GrabNet 512).
    pub hidden: usize,
    /// Width inside each residual block (GrabNet 256).
    pub neurons: usize,
    /// Refinement iterations, each recomputing the distances (GrabNet 3).
    pub iters: usize,
    pub dropout: f64,
    pub lr: f64,
    /// Adam's L2 weight decay, added to the gradient as PyTorch's Adam does (GrabNet 5e-4).
    pub weight_decay: f64,
    /// GrabNet trains at 256; 64 here, for a 2-core CPU.
    pub batch_size: usize,
    /// Perturbed copies of each training grasp per epoch (ContactOpt's 16), each drawn
    /// afresh every epoch.
    pub perturbations: usize,
    pub epochs: usize,
    /// Train for at least this many optimiser steps (epochs are added on a small train
    /// split).
    pub min_steps: usize,
    /// Weights of GrabNet's three losses: the per-vertex |distance| to the object against
    /// the ground truth's (35), the vertices' L1 (20), the mesh edges' lengths' L1 (10).
    pub distance_weight: f64,
    pub vertex_weight: f64,
    pub edge_weight: f64,
}

impl Default for RefinenetConfig {
    fn default() -> Self {
        Self {
            hidden: 512,
            neurons: 256,
            iters: 3,
            dropout: 0.3,
            lr: 5e-4,
            weight_decay: 5e-4,
            batch_size: 64,
            perturbations: 16,
            epochs: 10,
            min_steps: 1500,
            distance_weight: 35.0,
            vertex_weight: 20.0,
            edge_weight: 10.0,
        }
    }
}

impl RefinenetConfig {
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// GraspTTA (Jiang et al. 2021), reimplemented: ContactNet, which predicts the contact
/// map a grasp should make on the object's surface points from those points and the
/// current hand, and the test-time adaptation that moves the hand towards it
/// (1 · contact + 1 · consistency + 7 · penetration, SGD with momentum).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GraspttaConfig {
    /// Surface points sampled on each object (GraspTTA 3000; fewer here, for a 2-core
    /// CPU). The sums over points of the consistency and penetration terms are scaled
    /// by 3000 / points, so that their weights mean what GraspTTA's mean.
    pub points: usize,
    /// Width of PointNet's global feature (GraspTTA 1024).
    pub global: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub batch_size: usize,
    /// Perturbed copies of each training grasp per epoch, each drawn afresh.
    pub perturbations: usize,
    pub epochs: usize,
    /// Train for at least this many optimiser steps.
    pub min_steps: usize,
    /// Test-time adaptation: SGD steps (GraspTTA 300), learning rate (6.25e-6) and
    /// momentum (0.8).
    pub tta_iters: usize,
    pub tta_lr: f64,
    pub tta_momentum: f64,
    /// The weights of the contact, consistency and penetration terms (GraspTTA 1, 1, 7).
    pub weights: [f64; 3],
}

impl Default for GraspttaConfig {
    fn default() -> Self {
        Self {
            points: 1024,
            global: 256,
            lr: 1e-3,
            weight_decay: 0.0,
            batch_size: 32,
            perturbations: 8,
            epochs: 10,
            min_steps: 1500,
            tta_iters: 300,
            tta_lr: 6.25e-6,
            tta_momentum: 0.8,
            weights: [1.0, 1.0, 7.0],
        }
    }
}

impl GraspttaConfig {
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// ContactOpt (Grady et al. 2021), reimplemented: DeepContact, a PointNet++ that
/// predicts the contact a grasp should make on the hand's vertices and the object's
/// surface points (10 bins), and the optimisation of the hand (Adam with AMSGrad on
/// 15 pose PCA coefficients, the global rotation and the translation, from random
/// restarts) towards that contact under ContactOpt's capsule contact model, with its
/// asymmetric contact loss and 600 · penetration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContactoptConfig {
    /// Surface points sampled on each object (ContactOpt 2048; fewer here, for a
    /// 2-core CPU).
    pub points: usize,
    /// The first layer's width; every layer of PointNet++ scales with it (ContactOpt
    /// 64, its global feature 16 × this).
    pub width: usize,
    /// The most neighbours a set-abstraction centre pools (ContactOpt 64).
    pub neighbours: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub batch_size: usize,
    /// Perturbed copies of each training grasp per epoch, each drawn afresh
    /// (ContactOpt 16, drawn once).
    pub perturbations: usize,
    pub epochs: usize,
    /// Train for at least this many optimiser steps.
    pub min_steps: usize,
    /// The optimisation: Adam (AMSGrad) steps (ContactOpt 250) and rate (0.01).
    pub opt_iters: usize,
    pub opt_lr: f64,
    /// Random restarts, each from the input with its rotation turned by
    /// N(0, `restart_rot_deg`) Euler angles and its translation moved by
    /// N(0, `restart_transl`) metres; the restart with the lowest final loss wins
    /// (ContactOpt 8, 5°, 4 cm).
    pub restarts: usize,
    pub restart_rot_deg: f64,
    pub restart_transl: f64,
    /// The hand contact's weight beside the object's 1 (ContactOpt 2).
    pub hand_weight: f64,
    /// Missing contact costs 1 + this times extra contact (ContactOpt 2).
    pub asymmetry: f64,
    /// The penetration term's weight (ContactOpt 600).
    pub penetration_weight: f64,
}

impl Default for ContactoptConfig {
    fn default() -> Self {
        Self {
            points: 1024,
            width: 32,
            neighbours: 32,
            lr: 1e-3,
            weight_decay: 0.0,
            batch_size: 16,
            perturbations: 16,
            epochs: 4,
            min_steps: 0,
            opt_iters: 250,
            opt_lr: 0.01,
            restarts: 8,
            restart_rot_deg: 5.0,
            restart_transl: 0.04,
            hand_weight: 2.0,
            asymmetry: 2.0,
            penetration_weight: 600.0,
        }
    }
}

impl ContactoptConfig {
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// GOAL (Taheri et al. 2022), its motion network MNet on the hand alone, reimplemented:
/// from the last `past` frames (the 16 rotations in the 6-D form and the translation),
/// the current frame's sampled vertices, their velocity and their offsets to the goal
/// grasp's, and the object seen from `basis` points around the hand (each point's offset
/// to the nearest surface), four residual blocks predict the next `future` frames'
/// rotations (as offsets of the current ones), translations, vertices and offsets to
/// the goal; rolled out from the start, then (as GOAL's MNetOpt does once the hand is
/// within `reach` of the goal) the hand moves straight to the goal at the network's own
/// speed and stays there. Trained on the train split's ground-truth approaches with
/// GOAL's losses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GoalConfig {
    /// Frames of history the network sees (GOAL 5) and frames it predicts (GOAL 10).
    pub past: usize,
    pub future: usize,
    /// Hand vertices it sees and predicts, evenly spaced over the mesh (GOAL 99 of the
    /// right hand).
    pub vertices: usize,
    /// Basis points around the hand (turning with it) and their ball's radius (metres).
    pub basis: usize,
    pub basis_radius: f64,
    /// Width of the residual blocks' outputs (GOAL 2048; less here, for a 2-core CPU)
    /// and inside them (GOAL 256).
    pub hidden: usize,
    pub neurons: usize,
    pub dropout: f64,
    pub lr: f64,
    pub weight_decay: f64,
    pub batch_size: usize,
    /// Windows drawn from each training approach per epoch, afresh every epoch.
    pub perturbations: usize,
    pub epochs: usize,
    /// Train for at least this many optimiser steps.
    pub min_steps: usize,
    /// GOAL's loss weights: the posed vertices' L1 (10), the predicted vertices' L1
    /// (13), both again near the goal (7), the rotation matrices' L2 (10), the
    /// translation's L1 (5), the offsets to the goal's L1 (10).
    pub vertex_weight: f64,
    pub xyz_weight: f64,
    pub near_weight: f64,
    pub pose_weight: f64,
    pub transl_weight: f64,
    pub goal_weight: f64,
    /// Within this distance of the goal (its nearest vertex, metres) the hand goes
    /// straight to it (GOAL's MNetOpt: 0.1).
    pub reach: f64,
}

impl Default for GoalConfig {
    fn default() -> Self {
        Self {
            past: 5,
            future: 10,
            vertices: 99,
            basis: 128,
            basis_radius: 0.15,
            hidden: 512,
            neurons: 256,
            dropout: 0.3,
            lr: 1e-4,
            weight_decay: 0.0,
            batch_size: 32,
            perturbations: 8,
            epochs: 40,
            min_steps: 0,
            vertex_weight: 10.0,
            xyz_weight: 13.0,
            near_weight: 7.0,
            pose_weight: 10.0,
            transl_weight: 5.0,
            goal_weight: 10.0,
            reach: 0.1,
        }
    }
}

/// TOCH (Zhou et al. 2022), reimplemented: each frame's object surface points carry an
/// object-to-hand correspondence (whether a ray along the object's normal meets the hand
/// within `threshold`, the hand point it meets on the hand at rest, the signed distance),
/// a spatio-temporal PointNet with bidirectional GRUs over time denoises that field of
/// the input motion, and the motion is fitted to the denoised correspondences (a coarse
/// stage on the wrist, then every parameter with temporal-smoothness and pose terms).
/// The input motion is the straight line from the start to the input target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TochConfig {
    /// Frames of a training window (TOCH 30): the ground-truth approaches are retimed to
    /// it; the default is `planner.frames` + 1, the length of a planned motion.
    pub window: usize,
    /// Object surface points per frame the encoder sees and the decoder predicts at
    /// (TOCH 2000 each), drawn from `pool` surface points of each object (TOCH 8000).
    pub points: usize,
    pub decoder_points: usize,
    pub pool: usize,
    /// Channels of the first PointNet block; the others are 2, 4 and 8 times it and the
    /// GRUs 8 and 4 times it (TOCH 32, 256, 128).
    pub width: usize,
    /// The latent code per frame (TOCH 64).
    pub latent: usize,
    /// A correspondence farther than this is none (metres; TOCH 0.1).
    pub threshold: f64,
    /// The canonical hand points are the rest hand less its centroid in units of this
    /// many metres (it sets how much the hand points' MSE weighs against the mask's BCE).
    pub canonical_scale: f64,
    pub lr: f64,
    pub weight_decay: f64,
    pub batch_size: usize,
    /// Noisy copies of each training approach per epoch, afresh every epoch.
    pub perturbations: usize,
    pub epochs: usize,
    pub min_steps: usize,
    /// TOCH's loss: BCE on the mask (positive weight 6) + 20 · MSE of the hand points
    /// + 5 · weighted MSE of the distances.
    pub pos_weight: f64,
    pub corr_weight: f64,
    pub dist_weight: f64,
    /// The fitting: Adam steps and rates of the coarse (wrist) and fine (all parameters)
    /// stages, the fine rate halved halfway (TOCH 100 at 0.1 and 2000 at 0.1 halved
    /// after 1000, from a random start; ours start from the input motion).
    pub coarse_iters: usize,
    pub coarse_lr: f64,
    pub fine_iters: usize,
    pub fine_lr: f64,
    /// The fitting's weights (TOCH's): correspondence 20, finger-pose smoothness 0.05,
    /// joint acceleration 1, finger-pose prior 1e-4.
    pub fit_corr_weight: f64,
    pub smooth_weight: f64,
    pub accel_weight: f64,
    pub prior_weight: f64,
}

impl Default for TochConfig {
    fn default() -> Self {
        Self {
            window: 41,
            points: 128,
            decoder_points: 128,
            pool: 1024,
            width: 8,
            latent: 64,
            threshold: 0.1,
            canonical_scale: 1.0,
            lr: 2e-3,
            weight_decay: 0.0,
            batch_size: 8,
            perturbations: 2,
            epochs: 12,
            min_steps: 0,
            pos_weight: 6.0,
            corr_weight: 20.0,
            dist_weight: 5.0,
            coarse_iters: 50,
            coarse_lr: 0.005,
            fine_iters: 150,
            fine_lr: 0.002,
            fit_corr_weight: 20.0,
            smooth_weight: 0.05,
            accel_weight: 1.0,
            prior_weight: 1e-4,
        }
    }
}

impl TochConfig {
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

impl GoalConfig {
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// HPoser, the VAE hand-pose prior (VPoser v2 style).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HposerConfig {
    /// Dimension of the latent code Z.
    pub dim_z: usize,
    pub hidden: usize,
    pub dropout: f64,
    pub lr: f64,
    pub batch_size: usize,
    pub epochs: usize,
    pub kl_weight: f64,
    /// Weight of the L1 error of hand vertices (metres) through the hand layer.
    pub vertex_l1_weight: f64,
    pub geodesic_weight: f64,
    pub joint_l1_weight: f64,
    /// The geodesic and joint terms are used for epochs `< extra_terms_until_epoch`
    /// (VPoser's schedule); absent: in every epoch — the default, because the vertex L1
    /// alone barely sees a distal joint's twist or sideways bend, which the decoder then
    /// gets wrong (measured: README, HPoser).
    pub extra_terms_until_epoch: Option<usize>,
    /// Train for at least this many optimiser steps, adding epochs when the corpus is
    /// small. The paper's 6 epochs at batch 128 over GRAB are ≈ 75 000 steps; over the
    /// synthetic corpus (≈ 2 900 poses) they would be ≈ 130.
    pub min_steps: usize,
    /// Fraction of the pose corpus held out for validation.
    pub val_fraction: f64,
    /// The hidden layers' nonlinearity.
    pub activation: Activation,
}

/// The synthetic benchmark's HPoser corpus: 21 finger poses per plausible grasp of
/// the train and validation objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CorpusKind {
    /// The grasp scaled from the flat hand by the minimum-jerk weights of a reach's
    /// second half: copies of one pose along a line through θp = 0.
    Scaled,
    /// The fingers of a reach's second half to the grasp: relaxed fingers drawn as a
    /// start's are, opened past the grasp, closed onto it, clamped into the joint
    /// ranges (`motion::Reach::preshaping`).
    Reach,
}

/// HPoser's hidden nonlinearity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// VPoser's LeakyReLU (slope 0.01): the decoder is piecewise linear in Z, so a
    /// straight latent path bends at every unit it switches, frame to frame.
    LeakyRelu,
    /// SiLU, x·sigmoid(x): smooth, so the decoded path is too.
    Silu,
}

/// Metrics (paper Sec. IV-C).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricsConfig {
    /// Voxel edge for TPV / GPV, metres.
    pub voxel_size: f64,
    /// A hand vertex this close to the object (or inside) counts as contact, metres.
    pub contact_tolerance: f64,
    /// Frame rate used for the smooth error when the data does not give one.
    pub fps: f64,
}

/// Physics evaluation (GSR lift test, SD hold test).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Physics step, seconds.
    pub dt: f64,
    /// GraspTTA's simulation-displacement setting: this many steps.
    pub sd_steps: usize,
    /// The longer SD hold we report beside it, seconds.
    pub sd_hold_s: f64,
    /// Object mass in the SD test, kg (GraspTTA's 1 kg).
    pub object_mass: f64,
    /// The lift test's object density, kg/m³: its mass is this × the mesh's volume
    /// (1000, water's: the default procedural markers weigh 22–48 g, its cans 0.23–0.63
    /// kg; a fixed 1 kg made thin objects some 30 times too heavy to pinch). 0:
    /// `object_mass`.
    pub lift_density: f64,
    /// The most an object weighs in the lift test, kg (the earlier fixed mass): solid
    /// water makes a large box or a pitcher heavier than the real, mostly hollow one.
    pub lift_max_mass: f64,
    pub friction: f64,
    pub restitution: f64,
    /// The lift after closing, metres.
    pub lift_height: f64,
    /// Success: the object ends at least this far above its rest pose, metres.
    pub success_height: f64,
    /// How long the lifted object must be held, seconds.
    pub hold_s: f64,
    /// Before lifting, every finger joint closes this many degrees past its target,
    /// about its flexion axis (the grip: with the PD drive the motors then press with
    /// about `finger_stiffness` × this angle).
    pub squeeze_deg: f64,
    /// Duration of the closing motion, seconds.
    pub close_s: f64,
    /// Duration of the lift, seconds.
    pub lift_s: f64,
    /// The lift test's "knocked over": during the approach the corners of the object's
    /// bounding box moved more than this on average, metres. (A lying marker that rolls
    /// in place is not knocked over; a can tipped 30° or pushed 3 cm is.)
    pub knock_over_shift: f64,
    /// Continuous collision detection on the object's body (rapier's CCD). Off: the
    /// world has no CCD at all (rapier would still sweep the fast finger links against
    /// the table, which they never touch). The object moves at most a few millimetres
    /// per step here; on the default benchmark's 1398 ground-truth and noisy-target lift
    /// tests, switching the sweeps off changed 1 outcome and saved a quarter of the time.
    pub object_ccd: bool,
    /// The most vertices a convex piece of the object's collision shape keeps; 0 (the
    /// default) keeps the exact hulls. A piece with more (a smooth convex object is one
    /// hull of up to all its mesh's 3000 vertices) keeps only its support points in
    /// evenly spread directions, a subset of its own vertices (`sim::shapes::reduce_hull`:
    /// within 0.35 mm of the exact hull on a 4 cm ball at 512). Faster — rapier visits
    /// every vertex of a hull for each support point and bounding box — but not the same
    /// judge: at 512, 5 % of the default benchmark's validation episodes change outcome
    /// (both ways) and 4 % of its ground-truth grasps, accepted under exact hulls, drop
    /// (docs/protocol.md, "Metrics and physics").
    pub hull_vertices: usize,
    /// The object settles on the table for this long before the approach, seconds.
    pub settle_s: f64,
    pub table_friction: f64,
    /// How the lift test drives the hand's finger links.
    pub hand: HandDrive,
    /// PD drive: flexion stiffness of a finger joint, N·m/rad (the torque per radian it
    /// is away from its planned angle).
    pub finger_stiffness: f64,
    /// PD drive: stiffness about the abduction and twist axes, N·m/rad (anatomically
    /// the stiffer directions).
    pub finger_lateral_stiffness: f64,
    /// PD drive: joint damping, N·m·s/rad.
    pub finger_damping: f64,
    /// PD drive: the most torque a finger joint's motor applies per axis, N·m.
    pub finger_max_torque: f64,
    /// PD drive: density of the hand's link hulls, kg/m³ (their masses).
    pub hand_density: f64,
    /// PD drive: rotational inertia added to each finger link, kg·m² (a motor's
    /// reflected inertia, MuJoCo's "armature"): it makes the motor a spring on a real
    /// inertia instead of a velocity servo on a few grams, so grip forces reach the object.
    pub finger_armature: f64,
    /// PD drive: mass added to each finger link at its joint, kg. It carries no inertia
    /// about the joint; it stands for the stiff chain back to the arm, which the iterative
    /// solver does not see within its iterations (gram-scale links holding a 1 kg object
    /// let the object fall through the joints' constraints).
    pub finger_link_mass: f64,
}

/// How the lift test moves the hand (docs/protocol.md, "Metrics and physics").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HandDrive {
    /// The wrist follows the trajectory as a kinematic body; every finger link is a
    /// dynamic body on a spherical joint whose motors pull it toward the planned joint
    /// rotation with bounded torque, so fingers yield to the object.
    Pd,
    /// Every link follows the trajectory exactly (infinite force: penetration, not the
    /// motors, makes the grip); the protocol before the PD drive, kept for comparison.
    Kinematic,
}

/// Benchmark construction (start poses, noise on targets).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DataConfig {
    pub fps: f64,
    /// Start pose: its palm centre this far (metres, [lo, hi], drawn uniformly) from the
    /// grasp's, outward from the object and above the table.
    pub start_distance: [f64; 2],
    /// Start pose: its wrist turned this far (degrees, [lo, hi]) from the grasp's, about
    /// a random axis.
    pub start_rotation_deg: [f64; 2],
    /// Start pose: relaxed fingers, each finger joint flexed by a draw from this range
    /// (degrees).
    pub start_flexion_deg: [f64; 2],
    /// Ground-truth reach: the hand opens past the grasp, every finger joint extended by
    /// this angle (degrees), by 80 % of the reach, then closes onto the grasp (a
    /// person's maximum grip aperture before contact).
    pub preshape_open_deg: f64,
    /// Standard deviation of noise on the target's global orientation, radians.
    pub noise_global_orient: f64,
    /// Standard deviation of noise on the target's translation, metres.
    pub noise_transl: f64,
    /// Standard deviation of noise per finger-pose dof, radians.
    pub noise_hand_pose: f64,
    /// Recorded sequences (GRAB): the approach starts at the first frame with a hand
    /// keypoint within this distance of the object, metres.
    pub approach_radius: f64,
    /// Recorded sequences: the grasp is the last frame before any point of the object's
    /// bounding box has moved this far from its rest pose, metres.
    pub move_threshold: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            seed: 0,
            device: "cpu".into(),
            planner: PlannerConfig::default(),
            jto: JtoConfig::default(),
            hposer: HposerConfig::default(),
            metrics: MetricsConfig::default(),
            sim: SimConfig::default(),
            data: DataConfig::default(),
            grid: GridConfig::default(),
            synth: SynthConfig::default(),
            chomp: ChompConfig::default(),
            cem: CemConfig::default(),
            refinenet: RefinenetConfig::default(),
            grasptta: GraspttaConfig::default(),
            contactopt: ContactoptConfig::default(),
            goal: GoalConfig::default(),
            toch: TochConfig::default(),
        }
    }
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            frames: 40,
            sigma: 10.0,
            accel_term: AccelTerm::EaseOut,
            gamma: [15.0, 1.0],
            palm_max_angle_deg: 30.0,
            lr: 2e-2,
            max_iters: 200,
            early_stop: 1e-3,
            use_hposer: true,
            init_logit: -4.0,
            init_logit_accel: None,
            exact_ends: true,
            clearance: 0.02,
            clearance_ramp: 0.2,
            skeleton: 0.0,
            skeleton_margin: 0.0,
            wrist_arrival: 1.0,
            back_off: 0.0,
            smoothness: 0.0,
            preshape_open_deg: 20.0,
            preshape_knots: [0.5, 0.8],
            finger_path_degree: 5,
            finger_timing: FingerTiming::Decoded,
            rotation_centre: RotationCentre::Palm,
            approach_bend: 0.5,
            extra_bends: Vec::new(),
            bend_choice: BendChoice::Planned,
            time_base: TimeBase::Uniform,
            close_frames: default_close_frames(),
        }
    }
}

impl JtoConfig {
    /// The scales of JTO's Adam step on θt and θg: `[translation_step, orient_step]`.
    pub fn steps(&self) -> [f64; 2] {
        [self.translation_step, self.orient_step]
    }
}

impl Default for JtoConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            omega: [100.0, 20.0, 0.2],
            iters: 50,
            attraction: AttractionSet::Palmar,
            translation_step: 0.1,
            orient_step: 1.0,
            stay_space: StaySpace::Planning,
            object_penetration: 0.0,
            attraction_within: 0.0,
            refine_residual: false,
        }
    }
}

impl Default for HposerConfig {
    fn default() -> Self {
        Self {
            dim_z: 5,
            hidden: 512,
            dropout: 0.1,
            lr: 1e-4,
            batch_size: 128,
            epochs: 6,
            kl_weight: 0.005,
            vertex_l1_weight: 4.0,
            geodesic_weight: 2.0,
            joint_l1_weight: 2.0,
            extra_terms_until_epoch: None,
            min_steps: 1300,
            val_fraction: 0.1,
            activation: Activation::LeakyRelu,
        }
    }
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            voxel_size: 0.005,
            contact_tolerance: 0.005,
            fps: 30.0,
        }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            dt: 1.0 / 240.0,
            sd_steps: 35,
            sd_hold_s: 2.0,
            object_mass: 1.0,
            lift_density: 1000.0,
            lift_max_mass: 1.0,
            friction: 3.0,
            restitution: 0.0,
            lift_height: 0.20,
            success_height: 0.15,
            hold_s: 1.0,
            squeeze_deg: 20.0,
            close_s: 0.3,
            lift_s: 1.0,
            knock_over_shift: 0.03,
            object_ccd: false,
            hull_vertices: 0,
            settle_s: 0.2,
            table_friction: 0.8,
            hand: HandDrive::Pd,
            finger_stiffness: 2.0,
            finger_lateral_stiffness: 10.0,
            finger_damping: 0.05,
            finger_max_torque: 1.0,
            hand_density: 1000.0,
            finger_armature: 5e-4,
            finger_link_mass: 0.05,
        }
    }
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            fps: 30.0,
            start_distance: [0.12, 0.25],
            start_rotation_deg: [20.0, 90.0],
            start_flexion_deg: [5.0, 20.0],
            preshape_open_deg: 20.0,
            noise_global_orient: 0.05,
            noise_transl: 0.01,
            noise_hand_pose: 0.1,
            approach_radius: 0.15,
            move_threshold: 0.005,
        }
    }
}

/// The object's grid SDF that the planners and the grasp synthesiser optimise against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {
    /// Lattice cell, metres.
    pub cell: f64,
    /// Margin around the object's bounding box, metres.
    pub margin: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            cell: 0.002,
            margin: 0.03,
        }
    }
}

/// The grasp synthesiser behind the synthetic benchmark.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    /// Candidate grasps optimised per object; half power, half precision.
    pub candidates_per_object: usize,
    /// Lateral (key-pinch) candidates per object, besides those.
    pub lateral_candidates: usize,
    /// Candidates from above (elevations in `top_elevation_deg`), rolled a quarter turn
    /// apart about the object's long horizontal axis: how lying and flat objects are
    /// taken. Half power, half precision.
    pub top_candidates: usize,
    /// Elevations of the candidates from above, degrees.
    pub top_elevation_deg: [f64; 2],
    /// Precision candidates built on antipodal surface points: two points whose outward
    /// normals oppose, the thumb tip placed on one and the index tip on the other (how
    /// thin, flat and lying objects are pinched).
    pub antipodal_candidates: usize,
    /// The candidates are optimised and tested in this many rounds, each a stratified
    /// share of every kind (the j-th candidate of a kind goes to round j mod `rounds`);
    /// an object stops after the round in which it has as many accepted grasps as the
    /// benchmark keeps per object. 1: every candidate in one batch, no early stop.
    pub rounds: usize,
    /// An object with fewer accepted grasps than this after its rounds is short: it is
    /// given fresh candidate sets (see `redraws`).
    pub min_grasps: usize,
    /// What the HPoser corpus holds, per plausible grasp of the train and validation
    /// objects.
    pub corpus: CorpusKind,
    /// Fresh candidate sets (new draws of directions, rolls, jitter and antipodal
    /// pairs, from a seed derived from the run's) an object short of `min_grasps` is
    /// given, one after another, each in its rounds; it stops after the round that
    /// reaches `min_grasps`. 0: none.
    pub redraws: usize,
    /// Adam iterations of the grasp optimisation.
    pub iterations: usize,
    pub lr: f64,
    /// Approach elevations sampled from this range, degrees above the horizon.
    pub elevation_deg: [f64; 2],
    /// Initial gap between palm and surface: power and precision grasps, metres.
    pub palm_gap: [f64; 2],
    /// Cost weights: penetration, attraction, table clearance, abduction prior,
    /// thumb–finger opposition (precision grasps).
    pub weights: [f64; 5],
    /// Hand vertices must stay this far above the table top, metres.
    pub table_clearance: f64,
    /// Acceptance: deepest vertex inside the object (exact SDF), metres.
    pub max_depth: f64,
    /// Acceptance: grasp penetration volume, cm³.
    pub max_gpv_cm3: f64,
    /// Acceptance: each contact region (palm, fingertips) within this of the surface, metres.
    pub contact_distance: f64,
    /// Robot hands (`grasp_synth::robot`): each finger closes until it presses this far
    /// into the object, metres (its motors then press it on the surface).
    pub robot_press: f64,
    /// Frames of the ground-truth approach after the start pose (at `data.fps`).
    pub approach_frames: usize,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            candidates_per_object: 48,
            lateral_candidates: 16,
            top_candidates: 16,
            top_elevation_deg: [60.0, 90.0],
            antipodal_candidates: 16,
            rounds: 3,
            min_grasps: 3,
            corpus: CorpusKind::Scaled,
            redraws: 1,
            iterations: 150,
            lr: 0.05,
            elevation_deg: [0.0, 75.0],
            palm_gap: [0.005, 0.03],
            weights: [10.0, 1.0, 10.0, 0.1, 5.0],
            table_clearance: 0.003,
            max_depth: 0.005,
            max_gpv_cm3: 1.0,
            contact_distance: 0.005,
            robot_press: 0.002,
            approach_frames: 30,
        }
    }
}

/// CHOMP: covariant gradient descent on the frames, endpoints fixed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChompConfig {
    pub iterations: usize,
    /// Weight λ of the smoothness term ½‖Kξ + e‖² against the obstacle cost.
    pub smoothness: f64,
    /// Step length: the largest change of a translation (m) and of an angle (rad) per
    /// iteration; the step η⁻¹ is chosen each iteration to meet these.
    pub max_step: [f64; 2],
    /// Stop when the cost decreases by less than this.
    pub early_stop: f64,
}

impl Default for ChompConfig {
    fn default() -> Self {
        Self {
            iterations: 200,
            smoothness: 1000.0,
            max_step: [0.002, 0.02],
            early_stop: 1e-3,
        }
    }
}

/// The cross-entropy method over TPGP's timing parameters (a, l) of θ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CemConfig {
    pub population: usize,
    pub elite_fraction: f64,
    pub iterations: usize,
    /// Initial standard deviation of every (a, l) value (the mean starts at the
    /// planner's, [`PlannerConfig::initial_logits`]).
    pub init_std: f64,
    /// New mean/std = smoothing · elite statistics + (1 − smoothing) · old.
    pub smoothing: f64,
}

impl Default for CemConfig {
    fn default() -> Self {
        Self {
            population: 32,
            elite_fraction: 0.125,
            iterations: 25,
            init_std: 1.5,
            smoothing: 0.8,
        }
    }
}

impl PlannerConfig {
    /// The starting (a, l) of a problem with `dim` planning values: `dim` values of a
    /// (`init_logit_accel`, else `init_logit`), then `dim` of l (`init_logit`).
    pub fn initial_logits(&self, dim: usize) -> Vec<f64> {
        let a = self.init_logit_accel.unwrap_or(self.init_logit);
        let mut v = vec![a; dim];
        v.resize(2 * dim, self.init_logit);
        v
    }

    /// ε of C_dir: the cosine of [`Self::palm_max_angle_deg`] (√3/2 for the paper's 30°).
    pub fn palm_cos_threshold(&self) -> f64 {
        self.palm_max_angle_deg.to_radians().cos()
    }
}

impl Config {
    /// Reads and validates a TOML file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = origin.as_ref();
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        cfg.validate()
            .map_err(|(key, message)| ConfigError::Invalid {
                path: path.to_owned(),
                key,
                message,
            })?;
        Ok(cfg)
    }

    /// The configuration as TOML (every key written out).
    pub fn to_toml_string(&self) -> String {
        // Serialising plain structs of numbers, bools and strings cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every value; the error is (key, what is wrong with it).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let mut c = Checker::default();
        let d = self.device.as_str();
        let device_ok = d == "cpu"
            || d == "cuda"
            || d.strip_prefix("cuda:")
                .is_some_and(|n| n.parse::<u32>().is_ok());
        c.check("device", device_ok, || {
            format!("must be \"cpu\", \"cuda\" or \"cuda:N\", got {d:?}")
        });

        let p = &self.planner;
        c.check(
            "planner.frames",
            (2..=MAX_FRAMES).contains(&p.frames),
            || {
                format!(
                    "must be in 2..={MAX_FRAMES} (T + 1 poses from start to target), got {}",
                    p.frames
                )
            },
        );
        c.positive("planner.sigma", p.sigma);
        c.non_negative("planner.gamma[0]", p.gamma[0]);
        c.non_negative("planner.gamma[1]", p.gamma[1]);
        c.range_open(
            "planner.palm_max_angle_deg",
            p.palm_max_angle_deg,
            0.0,
            180.0,
        );
        c.positive("planner.lr", p.lr);
        c.count("planner.max_iters", p.max_iters, 1, MAX_STEPS);
        c.non_negative("planner.early_stop", p.early_stop);
        c.range_closed("planner.init_logit", p.init_logit, -20.0, 20.0);
        if let Some(a) = p.init_logit_accel {
            c.range_closed("planner.init_logit_accel", a, -20.0, 20.0);
        }
        c.range_closed("planner.clearance", p.clearance, 0.0, 0.05);
        c.non_negative("planner.smoothness", p.smoothness);
        c.non_negative("planner.skeleton", p.skeleton);
        c.non_negative("planner.skeleton_margin", p.skeleton_margin);
        c.non_negative("planner.back_off", p.back_off);
        c.check(
            "planner.wrist_arrival",
            p.wrist_arrival > 0.0 && p.wrist_arrival <= 1.0,
            || format!("must be in (0, 1], got {}", p.wrist_arrival),
        );
        // As data.preshape_open_deg: more than 60° opens fingers backwards.
        c.range_closed("planner.preshape_open_deg", p.preshape_open_deg, 0.0, 60.0);
        c.range_closed("planner.approach_bend", p.approach_bend, 0.0, 2.0);
        for (i, &b) in p.extra_bends.iter().enumerate() {
            c.range_closed(&format!("planner.extra_bends[{i}]"), b, 0.0, 2.0);
        }
        c.check(
            "planner.close_frames",
            (1..=60).contains(&p.close_frames),
            || "must be 1 to 60".into(),
        );
        c.check("planner.extra_bends", p.extra_bends.len() <= 7, || {
            format!("at most 7 extra bends, got {}", p.extra_bends.len())
        });
        let [r, k] = p.preshape_knots;
        c.check(
            "planner.preshape_knots",
            r.is_finite() && k.is_finite() && 0.0 <= r && r < k && k < 1.0,
            || format!("must be [r, p] with 0 <= r < p < 1, got [{r}, {k}]"),
        );
        c.check(
            "planner.finger_path_degree",
            p.finger_path_degree == 0
                || (p.finger_path_degree >= 2 && p.finger_path_degree <= p.frames),
            || {
                format!(
                    "must be 0 (off) or from 2 to planner.frames ({}), got {}",
                    p.frames, p.finger_path_degree
                )
            },
        );
        c.check(
            "planner.clearance_ramp",
            p.clearance_ramp > 0.0 && p.clearance_ramp <= 1.0,
            || format!("must be in (0, 1], got {}", p.clearance_ramp),
        );

        let j = &self.jto;
        for (i, w) in j.omega.iter().enumerate() {
            c.non_negative(&format!("jto.omega[{i}]"), *w);
        }
        c.non_negative("jto.object_penetration", j.object_penetration);
        c.non_negative("jto.attraction_within", j.attraction_within);
        c.check(
            "jto.translation_step",
            j.translation_step > 0.0 && j.translation_step <= 10.0,
            || format!("must be in (0, 10], got {}", j.translation_step),
        );
        c.check(
            "jto.orient_step",
            j.orient_step > 0.0 && j.orient_step <= 10.0,
            || format!("must be in (0, 10], got {}", j.orient_step),
        );

        let h = &self.hposer;
        c.check("hposer.dim_z", (1..=45).contains(&h.dim_z), || {
            format!("must be in 1..=45 (θp has 45 values), got {}", h.dim_z)
        });
        c.check("hposer.hidden", (1..=8192).contains(&h.hidden), || {
            format!("must be in 1..=8192, got {}", h.hidden)
        });
        c.check("hposer.dropout", (0.0..1.0).contains(&h.dropout), || {
            format!("must be in [0, 1), got {}", h.dropout)
        });
        c.positive("hposer.lr", h.lr);
        c.check(
            "hposer.batch_size",
            (2..=MAX_BATCH).contains(&h.batch_size),
            || {
                format!(
                    "must be in 2..={MAX_BATCH} (BatchNorm needs two samples), got {}",
                    h.batch_size
                )
            },
        );
        c.count("hposer.epochs", h.epochs, 1, MAX_STEPS);
        c.non_negative("hposer.kl_weight", h.kl_weight);
        c.non_negative("hposer.vertex_l1_weight", h.vertex_l1_weight);
        c.non_negative("hposer.geodesic_weight", h.geodesic_weight);
        c.non_negative("hposer.joint_l1_weight", h.joint_l1_weight);
        c.range_open("hposer.val_fraction", h.val_fraction, 0.0, 1.0);

        let r = &self.refinenet;
        c.check("refinenet.hidden", (1..=8192).contains(&r.hidden), || {
            format!("must be in 1..=8192, got {}", r.hidden)
        });
        c.check("refinenet.neurons", (1..=8192).contains(&r.neurons), || {
            format!("must be in 1..=8192, got {}", r.neurons)
        });
        c.check("refinenet.iters", (1..=10).contains(&r.iters), || {
            format!("must be in 1..=10, got {}", r.iters)
        });
        c.check("refinenet.dropout", (0.0..1.0).contains(&r.dropout), || {
            format!("must be in [0, 1), got {}", r.dropout)
        });
        c.learner(
            "refinenet",
            [r.lr, r.weight_decay],
            [r.batch_size, r.perturbations, r.epochs],
        );
        c.non_negative("refinenet.distance_weight", r.distance_weight);
        c.non_negative("refinenet.vertex_weight", r.vertex_weight);
        c.non_negative("refinenet.edge_weight", r.edge_weight);

        let g = &self.grasptta;
        c.check("grasptta.points", (16..=20_000).contains(&g.points), || {
            format!("must be in 16..=20000, got {}", g.points)
        });
        c.check("grasptta.global", (1..=8192).contains(&g.global), || {
            format!("must be in 1..=8192, got {}", g.global)
        });
        c.learner(
            "grasptta",
            [g.lr, g.weight_decay],
            [g.batch_size, g.perturbations, g.epochs],
        );
        c.check("grasptta.tta_iters", g.tta_iters <= 10_000, || {
            format!("must be at most 10000, got {}", g.tta_iters)
        });
        c.positive("grasptta.tta_lr", g.tta_lr);
        c.check(
            "grasptta.tta_momentum",
            (0.0..1.0).contains(&g.tta_momentum),
            || format!("must be in [0, 1), got {}", g.tta_momentum),
        );
        for w in g.weights {
            c.non_negative("grasptta.weights", w);
        }

        let o = &self.contactopt;
        c.check(
            "contactopt.points",
            (16..=20_000).contains(&o.points),
            || format!("must be in 16..=20000, got {}", o.points),
        );
        c.check("contactopt.width", (2..=512).contains(&o.width), || {
            format!("must be in 2..=512, got {}", o.width)
        });
        c.check(
            "contactopt.neighbours",
            (1..=256).contains(&o.neighbours),
            || format!("must be in 1..=256, got {}", o.neighbours),
        );
        c.learner(
            "contactopt",
            [o.lr, o.weight_decay],
            [o.batch_size, o.perturbations, o.epochs],
        );
        c.check("contactopt.opt_iters", o.opt_iters <= 10_000, || {
            format!("must be at most 10000, got {}", o.opt_iters)
        });
        c.check(
            "contactopt.restarts",
            (1..=64).contains(&o.restarts),
            || format!("must be in 1..=64, got {}", o.restarts),
        );
        c.positive("contactopt.opt_lr", o.opt_lr);
        c.range_closed("contactopt.restart_rot_deg", o.restart_rot_deg, 0.0, 90.0);
        c.range_closed("contactopt.restart_transl", o.restart_transl, 0.0, 0.5);
        for (k, w) in [
            ("hand_weight", o.hand_weight),
            ("asymmetry", o.asymmetry),
            ("penetration_weight", o.penetration_weight),
        ] {
            c.non_negative(&format!("contactopt.{k}"), w);
        }

        let g = &self.goal;
        for (k, v, hi) in [
            ("past", g.past, 64),
            ("future", g.future, 64),
            ("vertices", g.vertices, 4096),
            ("basis", g.basis, 4096),
            ("hidden", g.hidden, 8192),
            ("neurons", g.neurons, 8192),
        ] {
            c.check(&format!("goal.{k}"), (2..=hi).contains(&v), || {
                format!("must be in 2..={hi}, got {v}")
            });
        }
        c.range_open("goal.basis_radius", g.basis_radius, 0.0, 1.0);
        c.check("goal.dropout", (0.0..1.0).contains(&g.dropout), || {
            format!("must be in [0, 1), got {}", g.dropout)
        });
        c.learner(
            "goal",
            [g.lr, g.weight_decay],
            [g.batch_size, g.perturbations, g.epochs],
        );
        for (k, w) in [
            ("vertex_weight", g.vertex_weight),
            ("xyz_weight", g.xyz_weight),
            ("near_weight", g.near_weight),
            ("pose_weight", g.pose_weight),
            ("transl_weight", g.transl_weight),
            ("goal_weight", g.goal_weight),
        ] {
            c.non_negative(&format!("goal.{k}"), w);
        }
        c.range_open("goal.reach", g.reach, 0.0, 1.0);

        let t = &self.toch;
        for (k, v, lo, hi) in [
            ("window", t.window, 3, 1024),
            ("points", t.points, 8, 1 << 16),
            ("decoder_points", t.decoder_points, 8, 1 << 16),
            ("pool", t.pool, 8, 1 << 20),
            ("width", t.width, 2, 1024),
            ("latent", t.latent, 1, 4096),
        ] {
            c.check(&format!("toch.{k}"), (lo..=hi).contains(&v), || {
                format!("must be in {lo}..={hi}, got {v}")
            });
        }
        c.check(
            "toch.pool",
            t.pool >= t.points.max(t.decoder_points),
            || {
                format!(
                    "must hold the encoder's and the decoder's points ({} and {}), got {}",
                    t.points, t.decoder_points, t.pool
                )
            },
        );
        c.range_open("toch.threshold", t.threshold, 0.0, 1.0);
        c.range_open("toch.canonical_scale", t.canonical_scale, 0.0, 10.0);
        c.learner(
            "toch",
            [t.lr, t.weight_decay],
            [t.batch_size, t.perturbations, t.epochs],
        );
        for (k, w) in [
            ("pos_weight", t.pos_weight),
            ("corr_weight", t.corr_weight),
            ("dist_weight", t.dist_weight),
            ("coarse_lr", t.coarse_lr),
            ("fine_lr", t.fine_lr),
            ("fit_corr_weight", t.fit_corr_weight),
            ("smooth_weight", t.smooth_weight),
            ("accel_weight", t.accel_weight),
            ("prior_weight", t.prior_weight),
        ] {
            c.non_negative(&format!("toch.{k}"), w);
        }

        let m = &self.metrics;
        c.length("metrics.voxel_size", m.voxel_size, 0.05);
        c.resolution("metrics.voxel_size", m.voxel_size);
        c.length("metrics.contact_tolerance", m.contact_tolerance, 0.05);
        c.positive("metrics.fps", m.fps);

        let s = &self.sim;
        c.check("sim.dt", s.dt.is_finite() && s.dt > 0.0 && s.dt <= 1.0 / 120.0, || {
            format!(
                "must be in (0, 1/120] seconds (rapier grasps need small steps; the paper uses 1/240), got {}",
                s.dt
            )
        });
        c.count("sim.sd_steps", s.sd_steps, 1, MAX_STEPS);
        c.positive("sim.sd_hold_s", s.sd_hold_s);
        c.positive("sim.object_mass", s.object_mass);
        c.non_negative("sim.lift_density", s.lift_density);
        c.positive("sim.lift_max_mass", s.lift_max_mass);
        c.non_negative("sim.friction", s.friction);
        c.range_closed("sim.restitution", s.restitution, 0.0, 1.0);
        c.length("sim.lift_height", s.lift_height, 2.0);
        c.length("sim.success_height", s.success_height, 2.0);
        c.check(
            "sim.success_height",
            s.success_height <= s.lift_height,
            || {
                format!(
                    "({}) must not exceed sim.lift_height ({})",
                    s.success_height, s.lift_height
                )
            },
        );
        c.positive("sim.hold_s", s.hold_s);
        c.range_closed("sim.squeeze_deg", s.squeeze_deg, 0.0, 45.0);
        c.positive("sim.close_s", s.close_s);
        c.positive("sim.lift_s", s.lift_s);
        c.length("sim.knock_over_shift", s.knock_over_shift, 1.0);
        c.non_negative("sim.settle_s", s.settle_s);
        c.non_negative("sim.table_friction", s.table_friction);
        c.positive("sim.finger_stiffness", s.finger_stiffness);
        c.positive("sim.finger_lateral_stiffness", s.finger_lateral_stiffness);
        c.non_negative("sim.finger_damping", s.finger_damping);
        c.positive("sim.finger_max_torque", s.finger_max_torque);
        c.positive("sim.hand_density", s.hand_density);
        c.non_negative("sim.finger_armature", s.finger_armature);
        c.non_negative("sim.finger_link_mass", s.finger_link_mass);

        let dd = &self.data;
        c.positive("data.fps", dd.fps);
        for (key, r, max) in [
            ("data.start_distance", dd.start_distance, 2.0),
            ("data.start_rotation_deg", dd.start_rotation_deg, 180.0),
            ("data.start_flexion_deg", dd.start_flexion_deg, 90.0),
        ] {
            c.check(
                key,
                r.iter().all(|x| x.is_finite() && (0.0..=max).contains(x)) && r[0] <= r[1],
                || format!("must be [lo, hi] with 0 <= lo <= hi <= {max}, got {r:?}"),
            );
        }
        c.range_closed("data.preshape_open_deg", dd.preshape_open_deg, 0.0, 60.0);
        c.non_negative("data.noise_global_orient", dd.noise_global_orient);
        c.non_negative("data.noise_transl", dd.noise_transl);
        c.non_negative("data.noise_hand_pose", dd.noise_hand_pose);
        c.length("data.approach_radius", dd.approach_radius, 2.0);
        c.length("data.move_threshold", dd.move_threshold, 0.5);

        let ch = &self.chomp;
        c.count("chomp.iterations", ch.iterations, 1, MAX_STEPS);
        c.non_negative("chomp.smoothness", ch.smoothness);
        c.positive("chomp.max_step[0]", ch.max_step[0]);
        c.positive("chomp.max_step[1]", ch.max_step[1]);
        c.non_negative("chomp.early_stop", ch.early_stop);
        let ce = &self.cem;
        c.count("cem.population", ce.population, 2, MAX_BATCH);
        c.range_open("cem.elite_fraction", ce.elite_fraction, 0.0, 1.0);
        c.count("cem.iterations", ce.iterations, 1, MAX_STEPS);
        c.positive("cem.init_std", ce.init_std);
        c.check(
            "cem.smoothing",
            ce.smoothing > 0.0 && ce.smoothing <= 1.0,
            || format!("must be in (0, 1], got {}", ce.smoothing),
        );
        c.length("grid.cell", self.grid.cell, 0.02);
        c.resolution("grid.cell", self.grid.cell);
        c.length("grid.margin", self.grid.margin, 0.5);
        let y = &self.synth;
        c.count(
            "synth.candidates_per_object",
            y.candidates_per_object,
            1,
            MAX_BATCH,
        );
        c.count("synth.rounds", y.rounds, 1, MAX_STEPS);
        c.count("synth.iterations", y.iterations, 1, MAX_STEPS);
        c.positive("synth.lr", y.lr);
        c.check(
            "synth.elevation_deg",
            y.elevation_deg.iter().all(|e| (0.0..=90.0).contains(e))
                && y.elevation_deg[0] <= y.elevation_deg[1],
            || {
                format!(
                    "must be [lo, hi] with 0 <= lo <= hi <= 90 (the upper hemisphere), got {:?}",
                    y.elevation_deg
                )
            },
        );
        c.length("synth.palm_gap[0]", y.palm_gap[0], 0.2);
        c.length("synth.palm_gap[1]", y.palm_gap[1], 0.2);
        for (i, w) in y.weights.iter().enumerate() {
            c.non_negative(&format!("synth.weights[{i}]"), *w);
        }
        c.non_negative("synth.table_clearance", y.table_clearance);
        c.length("synth.max_depth", y.max_depth, 0.05);
        c.non_negative("synth.max_gpv_cm3", y.max_gpv_cm3);
        c.length("synth.contact_distance", y.contact_distance, 0.05);
        c.length("synth.robot_press", y.robot_press, 0.05);
        c.count("synth.approach_frames", y.approach_frames, 3, MAX_FRAMES);
        c.finish()
    }
}

/// The most poses in a trajectory or approach (a minute at 30 fps is 1800).
const MAX_FRAMES: usize = 10_000;
/// The largest batch, population or candidate count.
const MAX_BATCH: usize = 1 << 20;
/// The most iterations, epochs or simulation steps.
const MAX_STEPS: usize = 10_000_000;
/// The finest voxel or grid cell, metres.
const MIN_CELL: f64 = 1e-4;

/// Collects the first failed check.
#[derive(Default)]
struct Checker {
    err: Option<(String, String)>,
}

impl Checker {
    fn check(&mut self, key: &str, ok: bool, msg: impl FnOnce() -> String) {
        if !ok && self.err.is_none() {
            self.err = Some((key.to_owned(), msg()));
        }
    }
    /// A learned refiner's training schedule in section `sec`: [lr, weight_decay] and
    /// [batch_size, perturbations, epochs].
    fn learner(&mut self, sec: &str, [lr, decay]: [f64; 2], [batch, copies, epochs]: [usize; 3]) {
        self.positive(&format!("{sec}.lr"), lr);
        self.non_negative(&format!("{sec}.weight_decay"), decay);
        self.check(
            &format!("{sec}.batch_size"),
            (2..=MAX_BATCH).contains(&batch),
            || format!("must be in 2..={MAX_BATCH} (BatchNorm needs two samples), got {batch}"),
        );
        self.count(&format!("{sec}.perturbations"), copies, 1, 10_000);
        self.count(&format!("{sec}.epochs"), epochs, 1, MAX_STEPS);
    }
    /// A count in `lo..=hi`: the upper bounds keep a typo (an extra three zeros) from
    /// asking for an allocation that aborts, or a run of years.
    fn count(&mut self, key: &str, v: usize, lo: usize, hi: usize) {
        self.check(key, (lo..=hi).contains(&v), || {
            format!("must be in {lo}..={hi}, got {v}")
        });
    }
    /// A grid's cell: at least 0.1 mm, so that a grid over an object stays allocatable.
    fn resolution(&mut self, key: &str, v: f64) {
        self.check(key, v >= MIN_CELL, || {
            format!(
                "is {v} m, finer than {MIN_CELL} m (a grid over an object would not fit in memory)"
            )
        });
    }
    fn positive(&mut self, key: &str, v: f64) {
        self.check(key, v.is_finite() && v > 0.0, || {
            format!("must be a finite number > 0, got {v}")
        });
    }
    fn non_negative(&mut self, key: &str, v: f64) {
        self.check(key, v.is_finite() && v >= 0.0, || {
            format!("must be a finite number >= 0, got {v}")
        });
    }
    fn range_closed(&mut self, key: &str, v: f64, lo: f64, hi: f64) {
        self.check(key, (lo..=hi).contains(&v), || {
            format!("must be in [{lo}, {hi}], got {v}")
        });
    }
    fn range_open(&mut self, key: &str, v: f64, lo: f64, hi: f64) {
        self.check(key, v.is_finite() && v > lo && v < hi, || {
            format!("must be in ({lo}, {hi}), got {v}")
        });
    }
    /// A length in metres; values above `max` are most likely centimetres or millimetres.
    fn length(&mut self, key: &str, v: f64, max: f64) {
        self.positive(key, v);
        self.check(key, v <= max, || {
            format!("is {v} m, more than {max} m: lengths are in metres (not cm or mm)")
        });
    }
    fn finish(self) -> Result<(), (String, String)> {
        match self.err {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}
