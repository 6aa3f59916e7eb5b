//! TPGP — temporal-parametric grasp prior optimisation (the paper's Sec. III), batched.
//!
//! This crate holds the method's pieces, each a tensor function with its shapes in its
//! doc:
//! - [`mapping`]: the mapping function F (Eq. 1) and the trajectory it induces between a
//!   start and a target parameter vector (Eq. 2–4);
//! - [`costs`]: C_ptr, C_dir, C_reg and C_traj (Eq. 6), C_att and C_grasp (Eq. 7), per
//!   sample so that samples of a batch never interact;
//! - [`refine`]: the grasp-refiner interface (JTO alone, and refine-then-plan).
//!
//! Shapes: `B` samples, `T + 1` frames, `D` parameters per frame, `V` hand vertices.

pub mod costs;
pub mod mapping;
pub mod planner;
pub mod refine;
pub mod tracker;

pub use planner::{
    GraspTerms, MultiStart, Plan, PlanError, Planner, Preshape, Status, TargetRefiner,
    TrajectoryPlanner, attraction_vertices, check_problem, check_problem_dim, finger_path_fit,
    preshape_weight,
};
pub use refine::{GraspRefiner, PlanThenClose, RefineThenPlan, Refined, closing_segment};
pub use tracker::Tracker;
