//! The open hand is a believable, closed, well-rigged adult right hand.

use mano::{Finger, HandLayer, HandModel, HandParams, Part, open_hand};
use tch::{Device, Kind, Tensor};

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

/// The open hand's vertices posed in `mano::pose::fist`.
fn fist_vertices(h: &HandModel) -> Vec<[f64; 3]> {
    let l = HandLayer::new(h, Device::Cpu, Kind::Double, true).unwrap();
    let z = Tensor::zeros([3], (Kind::Double, Device::Cpu));
    let hp = Tensor::from_slice(&mano::pose::fist(h));
    let out = l
        .forward(&HandParams {
            transl: &z,
            global_orient: &z,
            hand_pose: &hp,
            betas: None,
        })
        .unwrap();
    let v: Vec<f64> = Vec::try_from(out.vertices.flatten(0, -1)).unwrap();
    v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect()
}

#[test]
fn rest_mesh_is_a_closed_oriented_genus_zero_manifold_of_mano_resolution() {
    let h = open_hand();
    h.validate().unwrap();
    let m = h.rest_mesh();
    let t = m.topology();
    assert!(t.is_closed_manifold(), "{t:?}");
    assert_eq!((t.components, t.euler_characteristic), (1, 2), "{t:?}");
    assert!(
        (800..=1500).contains(&m.vertices.len()),
        "{} vertices",
        m.vertices.len()
    );
    assert!(m.signed_volume() > 0.0, "faces must point outward");
    // An adult hand's volume is roughly 250–500 cm³.
    let cm3 = m.signed_volume() * 1e6;
    assert!((250.0..500.0).contains(&cm3), "{cm3} cm³");
}

#[test]
fn proportions_are_those_of_an_adult_hand() {
    let h = open_hand();
    let j = h.rest_joints();
    let middle_tip = h.v_template[h.tip_ids[Finger::Middle.tip_slot()] as usize];
    let length = dist(j[0], middle_tip);
    assert!(
        (0.18..=0.19).contains(&length),
        "wrist to middle tip {length} m"
    );
    let width = h.palm_width();
    assert!((0.075..=0.10).contains(&width), "palm width {width} m");
    // Finger lengths (MCP to tip) in the usual order: middle > ring ≥ index > little.
    let len = |f: Finger| {
        dist(
            j[f.joints()[0]],
            h.v_template[h.tip_ids[f.tip_slot()] as usize],
        )
    };
    assert!(len(Finger::Middle) > len(Finger::Ring));
    assert!(len(Finger::Ring) >= len(Finger::Index) - 0.003);
    assert!(len(Finger::Index) > len(Finger::Little));
}

#[test]
fn regressor_reproduces_the_skeleton() {
    let h = open_hand();
    let j = h.rest_joints();
    for (a, b) in j.iter().zip(mano::open_hand::skeleton_joints()) {
        assert!(dist(*a, b) < 1e-12, "{a:?} vs {b:?}");
    }
}

#[test]
fn skinning_is_normalised_sparse_and_smooth_along_each_finger() {
    let h = open_hand();
    for row in h.weights.chunks(16) {
        assert!(row.iter().all(|w| *w >= 0.0));
        assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
    // Across every edge inside one finger, weights change by less than a hard switch.
    let labels = h.part_labels();
    let mut worst: f64 = 0.0;
    for f in &h.faces {
        for k in 0..3 {
            let (a, b) = (f[k] as usize, f[(k + 1) % 3] as usize);
            if labels[a] == labels[b] && labels[a] != Part::Palm {
                let d: f64 = (0..16)
                    .map(|j| (h.weights[a * 16 + j] - h.weights[b * 16 + j]).abs())
                    .sum();
                worst = worst.max(d);
            }
        }
    }
    // The longest finger edges (~1 cm) span most of a joint band: measured 1.66. A hard
    // switch (one vertex fully on one bone, its neighbour on the next) would be 2.
    assert!(
        worst < 1.75,
        "largest weight jump across a finger edge: {worst} (L1; 2 = hard switch)"
    );
    // Every finger joint drives a good number of vertices; the wrist drives the palm.
    for j in 0..16 {
        let n = h.weights.chunks(16).filter(|w| w[j] > 0.5).count();
        assert!(n >= 15, "joint {j} dominates only {n} vertices");
    }
}

#[test]
fn fingertip_ids_lie_at_the_far_end_of_each_finger() {
    let h = open_hand();
    let j = h.rest_joints();
    let labels = h.part_labels();
    for f in Finger::ALL {
        let tip = h.tip_ids[f.tip_slot()] as usize;
        assert_eq!(labels[tip], Part::Finger(f));
        let dj = j[f.joints()[2]];
        let bone = h.rest_frames()[f.joints()[2] - 1].bone;
        let along = |i: usize| {
            (0..3)
                .map(|c| (h.v_template[i][c] - dj[c]) * bone[c])
                .sum::<f64>()
        };
        let far = (0..h.num_vertices())
            .filter(|&i| labels[i] == Part::Finger(f))
            .map(along)
            .fold(0.0, f64::max);
        assert!(
            along(tip) > far - 1e-12,
            "{f:?}: tip at {} of {far}",
            along(tip)
        );
    }
    let sets = h.finger_vertices(&[Finger::Thumb, Finger::Index, Finger::Middle]);
    let tips = h.fingertip_vertices(&[Finger::Thumb, Finger::Index, Finger::Middle]);
    assert!(
        tips.len() > 20 && tips.len() < sets.len(),
        "{} tips of {}",
        tips.len(),
        sets.len()
    );
    assert!(tips.iter().all(|t| sets.binary_search(t).is_ok()));
}

#[test]
fn a_fist_closes_the_fingertips_onto_the_palm_and_stays_watertight() {
    let h = open_hand();
    let posed = fist_vertices(h);
    let (centre, normal) = HandModel::palm_of(&h.rest_joints());
    for f in [Finger::Index, Finger::Middle, Finger::Ring, Finger::Little] {
        let tip = h.tip_ids[f.tip_slot()] as usize;
        let before = dist(h.v_template[tip], centre);
        let after = dist(posed[tip], centre);
        assert!(after < 0.6 * before, "{f:?}: {before} → {after}");
        // The tip ends on the palm side.
        let side: f64 = (0..3)
            .map(|c| (posed[tip][c] - centre[c]) * normal[c])
            .sum();
        assert!(side > 0.0, "{f:?} tip is on the back of the hand");
    }
    // Written out and read back as an OBJ, the fist is still a closed surface.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("fist.obj");
    let m = mesh::TriMesh::new(posed, h.faces.clone());
    mesh::write::obj(&m, &p).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    let faces: Vec<[u32; 3]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("f "))
        .map(|l| {
            let i: Vec<u32> = l
                .split_whitespace()
                .map(|x| x.parse::<u32>().unwrap() - 1)
                .collect();
            [i[0], i[1], i[2]]
        })
        .collect();
    let nv = text.lines().filter(|l| l.starts_with("v ")).count();
    let back = mesh::TriMesh::new(vec![[0.0; 3]; nv], faces);
    assert!(back.topology().is_closed_manifold());
}

#[test]
fn building_twice_gives_identical_models() {
    assert_eq!(&mano::open_hand::build(), open_hand());
}

#[test]
fn palmar_vertices_are_the_side_of_the_fingers_that_closes_on_an_object() {
    let h = open_hand();
    let fingers = [Finger::Thumb, Finger::Index, Finger::Middle];
    let palmar = h.palmar_vertices(&fingers, false);
    let pads = h.palmar_vertices(&fingers, true);
    let all = h.finger_vertices(&fingers);
    let tips = h.fingertip_vertices(&fingers);
    assert!(palmar.iter().all(|i| all.binary_search(i).is_ok()));
    assert!(
        pads.iter()
            .all(|i| palmar.binary_search(i).is_ok() && tips.binary_search(i).is_ok())
    );
    // A 120° cone of normals out of a roughly round section: a quarter to half of it.
    assert!(
        palmar.len() * 4 > all.len() && palmar.len() * 2 < all.len(),
        "{} of {}",
        palmar.len(),
        all.len()
    );
    assert!(
        pads.len() >= 15 && pads.len() * 3 < palmar.len(),
        "{} pads",
        pads.len()
    );
    // A model file whose faces wind inward gives the same set.
    let mut inverted = h.clone();
    for f in &mut inverted.faces {
        f.swap(1, 2);
    }
    assert_eq!(inverted.palmar_vertices(&fingers, false), palmar);
    // Independent of normals: in a fist the index and middle fingers' palmar vertices end
    // nearer the palm centre than the rest of the same finger (they face into the fist).
    let posed = fist_vertices(h);
    let (centre, _) = HandModel::palm_of(&h.rest_joints());
    for f in [Finger::Index, Finger::Middle] {
        let own = h.finger_vertices(&[f]);
        let mean = |inside: bool| {
            let d: Vec<f64> = own
                .iter()
                .filter(|i| palmar.binary_search(i).is_ok() == inside)
                .map(|&i| dist(posed[i as usize], centre))
                .collect();
            d.iter().sum::<f64>() / d.len() as f64
        };
        let (p, rest) = (mean(true), mean(false));
        assert!(p < rest - 0.003, "{f:?}: palmar {p} m vs the rest {rest} m");
    }
    // The thumb's pad faces the fingers: in the rest pose its palmar vertices lie further
    // toward the index finger's base than its other last-phalanx vertices.
    let j = h.rest_joints();
    let thumb_tips = h.fingertip_vertices(&[Finger::Thumb]);
    let mean = |inside: bool| {
        let d: Vec<f64> = thumb_tips
            .iter()
            .filter(|i| pads.binary_search(i).is_ok() == inside)
            .map(|&i| dist(h.v_template[i as usize], j[Finger::Index.joints()[0]]))
            .collect();
        d.iter().sum::<f64>() / d.len() as f64
    };
    assert!(
        mean(true) < mean(false),
        "thumb pad {} vs {}",
        mean(true),
        mean(false)
    );
}

#[test]
fn each_joint_belongs_to_the_palm_or_the_finger_that_lists_it() {
    assert_eq!(Part::of_joint(0), Some(Part::Palm));
    for f in Finger::ALL {
        for j in f.joints() {
            assert_eq!(Part::of_joint(j), Some(Part::Finger(f)), "joint {j}");
        }
    }
    assert_eq!(Part::of_joint(13).map(Part::name), Some("thumb"));
    assert_eq!(Part::of_joint(7).map(Part::name), Some("little"));
    assert_eq!(Part::of_joint(16), None);
}
