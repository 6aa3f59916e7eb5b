//! Simulation displacement against free fall and a closed cage.

use mesh::primitives::{cuboid, icosphere};
use sim::{ObjectShape, simulation_displacement};
use tpgp_config::SimConfig;

fn ball() -> (mesh::TriMesh, ObjectShape) {
    let m = icosphere([0.0, 0.0, 0.05], 0.033, 3);
    let s = ObjectShape::new(&m, "ball", SimConfig::default().hull_vertices).unwrap();
    (m, s)
}

fn slab(lo: [f64; 3], hi: [f64; 3]) -> Vec<[f64; 3]> {
    cuboid(lo, hi).vertices
}

#[test]
fn an_unsupported_object_falls_freely() {
    let (_, s) = ball();
    assert_eq!(s.parts, 1, "a ball is convex");
    let cfg = SimConfig::default();
    // A "hand" 3 cm beside the ball: no contact.
    let hand = vec![slab([0.063, -0.05, 0.0], [0.09, 0.05, 0.1])];
    let d = simulation_displacement(&hand, &s, &cfg).unwrap();
    // Rapier integrates semi-implicitly in s = 4 substeps per step (its default solver
    // iterations): x_n = ½·g·dt²·n·(n + 1/s) — 10.51 cm for n = 35, vs the continuous
    // ½gt² = 10.43 cm.
    let (n, s) = (cfg.sd_steps as f64, 4.0);
    let expect = 0.5 * sim::GRAVITY * cfg.dt * cfg.dt * n * (n + 1.0 / s) * 100.0;
    assert!(
        (d.sd_cm / expect - 1.0).abs() < 1e-4,
        "{} vs {expect} cm",
        d.sd_cm
    );
    assert!(
        d.sd_hold_cm > 1500.0,
        "after 2 s it has fallen ~20 m: {}",
        d.sd_hold_cm
    );
}

#[test]
fn an_object_caged_with_two_millimetres_of_penetration_is_held() {
    let (_, s) = ball();
    let cfg = SimConfig::default();
    // Six slabs around the ball (centre (0,0,0.05), r 3.3 cm), each 2 mm into it.
    let r = 0.033 - 0.002;
    let (c, t) = (0.05, 0.01);
    let cage = vec![
        slab([r, -0.05, c - 0.05], [r + t, 0.05, c + 0.05]),
        slab([-r - t, -0.05, c - 0.05], [-r, 0.05, c + 0.05]),
        slab([-0.05, r, c - 0.05], [0.05, r + t, c + 0.05]),
        slab([-0.05, -r - t, c - 0.05], [0.05, -r, c + 0.05]),
        slab([-0.05, -0.05, c + r], [0.05, 0.05, c + r + t]),
        slab([-0.05, -0.05, c - r - t], [0.05, 0.05, c - r]),
    ];
    let d = simulation_displacement(&cage, &s, &cfg).unwrap();
    assert!(d.sd_cm < 2.0 && d.sd_hold_cm < 2.0, "{d:?}");
    // Deterministic: the same inputs give the same numbers.
    assert_eq!(simulation_displacement(&cage, &s, &cfg).unwrap(), d);
    // Take the floor away: the ball squeezed by four walls is still held by friction 3…
    let walls = cage[..4].to_vec();
    let held = simulation_displacement(&walls, &s, &cfg).unwrap();
    assert!(held.sd_hold_cm < 2.0, "{held:?}");
    // …but with no friction it slides out.
    let slippery = SimConfig {
        friction: 0.0,
        ..cfg
    };
    let slid = simulation_displacement(&walls, &s, &slippery).unwrap();
    assert!(slid.sd_hold_cm > 5.0, "{slid:?}");
}

#[test]
fn open_hand_links_are_convex_hulls_of_its_posed_vertices() {
    let h = mano::open_hand();
    let links = sim::hand_link_hulls(h, &h.v_template);
    assert_eq!(
        links.len(),
        15 + sim::shapes::PALM_PIECES,
        "every finger joint owns one convex piece, the palm several"
    );
    assert_eq!(links.iter().map(Vec::len).sum::<usize>(), h.num_vertices());
    // The palm's pieces partition its vertices and are each far smaller than the palm.
    let pieces = sim::shapes::link_pieces(h);
    let palm: Vec<&Vec<usize>> = pieces
        .iter()
        .filter(|(j, _)| *j == 0)
        .map(|(_, c)| c)
        .collect();
    let total: usize = palm.iter().map(|c| c.len()).sum();
    let owned = h.dominant_joints().iter().filter(|&&j| j == 0).count();
    assert_eq!(total, owned);
    assert!(
        palm.iter().all(|c| c.len() < owned / 3),
        "{:?}",
        palm.iter().map(|c| c.len()).collect::<Vec<_>>()
    );
}
