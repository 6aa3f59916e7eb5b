//! The methods a run can compare, by name, and the one place their planners are built
//! ([`PlannerKit`]): the runner, the performance report and `tpgp plan` all get a
//! method's planner from here.

use hposer::Hposer;
use mano::{HandLayer, HandModel};
use tch::{Device, Tensor};
use tpgp_config::{BendChoice, Config, JtoConfig, PlannerConfig};
use tpgp_opt::{GraspRefiner, Planner, TrajectoryPlanner};

use crate::EvalError;

/// A planning method. TPGP's variants are the paper's ablations (Table III).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Linear interpolation of (θt, θg, θp) from start to target ("Baseline").
    Linear,
    /// TPGP with or without HPoser and JTO.
    Tpgp { hposer: bool, jto: bool },
    /// CHOMP on the same costs, with or without JTO.
    Chomp { jto: bool },
    /// The cross-entropy method over TPGP's (a, l).
    Cem,
    /// GOAL's MNet rolled out from the start to the target (or, with `jto`, to JTO's
    /// refined target), reimplemented and trained on the benchmark's train split.
    Goal { jto: bool },
    /// TOCH's denoised correspondence field of the straight line from the start to the
    /// target, the motion fitted to it; reimplemented and trained on the benchmark's
    /// train split.
    Toch,
    /// TPGP (HPoser + JTO) with the HPoser of latent size N (Table IV).
    TpgpDz(u8),
    /// A grasp refiner alone (Table II): the input target refined, then reached by the
    /// straight line.
    Refined(Refiner),
    /// TPGP with HPoser, its JTO replaced by a refiner's target (Table III's extra rows).
    TpgpRefined(Refiner),
    /// TPGP with HPoser and JTO, planning to a refiner's target (ours: the refiner
    /// first, then JTO from its output).
    TpgpRefinedJto(Refiner),
    /// Ours: TPGP with HPoser (its JTO off) to a refiner's target as a pre-grasp, then
    /// `planner.close_frames` more poses closing onto JTO alone from it
    /// ([`tpgp_opt::PlanThenClose`]).
    TpgpRefinedClose(Refiner),
}

/// The grasp refiners a run can compare (Table II).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Refiner {
    /// JTO (Eq. 7) alone on θ: `jto.iters` Adam steps on C_grasp.
    Jto,
    /// GrabNet's RefineNet, reimplemented and trained on the benchmark's train split.
    RefineNet,
    /// GraspTTA's test-time adaptation to its ContactNet's contact map, reimplemented
    /// and ContactNet trained on the benchmark's train split.
    GraspTta,
    /// ContactOpt's optimisation towards its DeepContact's contact, reimplemented and
    /// DeepContact trained on the benchmark's train split.
    ContactOpt,
}

impl Refiner {
    /// The learned refiners, in table order.
    pub const LEARNED: [Refiner; 3] = [Refiner::RefineNet, Refiner::GraspTta, Refiner::ContactOpt];

    /// Its trained network (`None`: JTO has none).
    pub fn network(self) -> Option<Network> {
        match self {
            Refiner::Jto => None,
            Refiner::RefineNet => Some(Network::RefineNet),
            Refiner::GraspTta => Some(Network::ContactNet),
            Refiner::ContactOpt => Some(Network::DeepContact),
        }
    }
}

/// The networks the learned methods train on a benchmark's train split (our
/// reimplementations).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Network {
    RefineNet,
    /// GraspTTA's.
    ContactNet,
    /// ContactOpt's.
    DeepContact,
    /// GOAL's motion network.
    Mnet,
    /// TOCH's correspondence-field denoiser.
    Toch,
}

impl Network {
    /// Every network, in table order.
    pub const ALL: [Network; 5] = [
        Network::RefineNet,
        Network::ContactNet,
        Network::DeepContact,
        Network::Mnet,
        Network::Toch,
    ];

    /// Its name in messages.
    pub fn label(self) -> &'static str {
        match self {
            Network::RefineNet => "RefineNet",
            Network::ContactNet => "GraspTTA's ContactNet",
            Network::DeepContact => "ContactOpt's DeepContact",
            Network::Mnet => "GOAL's MNet",
            Network::Toch => "TOCH",
        }
    }

    /// Its short name: the method's (`--only`) and its checkpoint folder's.
    pub fn short(self) -> &'static str {
        match self {
            Network::RefineNet => "refinenet",
            Network::ContactNet => "grasptta",
            Network::DeepContact => "contactopt",
            Network::Mnet => "goal",
            Network::Toch => "toch",
        }
    }
}

/// The trained networks of the learned refiners a run was given.
#[derive(Clone, Copy, Default)]
pub struct Trained<'a> {
    pub refinenet: Option<&'a refiners::RefineNet>,
    /// GraspTTA's.
    pub contactnet: Option<&'a refiners::ContactNet>,
    /// ContactOpt's.
    pub deepcontact: Option<&'a refiners::DeepContact>,
    /// GOAL's.
    pub mnet: Option<&'a motion_nets::Mnet>,
    pub toch: Option<&'a motion_nets::Toch>,
}

impl Trained<'_> {
    /// Whether network `n` is here.
    pub fn has(&self, n: Network) -> bool {
        match n {
            Network::RefineNet => self.refinenet.is_some(),
            Network::ContactNet => self.contactnet.is_some(),
            Network::DeepContact => self.deepcontact.is_some(),
            Network::Mnet => self.mnet.is_some(),
            Network::Toch => self.toch.is_some(),
        }
    }

    /// Every network given, by its record name, with its variables.
    pub fn named(&self) -> Vec<(&'static str, Vec<(String, Tensor)>)> {
        use refiners::train::Learner;
        let mut out = Vec::new();
        if let Some(r) = self.refinenet {
            out.push(("refinenet", r.named_tensors()));
        }
        if let Some(r) = self.contactnet {
            out.push(("contactnet", r.named_tensors()));
        }
        if let Some(r) = self.deepcontact {
            out.push(("deepcontact", r.named_tensors()));
        }
        if let Some(r) = self.mnet {
            out.push(("mnet", r.named_tensors()));
        }
        if let Some(r) = self.toch {
            out.push(("toch", r.named_tensors()));
        }
        out
    }
}

impl Method {
    /// Every method this build has, in table order.
    pub const ALL: [Method; 24] = [
        Method::Tpgp {
            hposer: true,
            jto: true,
        },
        Method::Tpgp {
            hposer: true,
            jto: false,
        },
        Method::Tpgp {
            hposer: false,
            jto: true,
        },
        Method::Tpgp {
            hposer: false,
            jto: false,
        },
        Method::Chomp { jto: false },
        Method::Chomp { jto: true },
        Method::Cem,
        Method::Goal { jto: false },
        Method::Goal { jto: true },
        Method::Toch,
        Method::Linear,
        Method::Refined(Refiner::Jto),
        Method::Refined(Refiner::RefineNet),
        Method::TpgpRefined(Refiner::RefineNet),
        Method::TpgpRefinedJto(Refiner::RefineNet),
        Method::TpgpRefinedClose(Refiner::RefineNet),
        Method::Refined(Refiner::GraspTta),
        Method::TpgpRefined(Refiner::GraspTta),
        Method::TpgpRefinedJto(Refiner::GraspTta),
        Method::TpgpRefinedClose(Refiner::GraspTta),
        Method::Refined(Refiner::ContactOpt),
        Method::TpgpRefined(Refiner::ContactOpt),
        Method::TpgpRefinedJto(Refiner::ContactOpt),
        Method::TpgpRefinedClose(Refiner::ContactOpt),
    ];

    pub fn name(self) -> String {
        match self {
            Method::TpgpDz(n) => format!("tpgp-dz{n}"),
            m => m.fixed_name().to_owned(),
        }
    }

    fn fixed_name(self) -> &'static str {
        match self {
            Method::TpgpDz(_) => "tpgp-dz",
            Method::Linear => "linear",
            Method::Tpgp {
                hposer: true,
                jto: true,
            } => "tpgp",
            Method::Tpgp {
                hposer: true,
                jto: false,
            } => "tpgp-nojto",
            Method::Tpgp {
                hposer: false,
                jto: true,
            } => "tpgp-nohposer",
            Method::Tpgp {
                hposer: false,
                jto: false,
            } => "tpgp-nojto-nohposer",
            Method::Chomp { jto: false } => "chomp",
            Method::Chomp { jto: true } => "chomp-jto",
            Method::Cem => "cem",
            Method::Goal { jto: false } => "goal",
            Method::Goal { jto: true } => "goal-jto",
            Method::Toch => "toch",
            Method::Refined(Refiner::Jto) => "jto",
            Method::Refined(Refiner::RefineNet) => "refinenet",
            Method::TpgpRefined(Refiner::Jto) => "tpgp-refined-jto",
            Method::TpgpRefined(Refiner::RefineNet) => "tpgp-refinenet",
            Method::TpgpRefinedJto(Refiner::Jto) => "tpgp-refined-jto-jto",
            Method::TpgpRefinedJto(Refiner::RefineNet) => "tpgp-refinenet-jto",
            Method::TpgpRefinedClose(Refiner::Jto) => "tpgp-refined-jto-close",
            Method::TpgpRefinedClose(Refiner::RefineNet) => "tpgp-refinenet-close",
            Method::Refined(Refiner::GraspTta) => "grasptta",
            Method::TpgpRefined(Refiner::GraspTta) => "tpgp-grasptta",
            Method::TpgpRefinedJto(Refiner::GraspTta) => "tpgp-grasptta-jto",
            Method::TpgpRefinedClose(Refiner::GraspTta) => "tpgp-grasptta-close",
            Method::Refined(Refiner::ContactOpt) => "contactopt",
            Method::TpgpRefined(Refiner::ContactOpt) => "tpgp-contactopt",
            Method::TpgpRefinedJto(Refiner::ContactOpt) => "tpgp-contactopt-jto",
            Method::TpgpRefinedClose(Refiner::ContactOpt) => "tpgp-contactopt-close",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        if let Some(n) = s.strip_prefix("tpgp-dz") {
            return n
                .parse::<u8>()
                .ok()
                .filter(|n| (1..=45).contains(n))
                .map(Method::TpgpDz);
        }
        Self::ALL.into_iter().find(|m| m.name() == s)
    }

    /// A comma-separated list, e.g. `tpgp,linear`; errors list the known names.
    pub fn parse_list(s: &str) -> Result<Vec<Self>, String> {
        let mut out = Vec::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let m = Self::parse(part).ok_or_else(|| {
                let known: Vec<String> = Self::ALL
                    .iter()
                    .map(|m| m.name())
                    .chain(std::iter::once("tpgp-dzN".to_owned()))
                    .collect();
                format!("unknown method `{part}`; known: {}", known.join(", "))
            })?;
            if !out.contains(&m) {
                out.push(m);
            }
        }
        if out.is_empty() {
            return Err("no methods given".into());
        }
        Ok(out)
    }

    pub fn uses_hposer(self) -> bool {
        matches!(
            self,
            Method::Tpgp { hposer: true, .. }
                | Method::TpgpRefined(_)
                | Method::TpgpRefinedJto(_)
                | Method::TpgpRefinedClose(_)
        )
    }

    /// The refiner the method uses, if any.
    pub fn refiner(self) -> Option<Refiner> {
        match self {
            Method::Refined(r)
            | Method::TpgpRefined(r)
            | Method::TpgpRefinedJto(r)
            | Method::TpgpRefinedClose(r) => Some(r),
            _ => None,
        }
    }

    /// The trained network the method needs, if any.
    pub fn network(self) -> Option<Network> {
        match self {
            Method::Goal { .. } => Some(Network::Mnet),
            Method::Toch => Some(Network::Toch),
            m => m.refiner().and_then(Refiner::network),
        }
    }

    /// Whether the method needs a trained RefineNet.
    pub fn uses_refinenet(self) -> bool {
        self.refiner() == Some(Refiner::RefineNet)
    }

    /// The latent size of the HPoser checkpoint a Table IV variant needs.
    pub fn dim_z(self) -> Option<u8> {
        match self {
            Method::TpgpDz(n) => Some(n),
            _ => None,
        }
    }
}

/// What every method's planner is made from, built once per run: the differentiable hand
/// on the planning device, JTO's attraction vertices, the config, and the HPoser
/// checkpoints (the default one, and one per latent size for Table IV's variants).
pub struct PlannerKit<'a> {
    pub layer: &'a HandLayer,
    pub cfg: &'a Config,
    pub attraction: Tensor,
    pub prior: Option<&'a Hposer>,
    pub priors_by_dz: Vec<(u8, &'a Hposer)>,
    /// The learned refiners' trained networks, for the methods that use them.
    pub trained: Trained<'a>,
    /// GraspTTA's contact vertices of the hand, on the planning device.
    contact: Tensor,
    /// The TPGP variants' JTO settings: the config's with `enabled` on and off.
    jto: [JtoConfig; 2],
    /// TPGP's pre-shaping (`planner.preshape_open_deg`), when on.
    preshape: Option<tpgp_opt::Preshape>,
    /// The planner config under each `planner.extra_bends` value (empty: one plan),
    /// and with `bend_choice = "initial"` the config of every bend (`approach_bend`
    /// first) with no optimisation step, to rank them.
    bends: Vec<PlannerConfig>,
    probes: Vec<PlannerConfig>,
}

impl<'a> PlannerKit<'a> {
    pub fn new(
        model: &HandModel,
        layer: &'a HandLayer,
        cfg: &'a Config,
        prior: Option<&'a Hposer>,
        priors_by_dz: Vec<(u8, &'a Hposer)>,
        device: Device,
    ) -> Self {
        let jto = |enabled| JtoConfig {
            enabled,
            ..cfg.jto.clone()
        };
        Self {
            layer,
            cfg,
            attraction: tpgp_opt::attraction_vertices(model, cfg.jto.attraction).to_device(device),
            prior,
            priors_by_dz,
            trained: Trained::default(),
            contact: refiners::grasptta::contact_vertices(model).to_device(device),
            jto: [jto(false), jto(true)],
            preshape: tpgp_opt::Preshape::new(model, &cfg.planner),
            bends: cfg
                .planner
                .extra_bends
                .iter()
                .map(|&b| PlannerConfig {
                    approach_bend: b,
                    ..cfg.planner.clone()
                })
                .collect(),
            probes: match cfg.planner.bend_choice {
                _ if cfg.planner.extra_bends.is_empty() => Vec::new(),
                BendChoice::Planned => Vec::new(),
                BendChoice::Initial => std::iter::once(cfg.planner.approach_bend)
                    .chain(cfg.planner.extra_bends.iter().copied())
                    .map(|b| PlannerConfig {
                        approach_bend: b,
                        max_iters: 0,
                        ..cfg.planner.clone()
                    })
                    .collect(),
            },
        }
    }

    /// Checks that every method has the checkpoint it needs.
    pub fn check(&self, methods: &[Method]) -> Result<(), EvalError> {
        if methods.iter().any(|m| m.uses_hposer()) && self.prior.is_none() {
            return Err(EvalError::Input(
                "a method uses HPoser but no checkpoint was given".into(),
            ));
        }
        for n in methods.iter().filter_map(|m| m.network()) {
            if !self.trained.has(n) {
                return Err(EvalError::Input(format!(
                    "a method uses {} but no trained checkpoint was given",
                    n.label()
                )));
            }
        }
        if let Some(n) = methods
            .iter()
            .filter_map(|m| m.dim_z())
            .find(|n| !self.priors_by_dz.iter().any(|(d, _)| d == n))
        {
            return Err(EvalError::Input(format!(
                "method tpgp-dz{n} needs an HPoser checkpoint with dz {n}"
            )));
        }
        Ok(())
    }

    /// TPGP in HPoser's latent space (`prior`) or on θp (`None`), JTO as the config says.
    pub fn tpgp(&self, prior: Option<&'a Hposer>) -> Planner<'a> {
        self.tpgp_with(prior, &self.cfg.jto)
    }

    fn tpgp_with(&self, prior: Option<&'a Hposer>, jto: &'a JtoConfig) -> Planner<'a> {
        self.tpgp_under(&self.cfg.planner, prior, jto)
    }

    fn tpgp_under(
        &self,
        config: &'a PlannerConfig,
        prior: Option<&'a Hposer>,
        jto: &'a JtoConfig,
    ) -> Planner<'a> {
        Planner {
            layer: self.layer,
            config,
            jto,
            attraction: self.attraction.shallow_clone(),
            prior,
            preshape: self.preshape.clone(),
        }
    }

    /// A TPGP variant as the run plans it: once, or once per approach bend
    /// (`planner.extra_bends`, [`tpgp_opt::MultiStart`]).
    pub fn tpgp_planner(
        &'a self,
        prior: Option<&'a Hposer>,
        jto: &'a JtoConfig,
    ) -> Box<dyn TrajectoryPlanner + 'a> {
        if self.bends.is_empty() {
            return Box::new(self.tpgp_with(prior, jto));
        }
        let planners = std::iter::once(&self.cfg.planner)
            .chain(&self.bends)
            .map(|c| self.tpgp_under(c, prior, jto))
            .collect();
        let probes = self
            .probes
            .iter()
            .map(|c| self.tpgp_under(c, prior, jto))
            .collect();
        Box::new(tpgp_opt::MultiStart { planners, probes })
    }

    /// The planner of `method`; `seed` seeds its random draws (CEM's populations).
    pub fn planner(
        &'a self,
        method: Method,
        seed: u64,
    ) -> Result<Box<dyn TrajectoryPlanner + 'a>, EvalError> {
        self.check(&[method])?;
        let cfg = self.cfg;
        Ok(match method {
            Method::Linear => Box::new(baselines::Linear {
                frames: cfg.planner.frames,
            }),
            Method::Tpgp { hposer, jto } => {
                self.tpgp_planner(self.prior.filter(|_| hposer), &self.jto[usize::from(jto)])
            }
            Method::TpgpDz(n) => {
                let p = self
                    .priors_by_dz
                    .iter()
                    .find(|(d, _)| *d == n)
                    .map(|(_, p)| *p);
                self.tpgp_planner(p, &self.cfg.jto)
            }
            // The baselines plan as the paper has them: no pre-shaping (their costs never
            // used it; this keeps it so).
            Method::Chomp { jto } => Box::new(baselines::Chomp {
                tpgp: Planner {
                    preshape: None,
                    ..self.tpgp(None)
                },
                cfg: &cfg.chomp,
                jto,
                covariant: true,
            }),
            Method::Cem => Box::new(baselines::Cem {
                tpgp: Planner {
                    preshape: None,
                    ..self.tpgp(None)
                },
                cfg: &cfg.cem,
                seed,
            }),
            Method::Goal { jto } => {
                let goal = Box::new(motion_nets::GoalPlanner {
                    net: self.trained.mnet.ok_or_else(|| {
                        EvalError::Input("GOAL's MNet needs a trained checkpoint".into())
                    })?,
                    layer: self.layer,
                    frames: cfg.planner.frames,
                });
                if jto {
                    Box::new(tpgp_opt::RefineThenPlan {
                        refiner: self.refiner(Refiner::Jto)?,
                        planner: goal,
                    })
                } else {
                    goal
                }
            }
            Method::Toch => {
                let net = self
                    .trained
                    .toch
                    .ok_or_else(|| EvalError::Input("TOCH needs a trained checkpoint".into()))?;
                // The checkpoint's canonical frame, the one its network was trained in.
                let geom = motion_nets::HandGeometry::new(self.layer, net.config.canonical_scale)
                    .map_err(|e| EvalError::Input(format!("TOCH's hand geometry: {e}")))?;
                Box::new(motion_nets::TochPlanner {
                    net,
                    layer: self.layer,
                    geom,
                    frames: cfg.planner.frames,
                    cfg: &cfg.toch,
                })
            }
            Method::Refined(r) => Box::new(tpgp_opt::RefineThenPlan {
                refiner: self.refiner(r)?,
                planner: Box::new(baselines::Linear {
                    frames: cfg.planner.frames,
                }),
            }),
            Method::TpgpRefined(r) => Box::new(tpgp_opt::RefineThenPlan {
                refiner: self.refiner(r)?,
                planner: self.tpgp_planner(self.prior, &self.jto[0]),
            }),
            Method::TpgpRefinedJto(r) => Box::new(tpgp_opt::RefineThenPlan {
                refiner: self.refiner(r)?,
                planner: self.tpgp_planner(self.prior, &self.jto[1]),
            }),
            Method::TpgpRefinedClose(r) => Box::new(tpgp_opt::PlanThenClose {
                planner: Box::new(tpgp_opt::RefineThenPlan {
                    refiner: self.refiner(r)?,
                    planner: self.tpgp_planner(self.prior, &self.jto[0]),
                }),
                closer: self.refiner(Refiner::Jto)?,
                frames: cfg.planner.close_frames,
            }),
        })
    }

    /// The grasp refiner `r`: JTO alone on θ (the paper's C_grasp, no pre-shaping), the
    /// trained RefineNet, GraspTTA's adaptation with the trained ContactNet, or
    /// ContactOpt's optimisation with the trained DeepContact (its restarts seeded by
    /// the config's seed).
    pub fn refiner(&'a self, r: Refiner) -> Result<Box<dyn GraspRefiner + 'a>, EvalError> {
        Ok(match r {
            Refiner::Jto => Box::new(Planner {
                preshape: None,
                ..self.tpgp_with(None, &self.jto[1])
            }),
            Refiner::RefineNet => Box::new(refiners::Refiner {
                net: self.trained.refinenet.ok_or_else(|| missing(r))?,
                layer: self.layer,
            }),
            Refiner::GraspTta => Box::new(refiners::grasptta::Tta {
                net: self.trained.contactnet.ok_or_else(|| missing(r))?,
                layer: self.layer,
                contact: self.contact.shallow_clone(),
                cfg: &self.cfg.grasptta,
            }),
            Refiner::ContactOpt => Box::new(refiners::contactopt::ContactOpt {
                net: self.trained.deepcontact.ok_or_else(|| missing(r))?,
                layer: self.layer,
                cfg: &self.cfg.contactopt,
                seed: self.cfg.seed,
            }),
        })
    }
}

/// The error of a learned refiner built without its network.
fn missing(r: Refiner) -> EvalError {
    EvalError::Input(format!(
        "{} needs a trained checkpoint",
        r.network().map_or("this refiner", Network::label)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_listed() {
        for m in Method::ALL {
            assert_eq!(Method::parse(&m.name()), Some(m));
        }
        assert_eq!(
            Method::parse_list("tpgp, linear,tpgp").unwrap(),
            vec![
                Method::Tpgp {
                    hposer: true,
                    jto: true
                },
                Method::Linear
            ]
        );
        assert_eq!(Method::parse("tpgp-dz8"), Some(Method::TpgpDz(8)));
        assert_eq!(Method::TpgpDz(8).name(), "tpgp-dz8");
        assert_eq!(Method::parse("tpgp-dz0"), None);
        let e = Method::parse_list("tpgp,gnet").unwrap_err();
        assert_eq!(Method::parse("goal-jto"), Some(Method::Goal { jto: true }));
        assert_eq!(Method::Goal { jto: false }.network(), Some(Network::Mnet));
        assert_eq!(Method::parse("toch"), Some(Method::Toch));
        assert_eq!(Method::Toch.network(), Some(Network::Toch));
        assert!(
            e.contains("`gnet`") && e.contains("chomp-jto") && e.contains("toch"),
            "{e}"
        );
        assert_eq!(
            Method::parse("refinenet"),
            Some(Method::Refined(Refiner::RefineNet))
        );
        assert!(
            Method::parse("tpgp-refinenet").is_some_and(|m| m.uses_hposer() && m.uses_refinenet())
        );
    }

    /// `jto` is JTO alone, then the straight line: the plan ends at exactly what the
    /// refiner returns, starts at the start and moves linearly between; a RefineNet
    /// method without a checkpoint is refused.
    #[test]
    fn a_refiner_method_plans_the_straight_line_to_the_refined_target() {
        let c = test_fixtures::case();
        let cfg = Config::default();
        let kit = PlannerKit::new(
            mano::open_hand(),
            &c.layer,
            &cfg,
            None,
            Vec::new(),
            Device::Cpu,
        );
        let mut touching = c.touching();
        touching[2] -= 0.01;
        let start = Tensor::from_slice(&c.start)
            .view([1, 51])
            .to_kind(tch::Kind::Float);
        let target = Tensor::from_slice(&touching)
            .view([1, 51])
            .to_kind(tch::Kind::Float);
        let field = sdf::GridSdf::new(&[&c.grid], Device::Cpu, tch::Kind::Float).unwrap();
        let plan = kit
            .planner(Method::Refined(Refiner::Jto), 0)
            .unwrap()
            .plan_batch(&field, &start, &target)
            .unwrap();
        let refined = kit
            .refiner(Refiner::Jto)
            .unwrap()
            .refine(&field, &target)
            .unwrap();
        let t = cfg.planner.frames as i64;
        let last = plan.frames.select(1, t);
        assert!(last.allclose(&refined.target, 1e-6, 1e-6, false));
        assert!(plan.frames.select(1, 0).allclose(&start, 1e-6, 1e-6, false));
        let mid = plan.frames.select(1, t / 2);
        assert!(mid.allclose(&((&start + &refined.target) * 0.5), 1e-5, 1e-5, false));
        assert!(f64::try_from((&refined.target - &target).abs().max()).unwrap() > 1e-3);
        assert!(kit.planner(Method::Refined(Refiner::RefineNet), 0).is_err());
    }
}
