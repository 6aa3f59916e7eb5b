//! Hand poses as JSON, the format `tpgp hand pose|export` read:
//!
//! ```json
//! [{"transl": [0, 0, 0], "global_orient": [0, 0, 0], "hand_pose": [45 values], "betas": [optional]}]
//! ```
//! A single object is accepted too. Every value must be finite and physically sane:
//! translations within [`MAX_TRANSLATION`] metres of the origin, every axis-angle (the
//! global orientation and each joint's) at most [`MAX_ROTATION`] radians, and each β
//! within ±[`MAX_BETA`].

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{HAND_POSE_DIM, ManoError};

/// The largest translation accepted per axis, metres (a scene is a table top).
pub const MAX_TRANSLATION: f64 = 10.0;
/// The largest axis-angle norm accepted, radians: two full turns.
pub const MAX_ROTATION: f64 = 4.0 * std::f64::consts::PI;
/// The largest |β| accepted (MANO's shape space spans about ±3 in practice).
pub const MAX_BETA: f64 = 10.0;

/// One hand pose: MANO parameters, axis-angles in radians, translation in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    #[serde(default)]
    pub transl: [f64; 3],
    #[serde(default)]
    pub global_orient: [f64; 3],
    pub hand_pose: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub betas: Vec<f64>,
}

impl Pose {
    /// The flat rest hand at the origin.
    pub fn zero() -> Self {
        Self {
            transl: [0.0; 3],
            global_orient: [0.0; 3],
            hand_pose: vec![0.0; HAND_POSE_DIM],
            betas: Vec::new(),
        }
    }

    /// The pose from 51 values `(transl 3, global_orient 3, hand_pose 45)`: the layout of
    /// benchmark files and trajectories. No betas.
    pub fn from_flat(v: &[f64; 51]) -> Self {
        Self {
            transl: [v[0], v[1], v[2]],
            global_orient: [v[3], v[4], v[5]],
            hand_pose: v[6..].to_vec(),
            betas: Vec::new(),
        }
    }

    /// Checks lengths, finiteness and physical ranges; `what` names the pose in errors,
    /// which also name the field and index.
    pub fn validate(&self, what: &str) -> Result<(), String> {
        if self.hand_pose.len() != HAND_POSE_DIM {
            return Err(format!(
                "{what}: hand_pose has {} values, expected 45",
                self.hand_pose.len()
            ));
        }
        let fields: [(&str, &[f64]); 4] = [
            ("transl", &self.transl),
            ("global_orient", &self.global_orient),
            ("hand_pose", &self.hand_pose),
            ("betas", &self.betas),
        ];
        for (name, vals) in fields {
            if let Some(i) = vals.iter().position(|v| !v.is_finite()) {
                return Err(format!(
                    "{what}: {name}[{i}] is {} (NaN or infinite)",
                    vals[i]
                ));
            }
        }
        if let Some(i) = self.transl.iter().position(|t| t.abs() > MAX_TRANSLATION) {
            return Err(format!(
                "{what}: transl[{i}] is {} m, beyond ±{MAX_TRANSLATION} m",
                short(self.transl[i])
            ));
        }
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm(&self.global_orient) > MAX_ROTATION {
            return Err(format!(
                "{what}: global_orient turns {:.3e} rad, beyond {MAX_ROTATION:.2} (two turns)",
                norm(&self.global_orient)
            ));
        }
        if let Some(j) =
            (0..HAND_POSE_DIM / 3).find(|&j| norm(&self.hand_pose[3 * j..3 * j + 3]) > MAX_ROTATION)
        {
            return Err(format!(
                "{what}: hand_pose[{}..{}] (joint {}) turns {:.3e} rad, beyond {MAX_ROTATION:.2} (two turns)",
                3 * j,
                3 * j + 3,
                j + 1,
                norm(&self.hand_pose[3 * j..3 * j + 3])
            ));
        }
        if let Some(i) = self.betas.iter().position(|b| b.abs() > MAX_BETA) {
            return Err(format!(
                "{what}: betas[{i}] is {}, beyond ±{MAX_BETA}",
                short(self.betas[i])
            ));
        }
        Ok(())
    }
}

/// A value for a message: as written when moderate, in exponent form when huge (1e300
/// would print 301 digits).
fn short(x: f64) -> String {
    if x.abs() < 1e6 {
        x.to_string()
    } else {
        format!("{x:.3e}")
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum OneOrMany {
    Many(Vec<Pose>),
    One(Pose),
}

/// Reads a pose file (a list of poses, or one pose).
pub fn load(path: &Path) -> Result<Vec<Pose>, ManoError> {
    let err = |message: String| ManoError::PoseFile {
        path: path.to_owned(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let poses = match serde_json::from_str::<OneOrMany>(&text) {
        Ok(OneOrMany::Many(v)) => v,
        Ok(OneOrMany::One(p)) => vec![p],
        // Re-parse as a list to get serde's precise message (line, column, field).
        Err(_) => serde_json::from_str::<Vec<Pose>>(&text).map_err(|e| err(e.to_string()))?,
    };
    if poses.is_empty() {
        return Err(err("the file holds no pose".into()));
    }
    for (i, p) in poses.iter().enumerate() {
        p.validate(&format!("pose {i}")).map_err(err)?;
    }
    Ok(poses)
}

/// Writes a trajectory as HDF5 (atomically, with the project's checksum): dataset
/// `frames` `[F, 51]` (one [`Pose::from_flat`] row per frame), `start` and `target` `[51]`.
pub fn write_trajectory(
    path: &Path,
    frames: &[[f64; 51]],
    start: &[f64; 51],
    target: &[f64; 51],
) -> Result<(), ManoError> {
    let flat: Vec<f64> = frames.iter().flatten().copied().collect();
    util::h5::write(path, |w| {
        w.f64s("frames", &[frames.len(), 51], &flat)?;
        w.f64s("start", &[51], start)?;
        w.f64s("target", &[51], target)
    })
    .map_err(|e| ManoError::PoseFile {
        path: e.path,
        message: e.message,
    })
}

/// Reads a trajectory: one written by [`write_trajectory`] (its checksum verified) or by
/// another program (h5py: dataset `frames` `[F, 51]`, read as a foreign file). Every
/// frame is checked as [`Pose::validate`] checks a pose; errors name the file and frame.
pub fn read_trajectory(path: &Path) -> Result<Vec<Pose>, ManoError> {
    let fe = |e: util::FileError| ManoError::PoseFile {
        path: e.path,
        message: e.message,
    };
    let r = util::h5::Reader::open_foreign(path).map_err(fe)?;
    let (v, shape) = r.f64s("frames", &[None, Some(51)]).map_err(fe)?;
    r.close().map_err(fe)?;
    if shape[0] == 0 {
        return Err(ManoError::PoseFile {
            path: path.to_owned(),
            message: "dataset `frames` has no frames".into(),
        });
    }
    let poses: Vec<Pose> = v
        .chunks_exact(51)
        .map(|c| Pose::from_flat(&std::array::from_fn(|k| c[k])))
        .collect();
    for (i, p) in poses.iter().enumerate() {
        p.validate(&format!("frame {i}"))
            .map_err(|message| ManoError::PoseFile {
                path: path.to_owned(),
                message,
            })?;
    }
    Ok(poses)
}

/// A closed fist for any model, built from anatomical angles in its rest frames
/// (fingers: MCP 80°, PIP 95°, DIP 55°; the thumb folds over them).
pub fn fist(model: &crate::HandModel) -> [f64; HAND_POSE_DIM] {
    let mut flex = [0.0; 15];
    let abd = [0.0; 15];
    for f in [
        crate::Finger::Index,
        crate::Finger::Middle,
        crate::Finger::Ring,
        crate::Finger::Little,
    ] {
        let [a, b, c] = f.joints();
        flex[a - 1] = 80f64.to_radians();
        flex[b - 1] = 95f64.to_radians();
        flex[c - 1] = 55f64.to_radians();
    }
    flex[12] = 20f64.to_radians();
    flex[13] = 45f64.to_radians();
    flex[14] = 55f64.to_radians();
    model.anatomical_pose(&flex, &abd)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("pose.json");
        std::fs::write(&p, text).unwrap();
        (d, p)
    }

    #[test]
    fn list_and_single_object_both_load() {
        let one = serde_json::to_string(&Pose::zero()).unwrap();
        let (_d, p) = write(&one);
        assert_eq!(load(&p).unwrap(), vec![Pose::zero()]);
        let (_d, p) = write(&format!("[{one},{one}]"));
        assert_eq!(load(&p).unwrap().len(), 2);
    }

    #[test]
    fn bad_poses_are_named() {
        let (_d, p) = write(r#"[{"hand_pose": [0.0, 1.0]}]"#);
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains("pose.json") && e.contains("pose 0") && e.contains("45"),
            "{e}"
        );
        let (_d, p) = write(
            r#"[{"hand_pose": [0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0], "transl": [0, 1e999, 0]}]"#,
        );
        // JSON cannot hold inf: serde rejects the number, naming the file.
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("pose.json"), "{e}");
        let mut nan = Pose::zero();
        nan.transl[1] = f64::NAN;
        let e = nan.validate("pose 3").unwrap_err();
        assert!(e.contains("pose 3") && e.contains("transl[1]"), "{e}");
        // Absurd but finite values are refused too, naming the pose, field and index.
        let mut far = Pose::zero();
        far.transl[2] = 1e300;
        let e = far.validate("pose 1").unwrap_err();
        assert!(e.contains("pose 1") && e.contains("transl[2]"), "{e}");
        let mut spun = Pose::zero();
        spun.global_orient = [0.0, 13.0, 0.0];
        let e = spun.validate("pose 0").unwrap_err();
        assert!(e.contains("global_orient"), "{e}");
        let mut joint = Pose::zero();
        joint.hand_pose[7] = -1e300;
        let e = joint.validate("pose 0").unwrap_err();
        assert!(
            e.contains("hand_pose[6..9]") && e.contains("joint 3"),
            "{e}"
        );
        let mut fat = Pose::zero();
        fat.betas = vec![0.0, 11.0];
        let e = fat.validate("pose 0").unwrap_err();
        assert!(e.contains("betas[1]"), "{e}");
        // The edges of the ranges are fine.
        let mut edge = Pose::zero();
        edge.transl = [10.0, -10.0, 0.0];
        edge.global_orient = [0.0, 0.0, MAX_ROTATION];
        edge.betas = vec![-10.0];
        assert!(edge.validate("edge").is_ok());
        let (_d, p) = write(r#"[{"hand_pose": [], "wrong": 1}]"#);
        let e = load(&p).unwrap_err().to_string();
        assert!(e.contains("wrong"), "{e}");
        let (_d, p) = write("[]");
        assert!(load(&p).is_err());
    }

    #[test]
    fn trajectories_round_trip_ours_and_h5py_style_and_bad_frames_are_named() {
        let d = tempfile::tempdir().unwrap();
        let frames: Vec<[f64; 51]> = (0..4)
            .map(|k| std::array::from_fn(|i| 0.001 * (k * 51 + i) as f64))
            .collect();
        let ours = d.path().join("t.h5");
        write_trajectory(&ours, &frames, &frames[0], &frames[3]).unwrap();
        let back = read_trajectory(&ours).unwrap();
        assert_eq!(back.len(), 4);
        assert_eq!(back[2], Pose::from_flat(&frames[2]));
        assert_eq!(back[2].hand_pose[44], 0.001 * (2 * 51 + 50) as f64);
        // Without our checksum block, as h5py writes it: read as a foreign file.
        let plain = d.path().join("plain.h5");
        util::h5::plain_copy(&ours, &plain).unwrap();
        assert_eq!(read_trajectory(&plain).unwrap(), back);

        let mut bad = frames.clone();
        bad[3][4] = 40.0;
        let p = d.path().join("bad.h5");
        write_trajectory(&p, &bad, &bad[0], &bad[3]).unwrap();
        let e = read_trajectory(&p).unwrap_err().to_string();
        assert!(
            e.contains("bad.h5") && e.contains("frame 3: global_orient turns"),
            "{e}"
        );
        let empty = d.path().join("empty.h5");
        write_trajectory(&empty, &[], &frames[0], &frames[0]).unwrap();
        let e = read_trajectory(&empty).unwrap_err().to_string();
        assert!(e.contains("empty.h5") && e.contains("no frames"), "{e}");
    }
}
