//! One problem on a user's own object: plan it and measure it (`tpgp plan`).

use std::path::Path;

use mano::{HandLayer, HandModel, HandParams};
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;
use tpgp_opt::{Planner, Status};

use crate::EvalError;
use crate::runner::object_grid;

/// Posed hand vertices per frame.
type Frames = Vec<Vec<[f64; 3]>>;

/// A planned trajectory with what was measured on it.
pub struct CasePlan {
    /// `T + 1` poses (translation, global orient, θp), the last the refined target.
    pub frames: Vec<[f64; 51]>,
    /// Posed hand vertices of every frame.
    pub vertices: Frames,
    /// The same for the straight line between the start and the (unrefined) target.
    pub linear_vertices: Frames,
    pub status: Status,
    pub iterations: usize,
    pub seconds: f64,
    /// TPV of the plan and of the straight line between the same endpoints, cm³.
    pub tpv_cm3: f64,
    pub tpv_linear_cm3: f64,
}

/// Plans `start` → `target` around `mesh` with TPGP (HPoser when `prior` is given, JTO
/// as `cfg.jto` says) and measures TPV against the straight line.
#[allow(clippy::too_many_arguments)]
pub fn plan_case(
    model: &HandModel,
    cfg: &Config,
    mesh: &mesh::TriMesh,
    name: &str,
    start: &[f64; 51],
    target: &[f64; 51],
    prior: Option<&hposer::Hposer>,
    cache: Option<&Path>,
    device: Device,
) -> Result<CasePlan, EvalError> {
    let grid = object_grid(mesh, name, cfg, cache)?;
    let layer = HandLayer::new(model, device, Kind::Float, true)?;
    let planner = Planner {
        layer: &layer,
        planner: &cfg.planner,
        jto: &cfg.jto,
        attraction: tpgp_opt::attraction_vertices(model, cfg.jto.attraction).to_device(device),
        prior,
    };
    let row = |v: &[f64; 51]| {
        Tensor::from_slice(v)
            .view([1, 51])
            .to_kind(Kind::Float)
            .to_device(device)
    };
    let field = sdf::GridSdf::new(&[&grid], device, Kind::Float)?;
    let plan = planner.plan(&field, &row(start), &row(target))?;
    let flat: Vec<f64> = Vec::try_from(
        plan.frames
            .get(0)
            .to_device(Device::Cpu)
            .to_kind(Kind::Double)
            .flatten(0, -1),
    )?;
    if flat.iter().any(|x| !x.is_finite()) {
        return Err(EvalError::Input(format!(
            "{name}: the planner produced a non-finite trajectory ({:?})",
            plan.status[0]
        )));
    }
    let exact = HandLayer::new(model, Device::Cpu, Kind::Double, true)?;
    let vox = metrics::VoxelisedObject::new(mesh, cfg.metrics.voxel_size)?;
    let measure = |f: &Tensor| -> Result<(f64, Frames), EvalError> {
        let o = exact.forward(&HandParams {
            transl: &f.narrow(-1, 0, 3),
            global_orient: &f.narrow(-1, 3, 3),
            hand_pose: &f.narrow(-1, 6, 45),
            betas: None,
        })?;
        let v: Vec<f64> = Vec::try_from(o.vertices.flatten(0, -1))?;
        let frames: Vec<Vec<[f64; 3]>> = v
            .chunks(model.num_vertices() * 3)
            .map(|c| c.chunks(3).map(|x| [x[0], x[1], x[2]]).collect())
            .collect();
        let meshes: Vec<mesh::TriMesh> = frames
            .iter()
            .map(|v| metrics::closed_hand(model, v))
            .collect();
        Ok((metrics::penetration_volumes(&meshes, &vox)?.tpv_cm3, frames))
    };
    let (tpv_cm3, vertices) = measure(&Tensor::from_slice(&flat).view([-1, 51]))?;
    let x = tpgp_opt::mapping::times(cfg.planner.frames, Kind::Double, Device::Cpu).view([-1, 1]);
    let (s, t) = (Tensor::from_slice(start), Tensor::from_slice(target));
    let (tpv_linear_cm3, linear_vertices) =
        measure(&((&t - &s).unsqueeze(0) * x + s.unsqueeze(0)))?;
    Ok(CasePlan {
        frames: flat
            .chunks(51)
            .map(|c| std::array::from_fn(|k| c[k]))
            .collect(),
        vertices,
        linear_vertices,
        status: plan.status[0].clone(),
        iterations: plan.history[0].len(),
        seconds: plan.seconds,
        tpv_cm3,
        tpv_linear_cm3,
    })
}
