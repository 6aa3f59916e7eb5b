//! The comparison rows of Tables I and III (DESIGN.md §8), implemented as carefully as
//! the method itself: every baseline is scored by TPGP's own costs
//! ([`tpgp_opt::Planner::frame_costs`], [`tpgp_opt::Planner::trajectory_cost`]), adds JTO
//! through the same [`tpgp_opt::TargetRefiner`], and answers the same
//! [`tpgp_opt::TrajectoryPlanner`] interface, so comparisons and timings are like for
//! like.

pub mod cem;
pub mod chomp;
pub mod linear;

pub use cem::Cem;
pub use chomp::Chomp;
pub use linear::Linear;

/// FNV-1a over the bits of a problem's values: seeds that depend on the problem, not on
/// its position in a batch.
pub(crate) fn seed_of(values: &[f64], seed: u64) -> u64 {
    values.iter().fold(seed ^ 0xcbf2_9ce4_8422_2325, |h, v| {
        (h ^ v.to_bits()).wrapping_mul(0x0000_0100_0000_01b3)
    })
}
