//! The paper's costs, per sample (`[B]`), written as the paper means them (the one
//! reading that departs from the printed formula is stated at C_dir).

use tch::{Kind, Tensor};

/// C_ptr = Σ_v max(−sdf(v), 0): the depth of every hand vertex inside the object, summed.
/// `sdf`: `[B, ..., V]` signed distances of the vertices → `[B, ...]`.
pub fn penetration(sdf: &Tensor) -> Tensor {
    (-sdf)
        .relu()
        .sum_dim_intlist(&[-1i64][..], false, sdf.kind())
}

/// The clearance margin of each frame (`planner.clearance`), metres: `clearance` up to
/// normalised time 1 − `ramp`, then linearly down to 0 at the target. `x`: `[F]` → `[F]`.
pub fn clearance_margin(x: &Tensor, clearance: f64, ramp: f64) -> Tensor {
    let left: Tensor = (1.0 - x) / ramp;
    left.clamp(0.0, 1.0) * clearance
}

/// C_smooth (ours): the mean over windows of four frames and over joints of the third
/// difference's length, × T³ — SE in metres per (approach duration)³ of normalised
/// time. `joints`: `[B, T + 1, J, 3]` → `[B]`. (√(‖·‖² + 10⁻¹⁸): a gradient at rest.)
pub fn smoothness(joints: &Tensor) -> Tensor {
    let f = joints.size()[1];
    let t = (f - 1) as f64;
    let n = f - 3;
    let d3 = joints.narrow(1, 3, n) - joints.narrow(1, 2, n) * 3.0 + joints.narrow(1, 1, n) * 3.0
        - joints.narrow(1, 0, n);
    let len = (d3
        .square()
        .sum_dim_intlist(&[-1i64][..], false, joints.kind())
        + 1e-18)
        .sqrt();
    len.mean_dim(&[1i64, 2][..], false, joints.kind()) * t.powi(3)
}

/// C_dir = max(ε − cos(nⁱ, nᵀ), 0): penalises palm normals turned further than
/// arccos ε from the target's. The paper prints `max(cos, ε)`, which would reward turning
/// the palm away; this is its evident intent. `normals`: `[B, T + 1, 3]` unit vectors,
/// `target`: `[B, 3]` → `[B, T + 1]`.
pub fn direction(normals: &Tensor, target: &Tensor, eps: f64) -> Tensor {
    let cos = (normals * target.unsqueeze(1)).sum_dim_intlist(&[-1i64][..], false, normals.kind());
    (eps - cos).relu()
}

/// C_reg = Σ_d max(S(a_d) + S(l_d) − 1, 0): keeps the linear weight 1 − S(a) − S(l)
/// non-negative (same gradient as the printed max(·, 1)). `a`, `l`: `[B, D]` → `[B]`.
pub fn regulariser(a: &Tensor, l: &Tensor) -> Tensor {
    (a.sigmoid() + l.sigmoid() - 1.0)
        .relu()
        .sum_dim_intlist(&[-1i64][..], false, a.kind())
}

/// C_traj (Eq. 6) = γ0·mean_i C_ptr^i + γ1·mean_i C_dir^i + C_reg, the means over the
/// frames the trajectory step moves (0..T−1; the target frame T is left to JTO).
/// `ptr`, `dir`: `[B, T + 1]`; `reg`: `[B]` → `[B]`.
pub fn trajectory_cost(ptr: &Tensor, dir: &Tensor, reg: &Tensor, gamma: [f64; 2]) -> Tensor {
    let t = ptr.size()[1] - 1;
    frame_means(ptr, dir, gamma, 0, t) + reg
}

/// γ0·mean C_ptr + γ1·mean C_dir over the frames `first..first + len`: C_traj's obstacle
/// part, and CHOMP's U_obs over its interior frames. `ptr`, `dir`: `[B, F]` → `[B]`.
pub fn frame_means(ptr: &Tensor, dir: &Tensor, gamma: [f64; 2], first: i64, len: i64) -> Tensor {
    let mean = |c: &Tensor| {
        c.narrow(1, first, len)
            .mean_dim(&[1i64][..], false, c.kind())
    };
    mean(ptr) * gamma[0] + mean(dir) * gamma[1]
}

/// C_att = Σ_v |sdf(v)| over the attraction vertices (thumb, index and middle finger,
/// whole or their tips per `jto.attraction`): `sdf_att`: `[B, K]` → `[B]`.
pub fn attraction(sdf_att: &Tensor) -> Tensor {
    sdf_att
        .abs()
        .sum_dim_intlist(&[-1i64][..], false, sdf_att.kind())
}

/// Object points deeper than this inside the hand count (metres): the nearest-vertex
/// test errs by about (vertex spacing)² / (2 × the surface's radius) at a contact, a
/// fraction of a millimetre on the fingers.
pub const OBJECT_DEPTH_TOLERANCE: f64 = 0.5e-3;

/// Object points farther than this from their nearest hand vertex are outside the hand
/// whatever that vertex's normal says (metres; more than a finger's or the palm's
/// half-thickness).
pub const OBJECT_REACH: f64 = 0.015;

/// C_obj (ours, not in the paper): the depth of object surface points inside the hand,
/// summed ([`object_depths`]) — the object-side counterpart of C_ptr, which sees a thin
/// wall (a bowl's rim, a mug's shell) only while a vertex is inside it: a finger can
/// cross a 5 mm wall with no vertex deeper than 2.5 mm, and beyond its middle C_ptr
/// pulls the vertex through. `points`: `[B, K, 3]`, `vertices`, `normals`: `[B, V, 3]`
/// → `[B]`.
pub fn object_penetration(points: &Tensor, vertices: &Tensor, normals: &Tensor) -> Tensor {
    let d = object_depths(points, vertices, normals);
    d.sum_dim_intlist(&[-1i64][..], false, d.kind())
}

/// Each object point's depth inside the hand (`[B, K]`, metres, 0 outside): −(o − v)·n
/// less [`OBJECT_DEPTH_TOLERANCE`] for its nearest hand vertex v with outward unit
/// normal n (GraspTTA's and ContactOpt's test), where positive and v is within
/// [`OBJECT_REACH`] (padding far away counts nothing). Differentiable in the vertices
/// and normals except where the nearest vertex changes.
pub fn object_depths(points: &Tensor, vertices: &Tensor, normals: &Tensor) -> Tensor {
    let (near, nearest) = tch::no_grad(|| {
        let d = Tensor::cdist(points, &vertices.detach(), 2.0, None::<i64>);
        let (dist, idx) = d.min_dim(-1, false);
        (dist.lt(OBJECT_REACH), idx)
    });
    let pick = |t: &Tensor| {
        let s = nearest.size();
        t.gather(
            1,
            &nearest.unsqueeze(-1).expand([s[0], s[1], 3], false),
            false,
        )
    };
    let v = pick(vertices);
    let n = pick(normals);
    let depth =
        ((&v - points) * n).sum_dim_intlist(&[-1i64][..], false, v.kind()) - OBJECT_DEPTH_TOLERANCE;
    depth.relu() * near.to_kind(v.kind())
}

/// C_grasp (Eq. 7) = ω0·C_ptr + ω1·C_att + ω2·‖P − P̂‖ for the target pose.
/// `ptr`, `att`: `[B]`; `refined`, `original`: `[B, D]` → `[B]`.
pub fn grasp_cost(
    ptr: &Tensor,
    att: &Tensor,
    refined: &Tensor,
    original: &Tensor,
    omega: [f64; 3],
) -> Tensor {
    let stay = (refined - original)
        .square()
        .sum_dim_intlist(&[-1i64][..], false, Kind::Double)
        .to_kind(refined.kind());
    // ‖·‖ with a floor inside the root so the gradient at P̂ = P is zero, not NaN.
    ptr * omega[0] + att * omega[1] + (stay + 1e-12).sqrt() * omega[2]
}
