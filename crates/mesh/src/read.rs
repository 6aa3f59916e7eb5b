//! Mesh readers: OBJ (tobj), PLY ascii and binary (ply-rs-bw), STL (stl_io). Polygons are
//! fan-triangulated and vertices with identical coordinates merged, so a triangle soup
//! (STL, or an OBJ written per face) becomes an indexed surface whose topology can be
//! checked. Every failure names the file.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use crate::TriMesh;

/// A file that could not be read as a mesh.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct ReadError {
    pub path: PathBuf,
    pub message: String,
}

fn err(path: &Path, message: impl Into<String>) -> ReadError {
    ReadError {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// Reads an OBJ, PLY or STL file (by extension) and merges duplicate vertices.
/// Coordinates are taken as they are (metres expected; see [`crate::validate`]).
pub fn read(path: &Path) -> Result<TriMesh, ReadError> {
    if !path.is_file() {
        return Err(err(path, "no such file"));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let raw = match ext.as_str() {
        "obj" => read_obj(path)?,
        "ply" => read_ply(path)?,
        "stl" => read_stl(path)?,
        _ => return Err(err(path, "unknown mesh format: use .obj, .ply or .stl")),
    };
    if raw.faces.is_empty() {
        return Err(err(path, "the file holds no triangles"));
    }
    if !raw.indices_in_range() {
        return Err(err(path, "a face refers to a vertex that does not exist"));
    }
    Ok(merge_duplicate_vertices(&raw))
}

fn read_obj(path: &Path) -> Result<TriMesh, ReadError> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj(path, &opts).map_err(|e| err(path, format!("OBJ: {e}")))?;
    let mut m = TriMesh::default();
    for model in models {
        let base = m.vertices.len() as u32;
        let p = &model.mesh.positions;
        m.vertices.extend(
            p.chunks_exact(3)
                .map(|c| [f64::from(c[0]), f64::from(c[1]), f64::from(c[2])]),
        );
        m.faces.extend(
            model
                .mesh
                .indices
                .chunks_exact(3)
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }
    Ok(m)
}

fn read_ply(path: &Path) -> Result<TriMesh, ReadError> {
    use ply_rs_bw::ply::Property;
    let f = File::open(path).map_err(|e| err(path, e.to_string()))?;
    let mut r = BufReader::new(f);
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let ply = parser
        .read_ply(&mut r)
        .map_err(|e| err(path, format!("PLY: {e} (truncated or malformed file?)")))?;
    let scalar = |p: &Property| -> Option<f64> {
        Some(match p {
            Property::Char(v) => f64::from(*v),
            Property::UChar(v) => f64::from(*v),
            Property::Short(v) => f64::from(*v),
            Property::UShort(v) => f64::from(*v),
            Property::Int(v) => f64::from(*v),
            Property::UInt(v) => f64::from(*v),
            Property::Float(v) => f64::from(*v),
            Property::Double(v) => *v,
            _ => return None,
        })
    };
    let list = |p: &Property| -> Option<Vec<i64>> {
        Some(match p {
            Property::ListChar(v) => v.iter().map(|&x| i64::from(x)).collect(),
            Property::ListUChar(v) => v.iter().map(|&x| i64::from(x)).collect(),
            Property::ListShort(v) => v.iter().map(|&x| i64::from(x)).collect(),
            Property::ListUShort(v) => v.iter().map(|&x| i64::from(x)).collect(),
            Property::ListInt(v) => v.iter().map(|&x| i64::from(x)).collect(),
            Property::ListUInt(v) => v.iter().map(|&x| i64::from(x)).collect(),
            _ => return None,
        })
    };
    let verts = ply
        .payload
        .get("vertex")
        .ok_or_else(|| err(path, "PLY has no `vertex` element"))?;
    let mut m = TriMesh::default();
    for (i, v) in verts.iter().enumerate() {
        let c = |k: &str| {
            v.get(k)
                .and_then(scalar)
                .ok_or_else(|| err(path, format!("PLY vertex {i} has no numeric `{k}`")))
        };
        m.vertices.push([c("x")?, c("y")?, c("z")?]);
    }
    let faces = ply
        .payload
        .get("face")
        .ok_or_else(|| err(path, "PLY has no `face` element"))?;
    for (i, f) in faces.iter().enumerate() {
        let idx = f
            .get("vertex_indices")
            .or_else(|| f.get("vertex_index"))
            .and_then(list)
            .ok_or_else(|| {
                err(
                    path,
                    format!("PLY face {i} has no integer list `vertex_indices`"),
                )
            })?;
        fan(path, i, &idx, m.vertices.len(), &mut m.faces)?;
    }
    Ok(m)
}

fn fan(
    path: &Path,
    i: usize,
    idx: &[i64],
    nv: usize,
    out: &mut Vec<[u32; 3]>,
) -> Result<(), ReadError> {
    if idx.len() < 3 {
        return Err(err(path, format!("face {i} has {} vertices", idx.len())));
    }
    if let Some(bad) = idx.iter().find(|&&x| x < 0 || x as usize >= nv) {
        return Err(err(
            path,
            format!("face {i} refers to vertex {bad}, but there are {nv}"),
        ));
    }
    for k in 1..idx.len() - 1 {
        out.push([idx[0] as u32, idx[k] as u32, idx[k + 1] as u32]);
    }
    Ok(())
}

fn read_stl(path: &Path) -> Result<TriMesh, ReadError> {
    let f = File::open(path).map_err(|e| err(path, e.to_string()))?;
    let mut r = BufReader::new(f);
    let s = stl_io::read_stl(&mut r).map_err(|e| err(path, format!("STL: {e}")))?;
    let vertices = s
        .vertices
        .iter()
        .map(|v| [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])])
        .collect();
    let faces = s
        .faces
        .iter()
        .map(|t| {
            [
                t.vertices[0] as u32,
                t.vertices[1] as u32,
                t.vertices[2] as u32,
            ]
        })
        .collect();
    Ok(TriMesh::new(vertices, faces))
}

/// Merges vertices with bit-identical coordinates (NaN coordinates are never merged) and
/// drops unused ones.
pub fn merge_duplicate_vertices(m: &TriMesh) -> TriMesh {
    let mut map: HashMap<[u64; 3], u32> = HashMap::with_capacity(m.vertices.len());
    let mut vertices = Vec::with_capacity(m.vertices.len());
    let mut remap = Vec::with_capacity(m.vertices.len());
    for v in &m.vertices {
        // +0.0 and −0.0 are the same point.
        let key = v.map(|x| if x == 0.0 { 0 } else { x.to_bits() });
        let id = if v.iter().any(|x| x.is_nan()) {
            vertices.push(*v);
            (vertices.len() - 1) as u32
        } else {
            *map.entry(key).or_insert_with(|| {
                vertices.push(*v);
                (vertices.len() - 1) as u32
            })
        };
        remap.push(id);
    }
    let faces = m
        .faces
        .iter()
        .map(|f| f.map(|i| remap[i as usize]))
        .collect();
    let mut out = TriMesh::new(vertices, faces);
    out.remove_unused_vertices();
    out
}
