//! ContactPose grasps → a benchmark in the project's schema (Contact2Grasp's split).
//!
//! Layout read: `{dir}/full{p}_{use|handoff}/{object}/mano_fits_15.json` and the object
//! models `{objects}/{object}.ply`. Each `mano_fits_15.json` is a list `[left, right]`;
//! an entry is `null` or `{"valid", "pose": [3 + 15], "betas": [10], "mTc"}` with `mTc`
//! either `{"translation": [3], "rotation": [w, x, y, z]}` or a 4×4 matrix. Only the right
//! hand is used.
//!
//! The hand: `pose[0..3]` is the global rotation, `pose[3..18]` the first 15 PCA
//! coefficients, the fit uses `flat_hand_mean = false`, so θp (flat convention) =
//! `coeffs · hands_components[..15] + hands_mean`. MANO's output is mapped into the object
//! frame by `hTm = inv(mTc)` (as ContactPose's `mano_meshes()` does); the fitted β moves
//! only the root joint (see [`crate::recorded`]). Object models in millimetres (a bounding
//! box over 2 m) are scaled to metres. Each object is then put on the table (lowest point
//! z = 0, centred in x and y, no rotation).
//!
//! Splits by object (Contact2Grasp): test = mug, toothpaste, flashlight, stapler; the rest
//! train, which only feed the HPoser corpus. Test grasps become samples: target = grasp +
//! the config's noise, start = the benchmark's rule, approach = the benchmark's reach (ContactPose
//! has no approach motion).

use std::path::{Path, PathBuf};

use mano::HandModel;
use mesh::TriMesh;
use serde_json::Value;
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;

use crate::BenchmarkError;
use crate::err;
use crate::recorded::{
    self, Mat3, Recorded, RecordedHand, RecordedObject, RecordedSample, named_split,
};
use crate::schema::Split;

/// Contact2Grasp's test objects.
pub const TEST_OBJECTS: [&str; 4] = ["mug", "toothpaste", "flashlight", "stapler"];
/// PCA coefficients in `mano_fits_15.json`.
pub const PCA: usize = 15;

/// What was read.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ContactPoseReport {
    pub grasps: usize,
    pub samples: usize,
    pub corpus_poses: usize,
    /// Grasps whose right hand is missing or marked invalid.
    pub invalid_right_hands: usize,
    /// Object models read in millimetres and scaled.
    pub scaled_from_mm: Vec<String>,
}

fn numbers(v: &Value, key: &str, n: usize, path: &Path) -> Result<Vec<f64>, BenchmarkError> {
    let a = v
        .get(key)
        .and_then(Value::as_array)
        .ok_or_else(|| err(path, format!("right hand: no `{key}` array")))?;
    let x: Vec<f64> = a.iter().filter_map(Value::as_f64).collect();
    if x.len() != a.len() || x.len() < n || x.iter().any(|x| !x.is_finite()) {
        return Err(err(
            path,
            format!("right hand: `{key}` must hold at least {n} finite numbers, got {a:?}"),
        ));
    }
    Ok(x)
}

/// `hTm = inv(mTc)` as (rotation, translation).
fn h_t_m(v: &Value, path: &Path) -> Result<(Mat3, [f64; 3]), BenchmarkError> {
    let m = v
        .get("mTc")
        .ok_or_else(|| err(path, "right hand: no `mTc`"))?;
    let (r, t) = if let Some(rows) = m.as_array() {
        let g: Vec<Vec<f64>> = rows
            .iter()
            .map(|r| {
                r.as_array()
                    .map(|r| r.iter().filter_map(Value::as_f64).collect())
            })
            .collect::<Option<_>>()
            .unwrap_or_default();
        if g.len() != 4 || g.iter().any(|r| r.len() != 4) {
            return Err(err(path, "right hand: `mTc` as a matrix must be 4×4"));
        }
        let r: Mat3 = std::array::from_fn(|i| std::array::from_fn(|j| g[i][j]));
        (r, [g[0][3], g[1][3], g[2][3]])
    } else {
        let t = numbers(m, "translation", 3, path)?;
        let q = numbers(m, "rotation", 4, path)?;
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n < 1e-9 {
            return Err(err(path, "right hand: `mTc.rotation` is a zero quaternion"));
        }
        let (w, x, y, z) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
        let r = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        (r, [t[0], t[1], t[2]])
    };
    if r.iter().flatten().chain(&t).any(|x| !x.is_finite()) {
        return Err(err(path, "right hand: `mTc` holds a non-finite value"));
    }
    let rt = mesh::vec3::transpose(&r);
    let ti = mesh::vec3::mat_vec(&rt, t);
    Ok((rt, [-ti[0], -ti[1], -ti[2]]))
}

/// The grasps found under `dir`: (participant folder, object, fits file), sorted.
fn grasp_files(dir: &Path) -> Result<Vec<(String, String, PathBuf)>, BenchmarkError> {
    let list = |d: &Path| -> Result<Vec<PathBuf>, BenchmarkError> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d)
            .map_err(|e| err(d, format!("cannot list the folder: {e}")))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir())
            .collect();
        v.sort();
        Ok(v)
    };
    let mut out = Vec::new();
    for session in list(dir)? {
        let sname = session
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !sname.starts_with("full") {
            continue;
        }
        for obj in list(&session)? {
            let fits = obj.join("mano_fits_15.json");
            if fits.is_file() {
                let oname = obj
                    .file_name()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                out.push((sname.clone(), oname, fits));
            }
        }
    }
    if out.is_empty() {
        return Err(err(
            dir,
            "no full*_*/{object}/mano_fits_15.json files (expected ContactPose's contactpose_data folder)",
        ));
    }
    Ok(out)
}

/// Reads and places an object model (mm → m when its bounding box exceeds 2 m).
fn object_mesh(
    path: &Path,
    report: &mut ContactPoseReport,
) -> Result<(TriMesh, [f64; 3]), BenchmarkError> {
    let raw = mesh::read::read(path).map_err(|e| err(path, e.to_string()))?;
    let (lo, hi) = raw
        .bounds()
        .ok_or_else(|| err(path, "the mesh has no vertices"))?;
    let diag = (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
    let scale = if diag > 2.0 {
        report.scaled_from_mm.push(path.display().to_string());
        1e-3
    } else {
        1.0
    };
    let opts = mesh::validate::Options {
        scale,
        ..Default::default()
    };
    let m = mesh::validate::load(path, &opts)
        .map_err(|e| err(path, e.to_string()))?
        .mesh;
    let off =
        crate::objects::table_offset(&m).ok_or_else(|| err(path, "the mesh has no vertices"))?;
    let eye = mano::rotation_matrix([0.0; 3]);
    Ok((recorded::transform(&m, &eye, off), off))
}

/// The right hand of one `mano_fits_15.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct FitHand {
    /// The fit's global rotation (axis-angle).
    pub global_orient: [f64; 3],
    /// θp in the flat convention: the PCA coefficients through `hands_components`, plus
    /// `hands_mean`.
    pub hand_pose: [f64; 45],
    /// The fit's shape (at least 10 values).
    pub betas: Vec<f64>,
    /// `hTm = inv(mTc)` as (rotation, translation).
    pub h_t_m: (Mat3, [f64; 3]),
}

/// `model`'s PCA basis (`[K × 45]`, K ≥ [`PCA`]): ContactPose's fits are PCA poses.
fn pca_basis(model: &HandModel) -> Result<&[f64], BenchmarkError> {
    let comps = model.hands_components.as_ref().ok_or_else(|| {
        BenchmarkError::Input(format!(
            "hand model `{}` has no hands_components: ContactPose's fits are PCA poses (use the real MANO model)",
            model.name
        ))
    })?;
    if comps.len() < PCA * 45 {
        return Err(BenchmarkError::Input(format!(
            "hand model `{}` has {} PCA components; ContactPose needs {PCA}",
            model.name,
            comps.len() / 45
        )));
    }
    Ok(comps)
}

/// Reads one fits file's right hand through `model`'s PCA basis (which must hold at
/// least [`PCA`] components): `None` when the hand is `null` or marked invalid; an error
/// naming the file for anything malformed or out of a hand's physical ranges.
pub fn read_fits(fits: &Path, model: &HandModel) -> Result<Option<FitHand>, BenchmarkError> {
    let comps = pca_basis(model)?;
    let text = std::fs::read_to_string(fits).map_err(|e| err(fits, format!("cannot read: {e}")))?;
    let json: Value =
        serde_json::from_str(&text).map_err(|e| err(fits, format!("not JSON: {e}")))?;
    let hands = json
        .as_array()
        .filter(|a| a.len() == 2)
        .ok_or_else(|| err(fits, "expected a list of two hands [left, right]"))?;
    let right = &hands[1];
    if right.is_null() || right.get("valid").and_then(Value::as_bool) == Some(false) {
        return Ok(None);
    }
    let pose = numbers(right, "pose", 3 + PCA, fits)?;
    let betas = numbers(right, "betas", 10, fits)?;
    let (a, t) = h_t_m(right, fits)?;
    let mut hand_pose = model.hands_mean;
    for (d, hp) in hand_pose.iter_mut().enumerate() {
        *hp += (0..PCA)
            .map(|i| pose[3 + i] * comps[i * 45 + d])
            .sum::<f64>();
    }
    // Physical ranges, as for a pose file: the fit's wrist, fingers, shape and the
    // object-to-camera translation.
    let global_orient = [pose[0], pose[1], pose[2]];
    mano::pose::Pose {
        transl: t,
        global_orient,
        hand_pose: hand_pose.to_vec(),
        betas: betas.clone(),
    }
    .validate("right hand")
    .map_err(|m| err(fits, m))?;
    Ok(Some(FitHand {
        global_orient,
        hand_pose,
        betas,
        h_t_m: (a, t),
    }))
}

/// Reads the ContactPose problems (`objects_dir` holds `{object}.ply`; the grasp
/// synthesiser's `assemble` makes them a benchmark).
pub fn prepare(
    dir: &Path,
    objects_dir: &Path,
    model: &HandModel,
    cfg: &Config,
) -> Result<(Recorded, ContactPoseReport), BenchmarkError> {
    // Refuse a model without the basis before reading any file.
    pca_basis(model)?;
    let layer = mano::HandLayer::new(model, Device::Cpu, Kind::Double, true)?;
    let model_root = model.rest_joints()[0];
    let mut report = ContactPoseReport::default();
    // Start poses: one draw sequence for the whole dataset, in file order.
    let mut rng = util::SplitMix(cfg.seed ^ util::hash_str("contactpose-starts"));
    let (mut objects, mut samples) = (Vec::<RecordedObject>::new(), Vec::new());
    let (mut corpus, mut corpus_object) = (Vec::new(), Vec::new());
    for (_session, object, fits) in grasp_files(dir)? {
        report.grasps += 1;
        let Some(FitHand {
            global_orient,
            hand_pose,
            betas,
            h_t_m: (a, t),
        }) = read_fits(&fits, model)?
        else {
            report.invalid_right_hands += 1;
            continue;
        };
        let nb = model.num_betas.min(10);
        let b = Tensor::from_slice(&betas[..nb]).unsqueeze(0);
        let z3 = Tensor::zeros([1, 3], (Kind::Double, Device::Cpu));
        let out = layer.forward(&mano::HandParams {
            transl: &z3,
            global_orient: &z3,
            hand_pose: &Tensor::zeros([1, 45], (Kind::Double, Device::Cpu)),
            betas: (nb > 0).then_some(&b),
        })?;
        let j0: Vec<f64> = Vec::try_from(out.joints.select(1, 0).flatten(0, -1))?;
        let oi = match objects.iter().position(|o| o.name == object) {
            Some(i) => i,
            None => {
                let path = objects_dir.join(format!("{object}.ply"));
                let (mesh, offset) = object_mesh(&path, &mut report)?;
                objects.push(RecordedObject {
                    name: object.clone(),
                    source: path.display().to_string(),
                    split: named_split(&object, &TEST_OBJECTS, &[]),
                    offset,
                    mesh,
                });
                objects.len() - 1
            }
        };
        let off = objects[oi].offset;
        let gt = RecordedHand {
            global_orient,
            transl: [0.0; 3],
            hand_pose,
            root: [j0[0], j0[1], j0[2]],
        }
        .to_pose51(&a, [0, 1, 2].map(|k| t[k] + off[k]), model_root);
        if objects[oi].split == Split::Train {
            corpus.push(std::array::from_fn(|k| gt[6 + k]));
            corpus_object.push(oi as u32);
            report.corpus_poses += 1;
            continue;
        }
        samples.push(RecordedSample {
            object: oi,
            gt,
            start: recorded::start_for(&gt, &objects[oi].mesh, model, cfg, &mut rng),
            approach: None,
        });
        report.samples += 1;
    }
    let recorded = Recorded {
        hand_model: model.name.clone(),
        objects,
        samples,
        corpus,
        corpus_object,
    };
    Ok((recorded, report))
}
