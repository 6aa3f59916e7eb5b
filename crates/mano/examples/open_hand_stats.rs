//! Prints the open hand's statistics and writes its rest and fist meshes:
//! `cargo run -p mano --example open_hand_stats -- OUT_DIR`
fn main() {
    let t = std::time::Instant::now();
    let h = mano::open_hand();
    println!("built in {:.3} s", t.elapsed().as_secs_f64());
    let m = h.rest_mesh();
    let (lo, hi) = m.bounds().unwrap();
    println!("V = {}, F = {}", m.vertices.len(), m.faces.len());
    println!("bounds lo {lo:?} hi {hi:?}");
    println!("topology {:?}", m.topology());
    println!(
        "volume {:.1} cm3, area {:.1} cm2",
        m.signed_volume() * 1e6,
        m.area() * 1e4
    );
    println!("tips {:?}", h.tip_ids);
    let j = h.rest_joints();
    let s = mano::open_hand::skeleton_joints();
    let err = j
        .iter()
        .zip(&s)
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    println!("regressor max err {err:e}");
    let labels = h.part_labels();
    let mut counts = std::collections::BTreeMap::new();
    for l in &labels {
        *counts.entry(format!("{l:?}")).or_insert(0) += 1;
    }
    println!("parts {counts:?}");
    if let Some(dir) = std::env::args().nth(1) {
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir).unwrap();
        mesh::write::obj(&m, &dir.join("rest.obj")).unwrap();
        use tch::{Device, Kind, Tensor};
        let l = mano::HandLayer::new(h, Device::Cpu, Kind::Double, true).unwrap();
        let hp = Tensor::from_slice(&mano::pose::fist(h));
        let z = Tensor::zeros([3], (Kind::Double, Device::Cpu));
        let out = l
            .forward(&mano::HandParams {
                transl: &z,
                global_orient: &z,
                hand_pose: &hp,
                betas: None,
            })
            .unwrap();
        let v: Vec<f64> = Vec::try_from(out.vertices.flatten(0, -1)).unwrap();
        let fist = mesh::TriMesh::new(
            v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            h.faces.clone(),
        );
        mesh::write::obj(&fist, &dir.join("fist.obj")).unwrap();
    }
}
