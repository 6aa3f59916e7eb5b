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

use hdf5::types::VarLenUnicode;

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
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let r = write_file(model, &tmp).and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|e| hdf5::Error::from(e.to_string().as_str()))
    });
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r.map_err(|e| ferr(path, e.to_string()))
}

fn write_file(m: &HandModel, path: &Path) -> hdf5::Result<()> {
    let f = hdf5::File::create(path)?;
    let v = m.num_vertices();
    let put_f64 = |name: &str, shape: &[usize], data: &[f64]| -> hdf5::Result<()> {
        f.new_dataset::<f64>()
            .shape(shape)
            .create(name)?
            .write_raw(data)
    };
    let put_u32 = |name: &str, shape: &[usize], data: &[u32]| -> hdf5::Result<()> {
        f.new_dataset::<u32>()
            .shape(shape)
            .create(name)?
            .write_raw(data)
    };
    let vt: Vec<f64> = m.v_template.iter().flatten().copied().collect();
    put_f64("v_template", &[v, 3], &vt)?;
    let faces: Vec<u32> = m.faces.iter().flatten().copied().collect();
    put_u32("faces", &[m.faces.len(), 3], &faces)?;
    put_f64("weights", &[v, NUM_JOINTS], &m.weights)?;
    put_f64("J_regressor", &[NUM_JOINTS, v], &m.j_regressor)?;
    f.new_dataset::<i64>()
        .shape([NUM_JOINTS])
        .create("kintree_parents")?
        .write_raw(&PARENTS[..])?;
    put_u32("tip_ids", &[5], &m.tip_ids)?;
    if m.num_betas > 0 {
        put_f64("shapedirs", &[v, 3, m.num_betas], &m.shapedirs)?;
    }
    if let Some(p) = &m.posedirs {
        put_f64("posedirs", &[v, 3, 135], p)?;
    }
    if let Some(c) = &m.hands_components {
        put_f64("hands_components", &[c.len() / 45, 45], c)?;
    }
    put_f64("hands_mean", &[45], &m.hands_mean)?;
    if !m.wrist_ring.is_empty() {
        put_u32("wrist_ring", &[m.wrist_ring.len()], &m.wrist_ring)?;
    }
    let text = |s: &str| {
        s.parse::<VarLenUnicode>()
            .map_err(|e| hdf5::Error::from(e.to_string().as_str()))
    };
    f.new_attr::<VarLenUnicode>()
        .shape(())
        .create("format")?
        .write_scalar(&text(FORMAT)?)?;
    f.new_attr::<i64>()
        .shape(())
        .create("version")?
        .write_scalar(&VERSION)?;
    f.new_attr::<VarLenUnicode>()
        .shape(())
        .create("name")?
        .write_scalar(&text(&m.name)?)?;
    f.new_attr::<VarLenUnicode>()
        .shape(())
        .create("units")?
        .write_scalar(&text("m")?)?;
    f.flush()?;
    // An explicit close: a dropped handle may keep the file open (and locked) for a while.
    f.close()
}

/// Reads and validates a model file; every missing or ill-shaped array is an error
/// naming the file and the dataset.
pub fn load(path: &Path) -> Result<HandModel, ManoError> {
    if !path.is_file() {
        return Err(ferr(path, "no such file"));
    }
    let f = hdf5::File::open(path)
        .map_err(|e| ferr(path, format!("not a readable HDF5 file ({e})")))?;
    let format = f
        .attr("format")
        .and_then(|a| a.read_scalar::<VarLenUnicode>())
        .map(|s| s.as_str().to_owned())
        .unwrap_or_default();
    if format != FORMAT {
        return Err(ferr(
            path,
            format!(
                "attribute `format` is {format:?}, expected {FORMAT:?}: not a tpgp-rs hand model (import a MANO .pkl with `cargo xtask import-mano`)"
            ),
        ));
    }
    let name = f
        .attr("name")
        .and_then(|a| a.read_scalar::<VarLenUnicode>())
        .map(|s| s.as_str().to_owned())
        .unwrap_or_else(|_| path.display().to_string());

    let read = |ds: &str,
                dims: &[Option<usize>],
                required: bool|
     -> Result<Option<(Vec<usize>, hdf5::Dataset)>, ManoError> {
        if !f.link_exists(ds) {
            return if required {
                Err(ferr(path, format!("dataset `{ds}` is missing")))
            } else {
                Ok(None)
            };
        }
        let d = f
            .dataset(ds)
            .map_err(|e| ferr(path, format!("dataset `{ds}`: {e}")))?;
        let shape = d.shape();
        let fits = shape.len() == dims.len()
            && shape
                .iter()
                .zip(dims)
                .all(|(s, e)| e.is_none_or(|e| e == *s));
        if !fits {
            let want: Vec<String> = dims
                .iter()
                .map(|e| e.map_or("*".into(), |e| e.to_string()))
                .collect();
            return Err(ferr(
                path,
                format!(
                    "dataset `{ds}` has shape {shape:?}, expected [{}]",
                    want.join(", ")
                ),
            ));
        }
        Ok(Some((shape, d)))
    };
    let f64s = |d: &hdf5::Dataset, ds: &str| {
        d.read_raw::<f64>()
            .map_err(|e| ferr(path, format!("dataset `{ds}`: {e}")))
    };
    let u32s = |d: &hdf5::Dataset, ds: &str| {
        d.read_raw::<u32>()
            .map_err(|e| ferr(path, format!("dataset `{ds}`: {e}")))
    };

    let (vs, d) =
        read("v_template", &[None, Some(3)], true)?.ok_or_else(|| ferr(path, "v_template"))?;
    let v = vs[0];
    let vt = f64s(&d, "v_template")?;
    let (_, d) = read("faces", &[None, Some(3)], true)?.ok_or_else(|| ferr(path, "faces"))?;
    let faces = u32s(&d, "faces")?;
    let (_, d) = read("weights", &[Some(v), Some(NUM_JOINTS)], true)?
        .ok_or_else(|| ferr(path, "weights"))?;
    let weights = f64s(&d, "weights")?;
    let (_, d) = read("J_regressor", &[Some(NUM_JOINTS), Some(v)], true)?
        .ok_or_else(|| ferr(path, "J_regressor"))?;
    let j_regressor = f64s(&d, "J_regressor")?;
    let (_, d) = read("kintree_parents", &[Some(NUM_JOINTS)], true)?
        .ok_or_else(|| ferr(path, "kintree_parents"))?;
    let parents = d
        .read_raw::<i64>()
        .map_err(|e| ferr(path, format!("dataset `kintree_parents`: {e}")))?;
    if parents != PARENTS {
        return Err(ferr(
            path,
            format!("kintree_parents is {parents:?}; only MANO's tree {PARENTS:?} is supported"),
        ));
    }
    let (_, d) = read("tip_ids", &[Some(5)], true)?.ok_or_else(|| ferr(path, "tip_ids"))?;
    let tips = u32s(&d, "tip_ids")?;
    let (shapedirs, num_betas) = match read("shapedirs", &[Some(v), Some(3), None], false)? {
        Some((s, d)) => (f64s(&d, "shapedirs")?, s[2]),
        None => (Vec::new(), 0),
    };
    let posedirs = match read("posedirs", &[Some(v), Some(3), Some(135)], false)? {
        Some((_, d)) => Some(f64s(&d, "posedirs")?),
        None => None,
    };
    let hands_components = match read("hands_components", &[None, Some(45)], false)? {
        Some((_, d)) => Some(f64s(&d, "hands_components")?),
        None => None,
    };
    let mut hands_mean = [0.0; 45];
    if let Some((_, d)) = read("hands_mean", &[Some(45)], false)? {
        hands_mean.copy_from_slice(&f64s(&d, "hands_mean")?);
    }
    let wrist_ring = match read("wrist_ring", &[None], false)? {
        Some((_, d)) => u32s(&d, "wrist_ring")?,
        None => Vec::new(),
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
    f.close().map_err(|e| ferr(path, e.to_string()))?;
    model.validate().map_err(|e| ferr(path, e.to_string()))?;
    Ok(model)
}
