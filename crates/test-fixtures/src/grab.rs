//! A raw GRAB file as `scripts/grab_npz.py read` writes it through h5py (plain HDF5, no
//! checksum): one sequence of full-pose frames, for the GRAB reader's tests and the
//! fuzzer's seed.

use std::path::Path;

use hdf5::types::VarLenUnicode;

/// The raw format's `format` attribute (`benchmark::grab::RAW_FORMAT`).
pub const RAW_FORMAT: &str = "tpgp-grab-raw";

/// Writes `frames` frames of one sequence (`seq/0`, object `mug`, 120 fps) to `path`;
/// `edit(dataset, values)` may change a dataset's row-major values before they are
/// written (to make a bad file).
pub fn raw(path: &Path, frames: usize, edit: impl Fn(&str, &mut Vec<f64>)) -> hdf5::Result<()> {
    let text = |v: &str| {
        v.parse::<VarLenUnicode>()
            .map_err(|e| hdf5::Error::from(e.to_string().as_str()))
    };
    let f = hdf5::File::create(path)?;
    f.new_attr::<VarLenUnicode>()
        .create("format")?
        .write_scalar(&text(RAW_FORMAT)?)?;
    let g = f.create_group("seq/0")?;
    for (k, v) in [
        ("file", "s1/mug_pass_1.npz"),
        ("subject", "s1"),
        ("object", "mug"),
        ("object_mesh", "tools/object_meshes/contact_meshes/mug.ply"),
        ("rhand_vtemp", "tools/subject_meshes/male/s1_rhand.ply"),
    ] {
        g.new_attr::<VarLenUnicode>()
            .create(k)?
            .write_scalar(&text(v)?)?;
    }
    g.new_attr::<f64>()
        .create("framerate")?
        .write_scalar(&120.0)?;
    for (name, w, x) in [
        ("rhand_global_orient", 3, 0.1),
        ("rhand_transl", 3, 0.2),
        ("object_global_orient", 3, 0.0),
        ("object_transl", 3, 0.5),
        ("rhand_fullpose", 45, 0.05),
    ] {
        let mut v: Vec<f64> = (0..frames * w).map(|i| x + 1e-3 * i as f64).collect();
        edit(name, &mut v);
        g.new_dataset::<f64>()
            .shape([frames, w])
            .create(name)?
            .write_raw(&v)?;
    }
    f.close()
}
