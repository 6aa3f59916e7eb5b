//! Rotation representations used by the decoder, all differentiable.

use tch::Tensor;

/// Continuous 6-D representation → rotation matrices (Zhou et al.; VPoser's decoder):
/// `[N, 6]` read as 3 × 2 columns (b1, b2) → Gram–Schmidt → `[N, 3, 3]` with columns
/// (b1, b2, b1 × b2).
pub fn rot6d_to_matrix(x: &Tensor) -> Tensor {
    let m = x.reshape([-1, 3, 2]);
    let a1 = m.select(2, 0);
    let a2 = m.select(2, 1);
    let b1 = &a1 / (a1.norm_scalaropt_dim(2, [-1], true) + 1e-8);
    let proj = (&b1 * &a2).sum_dim_intlist(&[-1i64][..], true, x.kind());
    let u2 = &a2 - proj * &b1;
    let b2 = &u2 / (u2.norm_scalaropt_dim(2, [-1], true) + 1e-8);
    let b3 = b1.cross(&b2, -1);
    Tensor::stack(&[b1, b2, b3], -1)
}

/// Rotation matrices `[N, 3, 3]` → axis-angle `[N, 3]`: θ = atan2(|v|, tr − 1) with
/// v = (R₃₂ − R₂₃, R₁₃ − R₃₁, R₂₁ − R₁₂) = 2 sin θ · axis. Accurate for θ < π − 1e-3
/// (finger joints never approach a half turn); the ε keeps the gradient finite at 0.
pub fn matrix_to_axis_angle(r: &Tensor) -> Tensor {
    let e = |i: i64, j: i64| r.select(-2, i).select(-1, j);
    let v = Tensor::stack(
        &[e(2, 1) - e(1, 2), e(0, 2) - e(2, 0), e(1, 0) - e(0, 1)],
        -1,
    );
    let tr = e(0, 0) + e(1, 1) + e(2, 2);
    let s = (v.square().sum_dim_intlist(&[-1i64][..], false, r.kind()) + 1e-12).sqrt(); // 2 sin θ
    let theta = s.atan2(&(tr - 1.0));
    v * (theta / s).unsqueeze(-1)
}

/// Mean geodesic angle between two sets of rotations `[N, 3, 3]` (radians).
pub fn geodesic(a: &Tensor, b: &Tensor) -> Tensor {
    let rel = a.transpose(-1, -2).matmul(b);
    let tr = rel
        .diagonal(0, -2, -1)
        .sum_dim_intlist(&[-1i64][..], false, a.kind());
    ((tr - 1.0) / 2.0)
        .clamp(-1.0 + 1e-6, 1.0 - 1e-6)
        .acos()
        .mean(a.kind())
}
