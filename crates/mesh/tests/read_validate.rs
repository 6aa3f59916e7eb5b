//! Reading meshes back and refusing bad ones with precise errors.

use mesh::primitives::{cuboid, icosphere};
use mesh::validate::{self, Defect, Options};
use mesh::{TriMesh, read, write};

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn obj_ply_and_stl_round_trip() {
    let d = tmp();
    let m = icosphere([0.01, 0.02, 0.03], 0.05, 2);
    for ext in ["obj", "ply"] {
        let p = d.path().join(format!("s.{ext}"));
        write::by_extension(&m, &p).unwrap();
        let back = read(&p).unwrap();
        // Readers may renumber vertices; faces keep their order and corners.
        assert_eq!(back.faces.len(), m.faces.len(), "{ext}");
        assert_eq!(back.vertices.len(), m.vertices.len(), "{ext}");
        let mut err: f64 = 0.0;
        for (fa, fb) in back.faces.iter().zip(&m.faces) {
            for k in 0..3 {
                let (a, b) = (back.vertices[fa[k] as usize], m.vertices[fb[k] as usize]);
                err = (0..3).map(|c| (a[c] - b[c]).abs()).fold(err, f64::max);
            }
        }
        assert!(err < 1e-7, "{ext}: {err}");
    }
    // STL is a triangle soup: reading must merge the shared corners back together.
    let p = d.path().join("s.stl");
    let tris: Vec<stl_io::Triangle> = m
        .faces
        .iter()
        .map(|f| {
            let v = f.map(|i| {
                let p = m.vertices[i as usize];
                stl_io::Vertex::new([p[0] as f32, p[1] as f32, p[2] as f32])
            });
            stl_io::Triangle {
                normal: stl_io::Normal::new([0.0, 0.0, 0.0]),
                vertices: v,
            }
        })
        .collect();
    stl_io::write_stl(&mut std::fs::File::create(&p).unwrap(), tris.iter()).unwrap();
    let back = read(&p).unwrap();
    assert_eq!(back.vertices.len(), m.vertices.len());
    assert!(back.topology().is_closed_manifold());
    assert!((back.signed_volume() / m.signed_volume() - 1.0).abs() < 1e-6);
}

#[test]
fn a_sound_mesh_passes() {
    let r = validate::check(&icosphere([0.0; 3], 0.05, 3), &Options::default());
    assert!(r.is_valid(), "{:?}", r.defects);
    assert!(r.defects.is_empty());
}

#[test]
fn inverted_mesh_is_an_error_unless_fixing_is_asked() {
    let mut m = cuboid([0.0; 3], [0.1; 3]);
    m.flip_orientation();
    let r = validate::check(&m, &Options::default());
    assert!(
        matches!(r.defects[..], [Defect::InsideOut { .. }]),
        "{:?}",
        r.defects
    );
    assert!(r.error_summary().contains("inside out"));
    let fixed = validate::check(
        &m,
        &Options {
            fix_orientation: true,
            ..Options::default()
        },
    );
    assert!(fixed.is_valid() && fixed.volume > 0.0);
    assert_eq!(fixed.flipped_faces, 12);
    // A few flipped faces are re-oriented consistently too.
    let mut some = cuboid([0.0; 3], [0.1; 3]);
    some.faces[3].swap(1, 2);
    some.faces[7].swap(0, 1);
    assert!(matches!(
        validate::check(&some, &Options::default()).defects[..],
        [Defect::Misoriented { .. }]
    ));
    let fixed = validate::check(
        &some,
        &Options {
            fix_orientation: true,
            ..Options::default()
        },
    );
    assert!(fixed.is_valid(), "{:?}", fixed.defects);
    assert_eq!(fixed.flipped_faces, 2);
}

#[test]
fn missing_face_nan_and_degenerate_faces_are_named() {
    let mut m = cuboid([0.0; 3], [0.1; 3]);
    m.faces.remove(5);
    let r = validate::check(&m, &Options::default());
    assert!(
        r.defects.contains(&Defect::Holes { boundary_edges: 3 }),
        "{:?}",
        r.defects
    );
    assert!(r.error_summary().contains("not closed"));

    let mut m = cuboid([0.0; 3], [0.1; 3]);
    m.vertices[4][1] = f64::NAN;
    let r = validate::check(&m, &Options::default());
    assert_eq!(r.defects, vec![Defect::NonFinite { vertex: 4 }]);

    let mut m = cuboid([0.0; 3], [0.1; 3]);
    m.vertices.push([0.05, 0.05, 0.05]);
    m.faces.push([0, 0, 8]);
    assert!(
        validate::check(&m, &Options::default())
            .defects
            .iter()
            .any(|d| matches!(d, Defect::Degenerate { faces: 1 }))
    );
}

#[test]
fn millimetre_files_are_caught_and_scaled_on_request() {
    let m = icosphere([0.0; 3], 40.0, 2); // a 8 cm ball written in millimetres
    let r = validate::check(&m, &Options::default());
    let msg = r.error_summary();
    assert!(
        msg.contains("millimetres") && msg.contains("--scale 0.001"),
        "{msg}"
    );
    let ok = validate::check(
        &m,
        &Options {
            scale: 0.001,
            ..Options::default()
        },
    );
    assert!(ok.is_valid(), "{:?}", ok.defects);
    assert!((ok.extent - 0.08 * 3f64.sqrt()).abs() < 1e-3);
}

#[test]
fn unreadable_files_name_the_file_and_the_problem() {
    let d = tmp();
    let empty = d.path().join("empty.obj");
    std::fs::write(&empty, "").unwrap();
    let e = read(&empty).unwrap_err().to_string();
    assert!(e.contains("empty.obj") && e.contains("no triangles"), "{e}");

    // A binary PLY cut in the middle of its face list.
    let full = d.path().join("full.ply");
    write::ply(&cuboid([0.0; 3], [0.1; 3]), &full).unwrap();
    let bytes = std::fs::read(&full).unwrap();
    let cut = d.path().join("cut.ply");
    std::fs::write(&cut, &bytes[..bytes.len() - 20]).unwrap();
    let e = read(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.ply") && e.contains("PLY"), "{e}");

    let bad_index = d.path().join("bad.obj");
    std::fs::write(&bad_index, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
    let e = read(&bad_index).unwrap_err().to_string();
    assert!(e.contains("bad.obj"), "{e}");

    let e = read(&d.path().join("missing.stl")).unwrap_err().to_string();
    assert!(
        e.contains("missing.stl") && e.contains("no such file"),
        "{e}"
    );
    let glb = d.path().join("x.glb");
    std::fs::write(&glb, b"glTF").unwrap();
    let e = read(&glb).unwrap_err().to_string();
    assert!(e.contains("unknown mesh format"), "{e}");
}

#[test]
fn duplicate_vertices_are_merged_into_a_closed_surface() {
    // Each face with its own three vertices (as many exporters write).
    let c = cuboid([0.0; 3], [0.1; 3]);
    let soup = TriMesh::new(
        c.faces
            .iter()
            .flat_map(|f| f.map(|i| c.vertices[i as usize]))
            .collect(),
        (0..c.faces.len() as u32)
            .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
            .collect(),
    );
    assert!(!soup.topology().is_closed_manifold());
    let m = mesh::read::merge_duplicate_vertices(&soup);
    assert_eq!(m.vertices.len(), 8);
    assert!(m.topology().is_closed_manifold());
}
