//! One problem on a user's own object: plan it and measure it (`tpgp plan`).

use std::path::Path;

use judge::{Judge, ObjectContext};
use mano::{HandLayer, HandModel};
use tch::{Device, Kind, Tensor};
use tpgp_config::Config;
use tpgp_opt::Status;

use crate::EvalError;
use crate::methods::PlannerKit;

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
    /// The object's judging context the plan was measured with (its exact SDF also
    /// colours renders).
    pub object: ObjectContext,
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
    let grid = sdf::grid::planner_grid(mesh, name, &cfg.grid, cache)?;
    let layer = HandLayer::new(model, device, Kind::Float, true)?;
    let kit = PlannerKit::new(model, &layer, cfg, prior, Vec::new(), device);
    let planner = kit.tpgp_planner(prior, &cfg.jto);
    let row = |v: &[f64; 51]| {
        Tensor::from_slice(v)
            .view([1, 51])
            .to_kind(Kind::Float)
            .to_device(device)
    };
    let field = sdf::GridSdf::new(&[&grid], device, Kind::Float)?;
    let plan = planner.plan_batch(&field, &row(start), &row(target))?;
    let judge = Judge::new(model, cfg)?;
    let ctx = ObjectContext::new(mesh, name, cfg)?;
    let posed = judge.pose(&plan.frames).map_err(|e| {
        EvalError::Input(format!(
            "{name}: the planner produced an unusable trajectory ({:?}): {e}",
            plan.status[0]
        ))
    })?;
    let planned = &posed[0];
    let (s, t) = (
        Tensor::from_slice(start).unsqueeze(0),
        Tensor::from_slice(target).unsqueeze(0),
    );
    let line = judge.pose(&tpgp_opt::mapping::linear(&s, &t, cfg.planner.frames))?;
    let flat: Vec<f64> = Vec::try_from(
        plan.frames
            .get(0)
            .to_device(Device::Cpu)
            .to_kind(Kind::Double)
            .flatten(0, -1),
    )?;
    Ok(CasePlan {
        frames: flat
            .chunks(51)
            .map(|c| std::array::from_fn(|k| c[k]))
            .collect(),
        tpv_cm3: judge.volumes(&ctx, planned)?.tpv_cm3,
        tpv_linear_cm3: judge.volumes(&ctx, &line[0])?.tpv_cm3,
        vertices: planned.vertices.clone(),
        linear_vertices: line[0].vertices.clone(),
        status: plan.status[0].clone(),
        iterations: plan.history[0].len(),
        seconds: plan.seconds,
        object: ctx,
    })
}
