//! The project's hand-model file: HDF5, one dataset per array, names as in MANO's pickle
//! so that h5py users recognise them.
//!
//! | dataset | type | shape | required |
//! | --- | --- | --- | --- |
//! | `v_template` | f64 | `[V, 3]` metres | yes |
//! | `faces` | u32 | `[F, 3]` counter-clockwise outside | yes |
//! | `weights` | f64 | `[V, 16]` rows sum to 1 | yes |
//! | `J_regressor` | f64 | `[16, V]` (dense) | yes |
//! | `kintree_parents` | i64 | `[16]` must equal MANO's | yes |
//! | `tip_ids` | u32 | `[5]` thumb, index, middle, ring, little | yes |
//! | `shapedirs` | f64 | `[V, 3, NB]` | no |
//! | `posedirs` | f64 | `[V, 3, 135]` | no |
//! | `hands_components` | f64 | `[K, 45]` | no |
//! | `hands_mean` | f64 | `[45]` | no (zeros) |
//! | `wrist_ring` | u32 | `[R]` open-wrist vertex loop | no |
//!
//! Root attributes: `format = "tpgp-hand-model"`, `version = 1`, `name`, `units = "m"`.
//!
//! ```python
//! import h5py; f = h5py.File("open_hand.h5"); f["v_template"][:].shape  # (V, 3)
//! ```

use std::path::Path;

use crate::{HandModel, ManoError, NUM_JOINTS, PARENTS};

pub const FORMAT: &str = "tpgp-hand-model";
pub const VERSION: i64 = 1;

fn ferr(path: &Path, message: impl Into<String>) -> ManoError {
    ManoError::File {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// Writes `model` to `path` (atomically: a temporary file renamed into place).
pub fn save(model: &HandModel, path: &Path) -> Result<(), ManoError> {
    model.validate()?;
    util::h5::write(path, |w| write_file(model, w)).map_err(|e| ferr(path, e.message))
}

fn write_file(m: &HandModel, w: &util::h5::Writer<'_>) -> hdf5::Result<()> {
    let v = m.num_vertices();
    let vt: Vec<f64> = m.v_template.iter().flatten().copied().collect();
    w.f64s("v_template", &[v, 3], &vt)?;
    let faces: Vec<u32> = m.faces.iter().flatten().copied().collect();
    w.u32s("faces", &[m.faces.len(), 3], &faces)?;
    w.f64s("weights", &[v, NUM_JOINTS], &m.weights)?;
    w.f64s("J_regressor", &[NUM_JOINTS, v], &m.j_regressor)?;
    w.array("kintree_parents", &[NUM_JOINTS], &PARENTS[..])?;
    w.u32s("tip_ids", &[5], &m.tip_ids)?;
    if m.num_betas > 0 {
        w.f64s("shapedirs", &[v, 3, m.num_betas], &m.shapedirs)?;
    }
    if let Some(p) = &m.posedirs {
        w.f64s("posedirs", &[v, 3, 135], p)?;
    }
    if let Some(c) = &m.hands_components {
        w.f64s("hands_components", &[c.len() / 45, 45], c)?;
    }
    w.f64s("hands_mean", &[45], &m.hands_mean)?;
    if !m.wrist_ring.is_empty() {
        w.u32s("wrist_ring", &[m.wrist_ring.len()], &m.wrist_ring)?;
    }
    w.attr_str("format", FORMAT)?;
    w.attr("version", &VERSION)?;
    w.attr_str("name", &m.name)?;
    w.attr_str("units", "m")
}

/// Reads and validates a model file; every missing, ill-shaped or non-finite array is an
/// error naming the file and the dataset.
pub fn load(path: &Path) -> Result<HandModel, ManoError> {
    let r = util::h5::Reader::open_foreign(path).map_err(|e| ferr(path, e.message))?;
    let fe = |e: util::FileError| ferr(path, e.message);
    let format = r.attr_str("format").unwrap_or_default();
    if format != FORMAT {
        return Err(ferr(
            path,
            format!(
                "attribute `format` is {format:?}, expected {FORMAT:?}: not a tpgp-rs hand model (import a MANO .pkl with `cargo xtask import-mano`)"
            ),
        ));
    }
    let name = r
        .attr_str("name")
        .unwrap_or_else(|_| path.display().to_string());
    let f64s = |ds: &str, dims: &[Option<usize>]| r.f64s(ds, dims).map_err(fe);
    // An array that may be absent, with its shape.
    type Array = (Vec<f64>, Vec<usize>);
    let optional = |ds: &str, dims: &[Option<usize>]| -> Result<Option<Array>, ManoError> {
        if r.exists(ds) {
            f64s(ds, dims).map(Some)
        } else {
            Ok(None)
        }
    };
    let (vt, vs) = f64s("v_template", &[None, Some(3)])?;
    let v = vs[0];
    let (faces, _) = r.u32s("faces", &[None, Some(3)]).map_err(fe)?;
    let (weights, _) = f64s("weights", &[Some(v), Some(NUM_JOINTS)])?;
    let (j_regressor, _) = f64s("J_regressor", &[Some(NUM_JOINTS), Some(v)])?;
    let (parents, _) = r
        .array::<i64>("kintree_parents", &[Some(NUM_JOINTS)])
        .map_err(fe)?;
    if parents != PARENTS {
        return Err(ferr(
            path,
            format!("kintree_parents is {parents:?}; only MANO's tree {PARENTS:?} is supported"),
        ));
    }
    let (tips, _) = r.u32s("tip_ids", &[Some(5)]).map_err(fe)?;
    let (shapedirs, num_betas) = match optional("shapedirs", &[Some(v), Some(3), None])? {
        Some((d, s)) => (d, s[2]),
        None => (Vec::new(), 0),
    };
    let posedirs = optional("posedirs", &[Some(v), Some(3), Some(135)])?.map(|x| x.0);
    let hands_components = optional("hands_components", &[None, Some(45)])?.map(|x| x.0);
    let mut hands_mean = [0.0; 45];
    if let Some((m, _)) = optional("hands_mean", &[Some(45)])? {
        hands_mean.copy_from_slice(&m);
    }
    let wrist_ring = if r.exists("wrist_ring") {
        r.u32s("wrist_ring", &[None]).map_err(fe)?.0
    } else {
        Vec::new()
    };
    let model = HandModel {
        name,
        v_template: vt.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        faces: faces.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        weights,
        j_regressor,
        shapedirs,
        num_betas,
        posedirs,
        hands_components,
        hands_mean,
        tip_ids: [tips[0], tips[1], tips[2], tips[3], tips[4]],
        wrist_ring,
    };
    r.close().map_err(fe)?;
    model.validate().map_err(|e| ferr(path, e.to_string()))?;
    Ok(model)
}
