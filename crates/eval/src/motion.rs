//! Planned motions as animated glTF ([`motion_gltf`]): a trajectory's closed hand meshes,
//! frames whose hand overlaps the object (TPV's per-frame volume above zero) marked red,
//! the straight line beside it.

use std::path::Path;

use judge::ObjectContext;
use mano::HandModel;
use motion_gltf::{Motion, Scene};

use crate::EvalError;

/// A trajectory's posed vertices (`[F][V]`) as a glTF motion named `name`: its closed
/// hand meshes (the wrist capped, as the metrics see them) and, per frame, whether the
/// hand–object intersection volume (TPV's per-frame term) is above zero.
pub fn motion(
    model: &HandModel,
    ctx: &ObjectContext,
    vertices: &[Vec<[f64; 3]>],
    name: &str,
) -> Result<Motion, EvalError> {
    let meshes: Vec<mesh::TriMesh> = vertices
        .iter()
        .map(|v| metrics::closed_hand(model, v))
        .collect();
    let volumes =
        metrics::penetration_volumes(&meshes, &ctx.voxels).map_err(judge::JudgeError::from)?;
    Ok(Motion {
        name: name.to_owned(),
        marked: volumes.per_frame_cm3.iter().map(|&v| v > 0.0).collect(),
        frames: meshes.into_iter().map(|m| m.vertices).collect(),
    })
}

/// Writes `motions` (e.g. the straight line and a plan) side by side around `object` as a
/// `.glb` file at `fps` frames per second (the trajectories' rate, `data.fps`).
pub fn write(
    path: &Path,
    model: &HandModel,
    object: &mesh::TriMesh,
    motions: Vec<Motion>,
    fps: f64,
) -> Result<(), EvalError> {
    let closed = metrics::closed_hand(model, &model.v_template);
    let scene = Scene {
        object,
        hand_faces: &closed.faces,
        motions,
        fps,
    };
    Ok(motion_gltf::write(path, &scene)?)
}
