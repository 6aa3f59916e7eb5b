//! Mesh writers. Both write to a temporary file beside the target and rename it into
//! place, so a crash never leaves a half-written mesh under the final name.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::TriMesh;

/// A failed write, naming the file.
pub type WriteError = util::FileError;

fn atomic(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), WriteError> {
    util::atomic::write_with(path, body)
}

/// Wavefront OBJ (1-based indices), vertices with 9 significant digits.
pub fn obj(mesh: &TriMesh, path: &Path) -> Result<(), WriteError> {
    atomic(path, |w| {
        writeln!(
            w,
            "# tpgp-rs: {} vertices, {} faces, metres",
            mesh.vertices.len(),
            mesh.faces.len()
        )?;
        for v in &mesh.vertices {
            writeln!(w, "v {:.9} {:.9} {:.9}", v[0], v[1], v[2])?;
        }
        for f in &mesh.faces {
            writeln!(w, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1)?;
        }
        Ok(())
    })
}

/// Binary little-endian PLY with float vertices and int32 triangle lists.
pub fn ply(mesh: &TriMesh, path: &Path) -> Result<(), WriteError> {
    atomic(path, |w| {
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment tpgp-rs, metres\n\
             element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
             element face {}\nproperty list uchar int vertex_indices\nend_header\n",
            mesh.vertices.len(),
            mesh.faces.len()
        )?;
        for v in &mesh.vertices {
            for c in v {
                w.write_all(&(*c as f32).to_le_bytes())?;
            }
        }
        for f in &mesh.faces {
            w.write_all(&[3u8])?;
            for &i in f {
                w.write_all(&(i as i32).to_le_bytes())?;
            }
        }
        Ok(())
    })
}

/// Writes OBJ or PLY by the file's extension.
pub fn by_extension(mesh: &TriMesh, path: &Path) -> Result<(), WriteError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("ply") => ply(mesh, path),
        Some("obj") => obj(mesh, path),
        _ => Err(WriteError::new(
            path,
            "unknown mesh extension: use .obj or .ply",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::cube;

    #[test]
    fn obj_text_round_trips_by_hand_parse() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.obj");
        obj(&cube(), &p).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let mut v = Vec::new();
        let mut f = Vec::new();
        for line in text.lines() {
            let parts: Vec<&str> = line.split_whitespace().collect();
            match parts.first() {
                Some(&"v") => v.push([0, 1, 2].map(|k| parts[k + 1].parse::<f64>().unwrap())),
                Some(&"f") => f.push([0, 1, 2].map(|k| parts[k + 1].parse::<u32>().unwrap() - 1)),
                _ => {}
            }
        }
        assert_eq!(TriMesh::new(v, f), cube());
    }

    #[test]
    fn ply_has_the_declared_binary_size() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.ply");
        ply(&cube(), &p).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let end = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        assert_eq!(bytes.len() - end, 8 * 12 + 12 * 13);
        assert!(by_extension(&cube(), &dir.path().join("c.stl")).is_err());
    }
}
