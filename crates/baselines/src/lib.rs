//! The comparison rows of Tables I and III, implemented as carefully as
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

/// FNV-1a over the bits of a problem's values (a word per value): seeds that depend on
/// the problem, not on its position in a batch.
pub(crate) fn seed_of(values: &[f64], seed: u64) -> u64 {
    let mut h = util::Fnv::from_state(seed ^ util::Fnv::BASIS);
    for v in values {
        h.word(v.to_bits());
    }
    h.value()
}
