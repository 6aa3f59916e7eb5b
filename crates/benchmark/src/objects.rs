//! Objects of a benchmark, placed on the table: z up, the lowest point on the table top
//! z = 0, the bounding box centred over the origin in x and y.

use std::path::Path;

use mesh::TriMesh;

use crate::{BenchmarkError, Split};

/// One object, in benchmark coordinates.
#[derive(Debug, Clone)]
pub struct Object {
    pub name: String,
    /// `procedural:{name}` or the mesh file it was read from.
    pub source: String,
    /// The procedural family; empty for a mesh read from a file.
    pub family: String,
    pub split: Split,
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

/// The split of a family's `i`-th procedural object: of every four, the first is a test
/// object, the second a validation object, the others train; so every family with at
/// least three objects is in every split, and an object keeps its split in larger sets.
pub fn family_split(i: usize) -> Split {
    match i % 4 {
        0 => Split::Test,
        1 => Split::Val,
        _ => Split::Train,
    }
}

/// `per_family` objects of each procedural family ([`sdf::objects::family_set`]) for a
/// seed, with object-level splits by [`family_split`].
pub fn procedural(seed: u64, per_family: usize) -> Vec<Object> {
    sdf::objects::family_set(seed, per_family)
        .into_iter()
        .enumerate()
        .map(|(k, o)| Object {
            source: format!("procedural:{}", o.name),
            name: o.name,
            family: o.family,
            split: family_split(k % per_family.max(1)),
            offset: [0.0; 3],
            mesh: o.mesh,
        })
        .collect()
}

/// The ten fixed, named objects ([`sdf::objects::default_set`]) for a seed, split by
/// [`crate::schema::splits`] on their names: small, well-known shapes for tests.
pub fn named(seed: u64) -> Vec<Object> {
    let set = sdf::objects::default_set(seed);
    let names: Vec<String> = set.iter().map(|o| o.name.clone()).collect();
    set.into_iter()
        .zip(crate::schema::splits(&names))
        .map(|(o, split)| Object {
            source: format!("procedural:{}", o.name),
            name: o.name,
            family: o.family,
            split,
            offset: [0.0; 3],
            mesh: o.mesh,
        })
        .collect()
}

/// Every `.obj`, `.ply` and `.stl` directly in `dir` (sorted by name), validated and
/// placed on the table, split by [`crate::schema::splits`] on their names. A mesh that
/// fails validation is an error naming the file.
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
    let mut objects: Vec<Object> = files
        .iter()
        .map(|p| from_file(p))
        .collect::<Result<_, _>>()?;
    let names: Vec<String> = objects.iter().map(|o| o.name.clone()).collect();
    for (o, s) in objects.iter_mut().zip(crate::schema::splits(&names)) {
        o.split = s;
    }
    Ok(objects)
}

/// One mesh file, validated and placed on the table (split: train).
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
        family: String::new(),
        split: Split::Train,
        offset,
        mesh: m,
    })
}
