//! GRAB sequences → a benchmark in the project's schema, with TOCH's protocol.
//!
//! Input: the plain-array HDF5 that `scripts/grab_npz.py read` makes from GRAB's pickled
//! npz files (`format = "tpgp-grab-raw"`), and GRAB's folder for the object meshes
//! (`tools/object_meshes/contact_meshes/*.ply`) and the subjects' hand templates.
//!
//! Per sequence (right hand only):
//! 1. 120 → `data.fps` (30) by keeping every 4th frame (the frame rate must be a whole
//!    multiple of `data.fps`).
//! 2. The object's world pose per frame, GRAB's ROW-vector convention:
//!    `v_world = v @ R(global_orient) + transl`, i.e. `Rᵀ v + t` in column form.
//! 3. The grasp frame: the last frame before any corner of the object's bounding box has
//!    moved `data.move_threshold` (5 mm) from frame 0 — the hand holds it, before lifting.
//! 4. The approach starts at the first frame with a hand keypoint (16 joints + 5 tips)
//!    within `data.approach_radius` (15 cm) of the object's vertices; it needs ≥ 3 frames.
//! 5. Benchmark coordinates: GRAB's world is z-up; everything is translated so the
//!    object at rest stands on z = 0, centred over the origin (no rotation).
//! 6. θp from `fullpose` (flat-hand convention, as GRAB's MANO layer), else from the
//!    24 PCA coefficients through the model's `hands_components` (no mean added).
//!    The subject's template (`rhand_vtemp`) only moves the root joint (see
//!    [`crate::recorded`]); when its file is missing the model's root is used and counted.
//!
//! Splits by object (TOCH): test = mug, wineglass, camera, binoculars, fryingpan,
//! toothpaste; val = apple, toothbrush, elephant, hand; the rest train. Train sequences
//! feed only the HPoser corpus (every kept frame's θp); val and test sequences become
//! samples, one object entry per sequence (`{object}@{subject}_{file stem}`, the mesh as
//! it rests in that sequence). Target = grasp + the config's noise; start = the first
//! approach frame; the recorded approach is the ground truth.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mano::HandModel;
use mesh::TriMesh;
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;

use crate::BenchmarkError;
use crate::err;
use crate::motion::Pose51;
use crate::objects;
use crate::recorded::{self, Recorded, RecordedHand, RecordedObject, RecordedSample, named_split};
use crate::schema::Split;
use util::h5::Reader;

pub const RAW_FORMAT: &str = "tpgp-grab-raw";
/// TOCH's test objects.
pub const TEST_OBJECTS: [&str; 6] = [
    "mug",
    "wineglass",
    "camera",
    "binoculars",
    "fryingpan",
    "toothpaste",
];
/// TOCH's validation objects.
pub const VAL_OBJECTS: [&str; 4] = ["apple", "toothbrush", "elephant", "hand"];

/// What happened to each sequence.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct GrabReport {
    pub sequences: usize,
    /// Sequences that became samples (val and test objects).
    pub samples: usize,
    /// Train sequences whose frames went into the corpus.
    pub corpus_sequences: usize,
    pub corpus_poses: usize,
    /// Skipped sequences by reason.
    pub skipped: BTreeMap<String, usize>,
    /// Sequences whose subject template was not found (the model's root joint used).
    pub missing_templates: usize,
}

/// One sequence as read from the raw file.
struct Sequence {
    name: String,
    object: String,
    framerate: f64,
    mesh: PathBuf,
    vtemp: PathBuf,
    hand_orient: Vec<[f64; 3]>,
    hand_transl: Vec<[f64; 3]>,
    /// θp per frame (flat convention).
    hand_pose: Vec<[f64; 45]>,
    obj_orient: Vec<[f64; 3]>,
    obj_transl: Vec<[f64; 3]>,
}

fn rows<const K: usize>(v: &[f64]) -> Vec<[f64; K]> {
    v.chunks(K).map(|c| std::array::from_fn(|k| c[k])).collect()
}

fn read_sequence(
    r: &Reader,
    group: &str,
    grab_dir: &Path,
    model: &HandModel,
) -> Result<Sequence, BenchmarkError> {
    let file = r.group_attr_str(group, "file")?;
    let subject = r.group_attr_str(group, "subject")?;
    let object = r.group_attr_str(group, "object")?;
    let framerate = r.group_attr_f64(group, "framerate")?;
    let mesh = grab_dir.join(r.group_attr_str(group, "object_mesh")?);
    let vtemp = grab_dir.join(r.group_attr_str(group, "rhand_vtemp").unwrap_or_default());
    let (go, s) = r.f64s(&format!("{group}/rhand_global_orient"), &[None, Some(3)])?;
    let n = s[0];
    let (tr, _) = r.f64s(&format!("{group}/rhand_transl"), &[Some(n), Some(3)])?;
    let (oo, _) = r.f64s(
        &format!("{group}/object_global_orient"),
        &[Some(n), Some(3)],
    )?;
    let (ot, _) = r.f64s(&format!("{group}/object_transl"), &[Some(n), Some(3)])?;
    let hand_pose = if r.exists(&format!("{group}/rhand_fullpose")) {
        rows::<45>(
            &r.f64s(&format!("{group}/rhand_fullpose"), &[Some(n), Some(45)])?
                .0,
        )
    } else {
        let (c, cs) = r.f64s(&format!("{group}/rhand_hand_pose"), &[Some(n), None])?;
        let k = cs[1];
        let comps = model.hands_components.as_ref().ok_or_else(|| {
            err(
                &r.path,
                format!("{group} ({file}): only PCA hand poses, and the hand model has no hands_components (use the real MANO model)"),
            )
        })?;
        if k == 0 || k * 45 > comps.len() {
            return Err(err(
                &r.path,
                format!(
                    "{group} ({file}): {k} PCA coefficients, the model has {}",
                    comps.len() / 45
                ),
            ));
        }
        c.chunks(k)
            .map(|row| std::array::from_fn(|d| (0..k).map(|i| row[i] * comps[i * 45 + d]).sum()))
            .collect()
    };
    let stem = Path::new(&file)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| group.replace('/', "_"));
    let seq = Sequence {
        name: format!("{object}@{subject}_{stem}"),
        object,
        framerate,
        mesh,
        vtemp,
        hand_orient: rows(&go),
        hand_transl: rows(&tr),
        hand_pose,
        obj_orient: rows(&oo),
        obj_transl: rows(&ot),
    };
    seq.check()
        .map_err(|m| err(&r.path, format!("{group} ({file}): {m}")))?;
    Ok(seq)
}

impl Sequence {
    /// Frames, frame rate and every recorded pose within physical ranges (those of a
    /// pose file, [`mano::pose::Pose::validate`]); the message names the frame and field.
    fn check(&self) -> Result<(), String> {
        if self.hand_transl.is_empty() {
            return Err("no frames".into());
        }
        if !crate::is_frame_rate(self.framerate) {
            return Err(format!(
                "frame rate {} is not a frame rate (expected 0 < fps ≤ {})",
                self.framerate,
                crate::MAX_FPS
            ));
        }
        for f in 0..self.hand_transl.len() {
            mano::pose::Pose {
                transl: self.hand_transl[f],
                global_orient: self.hand_orient[f],
                hand_pose: self.hand_pose[f].to_vec(),
                betas: Vec::new(),
            }
            .validate(&format!("right hand, frame {f}"))?;
            mano::pose::Pose {
                transl: self.obj_transl[f],
                global_orient: self.obj_orient[f],
                hand_pose: vec![0.0; 45],
                betas: Vec::new(),
            }
            .validate(&format!("object, frame {f}"))?;
        }
        Ok(())
    }
}

/// The raw file opened, its format checked, and its sequences' groups in order.
fn open_raw(raw: &Path) -> Result<(Reader, Vec<String>), BenchmarkError> {
    let r = Reader::open_foreign(raw)?;
    let format = r.attr_str("format").unwrap_or_default();
    if format != RAW_FORMAT {
        return Err(err(
            raw,
            format!(
                "attribute `format` is {format:?}, expected {RAW_FORMAT:?} (make it with `cargo xtask prepare-grab`)"
            ),
        ));
    }
    let mut groups = r.members("seq")?;
    groups.sort_by_key(|g| g.parse::<u64>().unwrap_or(u64::MAX));
    Ok((r, groups))
}

/// Reads and checks every sequence of a raw file as [`prepare`] does, without the
/// meshes and templates it names; returns how many it holds. Every problem is an error
/// naming the file, the sequence and the dataset or frame.
pub fn check_raw(raw: &Path, model: &HandModel) -> Result<usize, BenchmarkError> {
    let (r, groups) = open_raw(raw)?;
    for g in &groups {
        read_sequence(&r, &format!("seq/{g}"), Path::new(""), model)?;
    }
    Ok(groups.len())
}

/// Object vertices at one frame: `Rᵀ v + t` (GRAB's `v @ R + t`).
fn object_at(mesh: &TriMesh, orient: [f64; 3], transl: [f64; 3]) -> TriMesh {
    let rt = mesh::vec3::transpose(&mano::rotation_matrix(orient));
    recorded::transform(mesh, &rt, transl)
}

/// The 8 corners of `m`'s bounding box, as a vertex-only mesh.
fn corners(m: &TriMesh) -> TriMesh {
    let (lo, hi) = m.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
    TriMesh::new(mesh::vec3::box_corners(lo, hi).to_vec(), Vec::new())
}

/// Hand keypoints `[N][21]` of `poses` through the layer.
fn keypoints(
    layer: &mano::HandLayer,
    poses: &[Pose51],
) -> Result<Vec<Vec<[f64; 3]>>, BenchmarkError> {
    let flat: Vec<f64> = poses.iter().flatten().copied().collect();
    let p = Tensor::from_slice(&flat).view([poses.len() as i64, 51]);
    let out = layer.forward_pose(&p)?;
    let k: Vec<f64> = Vec::try_from(out.keypoints.flatten(0, -1))?;
    Ok(k.chunks(63).map(rows::<3>).collect())
}

fn min_distance(points: &[[f64; 3]], verts: &[[f64; 3]]) -> f64 {
    points
        .iter()
        .flat_map(|p| {
            verts
                .iter()
                .map(move |v| (0..3).map(|k| (p[k] - v[k]).powi(2)).sum::<f64>())
        })
        .fold(f64::INFINITY, f64::min)
        .sqrt()
}

/// Reads the GRAB problems from the raw file (the grasp synthesiser's `assemble` makes them a
/// benchmark). `progress(done, total)` after each sequence.
pub fn prepare(
    raw: &Path,
    grab_dir: &Path,
    model: &HandModel,
    cfg: &Config,
    mut progress: impl FnMut(usize, usize),
) -> Result<(Recorded, GrabReport), BenchmarkError> {
    let (r, groups) = open_raw(raw)?;
    let layer = mano::HandLayer::new(model, Device::Cpu, Kind::Double, true)?;
    let model_root = model.rest_joints()[0];
    let mut report = GrabReport {
        sequences: groups.len(),
        ..GrabReport::default()
    };
    let mut meshes: BTreeMap<PathBuf, TriMesh> = BTreeMap::new();
    let mut roots: BTreeMap<PathBuf, Option<[f64; 3]>> = BTreeMap::new();
    let (mut objects, mut samples) = (Vec::new(), Vec::new());
    let (mut corpus, mut corpus_object) = (Vec::new(), Vec::new());
    let skip = |report: &mut GrabReport, why: &str| {
        *report.skipped.entry(why.to_owned()).or_default() += 1;
    };
    for (gi, g) in groups.iter().enumerate() {
        progress(gi, groups.len());
        let seq = read_sequence(&r, &format!("seq/{g}"), grab_dir, model)?;
        let stride = seq.framerate / cfg.data.fps;
        if !(stride >= 1.0 && (stride - stride.round()).abs() < 1e-6) {
            return Err(err(
                raw,
                format!(
                    "{}: frame rate {} is not a whole multiple of data.fps = {}",
                    seq.name, seq.framerate, cfg.data.fps
                ),
            ));
        }
        let stride = stride.round() as usize;
        let split = named_split(&seq.object, &TEST_OBJECTS, &VAL_OBJECTS);
        if !meshes.contains_key(&seq.mesh) {
            let m = mesh::validate::load(&seq.mesh, &Default::default())
                .map_err(|e| err(&seq.mesh, e.to_string()))?
                .mesh;
            meshes.insert(seq.mesh.clone(), m);
        }
        let source = &meshes[&seq.mesh];
        // A subject's template is shared by all its sequences: read it once.
        let root = match roots.get(&seq.vtemp) {
            Some(r) => *r,
            None => {
                let r = if seq.vtemp.is_file() {
                    let t =
                        mesh::read::read(&seq.vtemp).map_err(|e| err(&seq.vtemp, e.to_string()))?;
                    if t.vertices.len() != model.num_vertices() {
                        return Err(err(
                            &seq.vtemp,
                            format!(
                                "a hand template of {} vertices; the model has {}",
                                t.vertices.len(),
                                model.num_vertices()
                            ),
                        ));
                    }
                    Some(model.regress_joints(&t.vertices)[0])
                } else {
                    None
                };
                roots.insert(seq.vtemp.clone(), r);
                r
            }
        };
        if root.is_none() {
            report.missing_templates += 1;
        }
        let root = root.unwrap_or(model_root);
        let frames: Vec<usize> = (0..seq.hand_transl.len()).step_by(stride).collect();
        let rest = object_at(source, seq.obj_orient[0], seq.obj_transl[0]);
        let offset = objects::table_offset(&rest)
            .ok_or_else(|| err(&seq.mesh, "the object mesh has no vertices"))?;
        let eye = mano::rotation_matrix([0.0; 3]);
        let poses: Vec<Pose51> = frames
            .iter()
            .map(|&f| {
                RecordedHand {
                    global_orient: seq.hand_orient[f],
                    transl: seq.hand_transl[f],
                    hand_pose: seq.hand_pose[f],
                    root,
                }
                .to_pose51(&eye, offset, model_root)
            })
            .collect();
        if split == Split::Train {
            // One entry per train object (its mesh as shipped, on the table) for the
            // corpus to point at; no samples.
            let oi = match objects
                .iter()
                .position(|o: &RecordedObject| o.name == seq.object)
            {
                Some(i) => i,
                None => {
                    let off = objects::table_offset(source).unwrap_or([0.0; 3]);
                    objects.push(RecordedObject {
                        name: seq.object.clone(),
                        source: seq.mesh.display().to_string(),
                        split,
                        offset: off,
                        mesh: recorded::transform(source, &eye, off),
                    });
                    objects.len() - 1
                }
            };
            corpus.extend(poses.iter().map(|p| std::array::from_fn(|k| p[6 + k])));
            corpus_object.extend(std::iter::repeat_n(oi as u32, poses.len()));
            report.corpus_sequences += 1;
            report.corpus_poses += poses.len();
            continue;
        }
        // The bounding-box corners as they rest at frame 0, and where frame f puts them.
        let bbox = corners(source);
        let corners_at = |f: usize| object_at(&bbox, seq.obj_orient[f], seq.obj_transl[f]);
        let rest_corners = corners_at(0);
        let moved = |f: usize| {
            corners_at(f)
                .vertices
                .iter()
                .zip(&rest_corners.vertices)
                .any(|(a, b)| mesh::vec3::dist(*a, *b) > cfg.data.move_threshold)
        };
        let Some(lift) = frames.iter().position(|&f| moved(f)) else {
            skip(&mut report, "the object never moves");
            continue;
        };
        if lift == 0 {
            skip(&mut report, "the object moves from the first frame");
            continue;
        }
        let grasp = lift - 1;
        let kp = keypoints(&layer, &poses[..=grasp])?;
        let placed = recorded::transform(&rest, &eye, offset);
        let start = kp
            .iter()
            .position(|k| min_distance(k, &placed.vertices) <= cfg.data.approach_radius)
            .unwrap_or(grasp);
        if grasp < start + 2 {
            skip(&mut report, "fewer than 3 approach frames");
            continue;
        }
        let oi = objects.len();
        objects.push(RecordedObject {
            name: seq.name.clone(),
            source: seq.mesh.display().to_string(),
            split,
            offset,
            mesh: placed,
        });
        samples.push(RecordedSample {
            object: oi,
            gt: poses[grasp],
            start: poses[start],
            approach: Some(poses[start..=grasp].to_vec()),
        });
        report.samples += 1;
    }
    progress(groups.len(), groups.len());
    let recorded = Recorded {
        hand_model: model.name.clone(),
        objects,
        samples,
        corpus,
        corpus_object,
    };
    Ok((recorded, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recorded_values_out_of_physical_range_are_refused_naming_sequence_frame_and_field() {
        assert_eq!(RAW_FORMAT, test_fixtures::grab::RAW_FORMAT);
        let d = tempfile::tempdir().unwrap();
        let ok = d.path().join("ok.h5");
        test_fixtures::grab::raw(&ok, 4, |_, _| {}).unwrap();
        assert_eq!(check_raw(&ok, mano::open_hand()).unwrap(), 1);
        // (dataset, row-major index, value, what the message must say)
        let cases = [
            (
                "rhand_transl",
                7,
                1e3,
                "right hand, frame 2: transl[1] is 1000 m",
            ),
            (
                "object_global_orient",
                3,
                50.0,
                "object, frame 1: global_orient turns",
            ),
            (
                "rhand_fullpose",
                45 * 3 + 4,
                20.0,
                "frame 3: hand_pose[3..6] (joint 2)",
            ),
            (
                "object_transl",
                0,
                -11.0,
                "object, frame 0: transl[0] is -11 m",
            ),
        ];
        for (k, (name, at, value, expect)) in cases.into_iter().enumerate() {
            let p = d.path().join(format!("bad{k}.h5"));
            test_fixtures::grab::raw(&p, 4, |n, v| {
                if n == name {
                    v[at] = value;
                }
            })
            .unwrap();
            let e = check_raw(&p, mano::open_hand()).unwrap_err().to_string();
            assert!(
                e.contains(&format!("bad{k}.h5")) && e.contains("seq/0") && e.contains(expect),
                "{name}: {e}"
            );
        }
        let empty = d.path().join("empty.h5");
        test_fixtures::grab::raw(&empty, 0, |_, _| {}).unwrap();
        let e = check_raw(&empty, mano::open_hand())
            .unwrap_err()
            .to_string();
        assert!(e.contains("empty.h5") && e.contains("no frames"), "{e}");
    }
}
