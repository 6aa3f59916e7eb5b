//! Objects of a benchmark, placed on the table: z up, the lowest point on the table top
//! z = 0, the bounding box centred over the origin in x and y.

use std::path::Path;

use mesh::TriMesh;

use crate::BenchmarkError;

/// One object, in benchmark coordinates.
#[derive(Debug, Clone)]
pub struct Object {
    pub name: String,
    /// `procedural:{name}` or the mesh file it was read from.
    pub source: String,
    /// Translation added to the source's vertices to place it (zero for procedural ones).
    pub offset: [f64; 3],
    pub mesh: TriMesh,
}

impl Object {
    /// Centre of the bounding box (the "object centre" of the start-pose rule).
    pub fn centre(&self) -> [f64; 3] {
        bbox_centre(&self.mesh)
    }
}

/// Centre of `mesh`'s bounding box (the origin for an empty mesh).
pub fn bbox_centre(mesh: &TriMesh) -> [f64; 3] {
    let (lo, hi) = mesh.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
    [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]))
}

/// The translation that puts `mesh` on the table: lowest point on z = 0, bounding box
/// centred over the origin in x and y; `None` for an empty mesh.
pub fn table_offset(mesh: &TriMesh) -> Option<[f64; 3]> {
    let (lo, hi) = mesh.bounds()?;
    Some([-0.5 * (lo[0] + hi[0]), -0.5 * (lo[1] + hi[1]), -lo[2]])
}

/// The embedded default set ([`sdf::objects::default_set`]) for a seed.
pub fn procedural(seed: u64) -> Vec<Object> {
    sdf::objects::default_set(seed)
        .into_iter()
        .map(|o| Object {
            source: format!("procedural:{}", o.name),
            name: o.name,
            offset: [0.0; 3],
            mesh: o.mesh,
        })
        .collect()
}

/// Every `.obj`, `.ply` and `.stl` directly in `dir` (sorted by name), validated and
/// placed on the table. A mesh that fails validation is an error naming the file.
pub fn from_dir(dir: &Path) -> Result<Vec<Object>, BenchmarkError> {
    let entries = std::fs::read_dir(dir).map_err(|e| BenchmarkError::File {
        path: dir.to_owned(),
        message: format!("cannot list the folder: {e}"),
    })?;
    let mut files: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().is_some_and(|e| {
                    matches!(e.to_ascii_lowercase().to_str(), Some("obj" | "ply" | "stl"))
                })
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(BenchmarkError::File {
            path: dir.to_owned(),
            message: "no .obj, .ply or .stl meshes in this folder".into(),
        });
    }
    files.iter().map(|p| from_file(p)).collect()
}

/// One mesh file, validated and placed on the table.
pub fn from_file(path: &Path) -> Result<Object, BenchmarkError> {
    let r = mesh::validate::load(path, &Default::default()).map_err(|e| BenchmarkError::File {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    let mut m = r.mesh;
    let offset = table_offset(&m).ok_or_else(|| BenchmarkError::File {
        path: path.to_owned(),
        message: "the mesh has no vertices".into(),
    })?;
    for v in &mut m.vertices {
        for k in 0..3 {
            v[k] += offset[k];
        }
    }
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    Ok(Object {
        name,
        source: path.display().to_string(),
        offset,
        mesh: m,
    })
}
