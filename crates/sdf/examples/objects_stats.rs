//! Builds the default object set, validates each mesh, writes OBJs: `cargo run -p sdf --example objects_stats -- DIR`
fn main() {
    let dir = std::env::args().nth(1).map(std::path::PathBuf::from);
    let t = std::time::Instant::now();
    let set = sdf::objects::default_set(0);
    println!(
        "built {} objects in {:.2} s",
        set.len(),
        t.elapsed().as_secs_f64()
    );
    for o in &set {
        let r = mesh::validate::check(&o.mesh, &Default::default());
        let (lo, hi) = o.mesh.bounds().unwrap();
        println!(
            "{:12} V={:5} vol={:7.1} cm3 size={:?} valid={} {}",
            o.name,
            o.mesh.vertices.len(),
            r.volume * 1e6,
            [0, 1, 2].map(|k| ((hi[k] - lo[k]) * 1000.0).round()),
            r.is_valid(),
            r.defects
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join("; ")
        );
        if let Some(d) = &dir {
            std::fs::create_dir_all(d).unwrap();
            mesh::write::obj(&o.mesh, &d.join(format!("{}.obj", o.name))).unwrap();
        }
    }
}
