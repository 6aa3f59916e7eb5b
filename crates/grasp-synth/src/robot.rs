//! Grasps for URDF robot hands (LEAP, Allegro, any tree of revolute joints): each
//! candidate is placed facing the object and closed to contact, and kept only when the
//! exact checks and the PD lift test on the robot's revolute joints accept it.
//!
//! This is GraspIt!'s "auto-grasp" on our geometry and physics, not the human hand's
//! optimiser: per candidate, an approach direction (elevations and counts from `[synth]`:
//! `candidates_per_object` in `elevation_deg`, `top_candidates` in `top_elevation_deg`,
//! azimuth and a roll about the approach uniform), the palm turned to face the object's
//! bounding-box centre and moved in along that line until the open hand's nearest
//! point is `synth.palm_gap[0]` off the surface (bisection on the distance), or less far
//! in where the open hand would reach below `synth.table_clearance` there (it stands
//! off a flat object and reaches down with its fingers); then each
//! finger (a chain from the palm) closes — its closing joints together, as one fraction
//! of their closing limits, swept in sixteenths and the first blocked step bisected —
//! until it presses `synth.robot_press` into the object or
//! comes down to `synth.table_clearance` above the table (a finger stops on the table as
//! on the object), or to the limit where it meets neither. Accepted when, checked on the exact SDF, the
//! deepest hand point is within `synth.max_depth`, the thumb and at least one other
//! finger are within `synth.contact_distance` of the surface (opposition), no hand point
//! is below `synth.table_clearance`, and the lift test succeeds after a straight
//! approach (the open hand 10 cm back along the approach, in over two thirds of
//! `synth.approach_frames`, the fingers closing over the last third).
//!
//! Where that leaves no opposition, the same candidate is closed again with the thumb's
//! base (opposition) joint first and the rest of the thumb after it; where that fails
//! too, or the hand could not be placed, both closings are tried once more with the
//! approach line through the *grasp centre* (where the half-closed thumb and fingers
//! meet) instead of the palm's middle: a big hand on a small object otherwise leaves it
//! under the fingers' roots, out of the thumb's reach. The other ways run only where the
//! first fails, so they add accepted grasps and never take one away; each accepted
//! grasp records how it was made.
//!
//! What the hand is — its palm, fingers, thumb, palm normal and closing joints — is read
//! from its kinematics alone ([`robot_hand::RobotHand::palm`], `fingers`). Placing and closing
//! take distances at points sampled on every collision solid ([`SAMPLE_SPACING`] apart,
//! thinned to one per cell of that size); the acceptance checks at every sample and
//! every solid vertex.

use std::collections::BTreeMap;
use std::time::Instant;

use benchmark::Object;
use judge::ObjectContext;
use mesh::vec3::{add, cross, dot, mat_vec, normalize, scale, sub};
use rayon::prelude::*;
use robot_hand::RobotHand;
use sim::{HandFrame, RobotRig};
use tpgp_config::Config;

use crate::SynthError;

/// Spacing of the points sampled on the hand's solids for the distance checks, metres.
pub const SAMPLE_SPACING: f64 = 0.004;

/// How far back along the approach the test's reach starts, metres.
pub const REACH_BACK: f64 = 0.10;

/// An accepted robot grasp.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RobotGrasp {
    /// Object coordinates: wrist translation, wrist axis-angle, joint angles (the
    /// hand's degrees of freedom in its file's order).
    pub pose: Vec<f64>,
    /// Unit direction from the object centre toward the hand.
    pub approach_dir: [f64; 3],
    /// The reach the lift test followed: `synth.approach_frames + 1` poses.
    pub approach: Vec<Vec<f64>>,
    /// Deepest hand point inside the object (exact SDF), mm.
    pub max_depth_mm: f64,
    /// The fingers within `synth.contact_distance` of the surface (and "palm").
    pub contacts: Vec<String>,
    /// The lift test's height gain, cm.
    pub lift_cm: f64,
    /// GraspTTA's simulation displacement of the grasp (the hand's convex pieces fixed,
    /// the object under gravity): after `sim.sd_steps` and after `sim.sd_hold_s`, cm.
    pub sd_cm: f64,
    pub sd_hold_cm: f64,
    /// The approach line ran through the grasp centre (the second placement, tried
    /// where the line through the palm's middle gave no opposition), not the palm's
    /// middle.
    pub placed_at_grasp_centre: bool,
    /// The thumb closed its base (opposition) joint before the rest of it: the second
    /// closing, tried where closing every joint together left no opposition.
    pub thumb_base_first: bool,
}

/// How a candidate was placed and closed.
#[derive(Debug, Clone, Copy)]
struct Closing {
    centred: bool,
    thumb_base_first: bool,
}

/// The outcome of one object.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RobotObjectReport {
    pub object: String,
    pub candidates: usize,
    pub accepted: Vec<RobotGrasp>,
    /// Why candidates were rejected, with counts.
    pub rejected: BTreeMap<String, usize>,
    pub seconds: f64,
}

/// A finger: its rig links and its closing degrees of freedom with their limits.
#[derive(Debug, Clone)]
struct Finger {
    name: String,
    links: Vec<usize>,
    closing: Vec<(usize, f64)>,
}

/// A robot hand ready to grasp: its rig, sampled solids and what its geometry says.
#[derive(Debug, Clone)]
pub struct RobotSynth {
    rig: RobotRig,
    /// Rest points sampled on the solids, per rig link, thinned (placing and closing).
    samples: Vec<(usize, Vec<[f64; 3]>)>,
    /// The same unthinned, every solid's vertices among them (the acceptance checks).
    full: Vec<(usize, Vec<[f64; 3]>)>,
    fingers: Vec<Finger>,
    /// The angles of the open hand (zero, within the limits).
    open: Vec<f64>,
    /// The palm at rest: its normal, finger direction and face
    /// ([`robot_hand::RobotHand::palm`]).
    palm: robot_hand::Palm,
    /// Where the thumb and the fingers meet, at rest, in the palm face's plane
    /// ([`grasp_centre`]).
    grasp_centre: [f64; 3],
}

/// The rejections that send a candidate on to its next way (see `candidate`).
const NO_OPPOSITION: &str = "no opposition";
const OPEN_BELOW_TABLE: &str = "below the table (open)";

/// `n` halvings of [`lo`, `hi`]: where `upper(m)` holds, `m` becomes the upper end,
/// else the lower; the final bracket.
fn bisect(
    mut lo: f64,
    mut hi: f64,
    n: usize,
    mut upper: impl FnMut(f64) -> Result<bool, SynthError>,
) -> Result<(f64, f64), SynthError> {
    for _ in 0..n {
        let m = 0.5 * (lo + hi);
        if upper(m)? {
            hi = m;
        } else {
            lo = m;
        }
    }
    Ok((lo, hi))
}

/// The grasp centre: with every finger half closed (its closing joints halfway from
/// open to their closing limits), the midpoint of the thumb's tip and the other
/// fingertips' mean (a tip: the middle of the finger's last link's samples), moved along
/// the palm normal into the palm face's plane. A small object on the approach line
/// through it sits between the thumb and the fingers, where the line through the palm's
/// middle can leave it under the fingers' roots and out of the thumb's reach.
fn grasp_centre(
    rig: &RobotRig,
    samples: &[(usize, Vec<[f64; 3]>)],
    fingers: &[Finger],
    open: &[f64],
    palm: &robot_hand::Palm,
) -> Result<[f64; 3], SynthError> {
    let mut q = open.to_vec();
    for f in fingers {
        for &(d, e) in &f.closing {
            q[d] = 0.5 * (open[d] + e);
        }
    }
    let frame = rig.frame(&[vec![0.0; 6], q].concat())?;
    let tip = |f: &Finger| -> Option<[f64; 3]> {
        let last = *f.links.last()?;
        let pts = &samples.iter().find(|(k, _)| *k == last)?.1;
        let sum = pts
            .iter()
            .fold([0.0; 3], |a, p| add(a, frame[last].apply(*p)));
        Some(scale(sum, 1.0 / pts.len().max(1) as f64))
    };
    let tips: Vec<[f64; 3]> = fingers.iter().filter_map(tip).collect();
    if tips.len() != fingers.len() || tips.len() < 2 {
        return Err(SynthError::Input(format!(
            "{}: a finger has no collision geometry on its last link",
            rig.hand().path.display()
        )));
    }
    let others = tips[1..].iter().fold([0.0; 3], |a, p| {
        add(a, scale(*p, 1.0 / (tips.len() - 1) as f64))
    });
    let c = scale(add(tips[0], others), 0.5);
    Ok(sub(
        c,
        scale(palm.normal, dot(sub(c, palm.face), palm.normal)),
    ))
}

impl RobotSynth {
    pub fn new(hand: &RobotHand) -> Result<Self, SynthError> {
        let path = hand.path.display().to_string();
        let rig = RobotRig::new(hand)?;
        let n = rig.rig.num_links();
        let mut per_link: Vec<Vec<[f64; 3]>> = vec![Vec::new(); n];
        for (k, m) in rig.solids() {
            per_link[*k].extend(m.surface_samples(SAMPLE_SPACING));
        }
        let full: Vec<(usize, Vec<[f64; 3]>)> = per_link
            .into_iter()
            .enumerate()
            .filter(|(_, p)| !p.is_empty())
            .collect();
        let samples: Vec<(usize, Vec<[f64; 3]>)> = full
            .iter()
            .map(|(k, p)| (*k, mesh::thin(p.iter().copied(), SAMPLE_SPACING)))
            .collect();
        if !samples.iter().any(|(k, _)| *k == 0) {
            return Err(SynthError::Input(format!(
                "{path}: the root link (the palm) has no collision geometry to grasp with"
            )));
        }
        // Fingers and palm as the kinematics say, on the rig's links.
        let fingers: Vec<Finger> = hand
            .fingers()?
            .into_iter()
            .map(|f| {
                let mut links: Vec<usize> =
                    f.links.iter().filter_map(|&i| rig.rig_link(i)).collect();
                links.dedup();
                Finger {
                    name: f.name,
                    links,
                    closing: f.closing,
                }
            })
            .collect();
        let palm = hand.palm()?;
        let open = hand.open_pose();
        let grasp_centre = grasp_centre(&rig, &samples, &fingers, &open, &palm)?;
        Ok(Self {
            rig,
            samples,
            full,
            fingers,
            open,
            palm,
            grasp_centre,
        })
    }

    pub fn rig(&self) -> &RobotRig {
        &self.rig
    }

    /// The palm normal, the fingers' direction and the palm face's middle, at rest.
    pub fn palm(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        (self.palm.normal, self.palm.finger_dir, self.palm.face)
    }

    /// The fingers' names (the thumb first) and their rig links.
    pub fn fingers(&self) -> Vec<(String, Vec<usize>)> {
        self.fingers
            .iter()
            .map(|f| (f.name.clone(), f.links.clone()))
            .collect()
    }

    /// The sampled points of `links` (all links: `None`) posed at `frame`: the thinned
    /// set, or with `full` every sample and vertex.
    fn points(&self, frame: &HandFrame, links: Option<&[usize]>, full: bool) -> Vec<[f64; 3]> {
        if full { &self.full } else { &self.samples }
            .iter()
            .filter(|(k, _)| links.is_none_or(|l| l.contains(k)))
            .flat_map(|(k, p)| p.iter().map(|x| frame[*k].apply(*x)))
            .collect()
    }

    /// The wrist rotation (row-major) that turns the palm normal to `-dir` with the
    /// fingers rolled by `roll` about it.
    fn orientation(&self, dir: [f64; 3], roll: f64) -> [[f64; 3]; 3] {
        let n_w = scale(dir, -1.0);
        let e = if n_w[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let u0 = normalize(cross(n_w, e));
        let f_w = add(scale(u0, roll.cos()), scale(cross(n_w, u0), roll.sin()));
        self.palm.facing(n_w, f_w)
    }

    fn pose(&self, rot: &[[f64; 3]; 3], t: [f64; 3], q: &[f64]) -> Vec<f64> {
        let aa = mano::axis_angle(*rot);
        let mut p = vec![t[0], t[1], t[2], aa[0], aa[1], aa[2]];
        p.extend_from_slice(q);
        p
    }

    /// Every candidate of `object`: accepted grasps and the reasons for the rest.
    pub fn object(
        &self,
        object: &Object,
        ctx: &ObjectContext,
        cfg: &Config,
    ) -> Result<RobotObjectReport, SynthError> {
        let t0 = Instant::now();
        let s = &cfg.synth;
        let mut rng = util::SplitMix(
            cfg.seed
                ^ util::hash_str(&object.name)
                ^ util::hash_str(&self.rig.hand().name).rotate_left(17),
        );
        let mut draws = Vec::new();
        for (count, el) in [
            (s.candidates_per_object, s.elevation_deg),
            (s.top_candidates, s.top_elevation_deg),
        ] {
            for _ in 0..count {
                let e = (el[0] + (el[1] - el[0]) * rng.uniform()).to_radians();
                let az = std::f64::consts::TAU * rng.uniform();
                let roll = std::f64::consts::TAU * rng.uniform();
                draws.push(([e.cos() * az.cos(), e.cos() * az.sin(), e.sin()], roll));
            }
        }
        let shape = ctx.shape()?;
        let results: Vec<Result<Result<RobotGrasp, String>, SynthError>> = draws
            .par_iter()
            .map(|&(dir, roll)| self.candidate(object, ctx, shape, cfg, dir, roll))
            .collect();
        let mut accepted = Vec::new();
        let mut rejected = BTreeMap::new();
        for r in results {
            match r? {
                Ok(g) => accepted.push(g),
                Err(why) => *rejected.entry(why).or_insert(0) += 1,
            }
        }
        Ok(RobotObjectReport {
            object: object.name.clone(),
            candidates: draws.len(),
            accepted,
            rejected,
            seconds: t0.elapsed().as_secs_f64(),
        })
    }

    /// One candidate: `Ok(Err(reason))` when it is rejected. Tried in up to four ways
    /// until one is accepted — the approach line through the palm face's middle, then
    /// through the grasp centre ([`grasp_centre`]); on each, the fingers closed
    /// all joints together, then the thumb's base first — each next way only where the
    /// last left the thumb or the fingers off the object (no opposition) or the hand
    /// could not be placed; the reason reported is the last way's.
    #[allow(clippy::too_many_arguments)]
    fn candidate(
        &self,
        object: &Object,
        ctx: &ObjectContext,
        shape: &sim::ObjectShape,
        cfg: &Config,
        dir: [f64; 3],
        roll: f64,
    ) -> Result<Result<RobotGrasp, String>, SynthError> {
        let mut result = Err(String::new());
        for centred in [false, true] {
            result = self.placed(object, ctx, shape, cfg, dir, roll, centred)?;
            if !matches!(&result, Err(why) if why == NO_OPPOSITION || why == OPEN_BELOW_TABLE) {
                break;
            }
        }
        Ok(result)
    }

    /// A candidate with the approach line through the palm face's middle or, `centred`,
    /// through the grasp centre.
    #[allow(clippy::too_many_arguments)]
    fn placed(
        &self,
        object: &Object,
        ctx: &ObjectContext,
        shape: &sim::ObjectShape,
        cfg: &Config,
        dir: [f64; 3],
        roll: f64,
        centred: bool,
    ) -> Result<Result<RobotGrasp, String>, SynthError> {
        let s = &cfg.synth;
        let rot = self.orientation(dir, roll);
        let centre = object.centre();
        let aim = if centred {
            self.grasp_centre
        } else {
            self.palm.face
        };
        let face = mat_vec(&rot, aim);
        let wrist = |dist: f64| sub(add(centre, scale(dir, dist)), face);
        // The nearest distance to the object and the lowest height of the hand's points.
        let nearest =
            |t: [f64; 3], q: &[f64], links: Option<&[usize]>| -> Result<(f64, f64), SynthError> {
                let frame = self.rig.frame(&self.pose(&rot, t, q))?;
                let pts = self.points(&frame, links, false);
                // The height on every point (cheap), as the acceptance check takes it.
                let low = self
                    .points(&frame, links, true)
                    .iter()
                    .map(|p| p[2])
                    .fold(f64::INFINITY, f64::min);
                let d = ctx
                    .exact
                    .distance_many(&pts)
                    .into_iter()
                    .fold(f64::INFINITY, f64::min);
                Ok((d, low))
            };
        // In along the line until the open hand is `palm_gap` off the surface.
        let gap = s.palm_gap[0];
        let (lo, hi) = object.mesh.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
        let mut far = 0.5 * dot(sub(hi, lo), sub(hi, lo)).sqrt() + 0.3;
        if nearest(wrist(far), &self.open, None)?.0 < gap {
            return Ok(Err("no clear start".into()));
        }
        far = bisect(0.0, far, 30, |m| {
            Ok(nearest(wrist(m), &self.open, None)?.0 >= gap)
        })?
        .1;
        // Where that leaves the open hand under the table top, back out along the line
        // until it clears it (a hand over a flat object stands off it and reaches down
        // with its fingers).
        let clear = |dist: f64| -> Result<bool, SynthError> {
            Ok(nearest(wrist(dist), &self.open, None)?.1 >= s.table_clearance)
        };
        if !clear(far)? {
            if !clear(far + 0.3)? {
                return Ok(Err(OPEN_BELOW_TABLE.into()));
            }
            far = bisect(far, far + 0.3, 20, clear)?.1;
        }
        let t = wrist(far);
        // Close each finger until it presses `robot_press` into the object or reaches
        // the table (`table_clearance` above it), or to its limit: the closing joints of
        // `dofs` together, as one fraction, from their values in `q`.
        let close =
            |q: &mut Vec<f64>, f: &Finger, dofs: &[(usize, f64)]| -> Result<(), SynthError> {
                let from = q.clone();
                let at = |frac: f64| {
                    let mut p = from.clone();
                    for &(d, e) in dofs {
                        p[d] = from[d] + frac * (e - from[d]);
                    }
                    p
                };
                let blocked = |frac: f64| -> Result<bool, SynthError> {
                    let (d, low) = nearest(t, &at(frac), Some(&f.links))?;
                    Ok(-d >= s.robot_press || low < s.table_clearance)
                };
                // Swept in sixteenths (so that a finger never passes through a thin part
                // unseen), then the first blocked step bisected.
                const STEPS: usize = 16;
                let mut frac = 1.0;
                for k in 0..=STEPS {
                    let x = k as f64 / STEPS as f64;
                    if blocked(x)? {
                        let (a, b) = if k == 0 {
                            (0.0, 0.0)
                        } else {
                            ((k as f64 - 1.0) / STEPS as f64, x)
                        };
                        frac = bisect(a, b, 12, blocked)?.0;
                        break;
                    }
                }
                *q = at(frac);
                Ok(())
            };
        // All of a finger's joints together first; where that leaves the thumb short of
        // the object (no opposition), once more with the thumb's base joint (its
        // opposition, nearest the palm) closed before the rest of the thumb.
        // Each finger's closing sees only its own links, which only its own joints move:
        // the other fingers close once, for both ways of closing the thumb.
        let (thumb, others) = self
            .fingers
            .split_first()
            .ok_or_else(|| SynthError::Input("a robot hand without fingers".into()))?;
        let mut rest = self.open.clone();
        for f in others {
            close(&mut rest, f, &f.closing)?;
        }
        let mut result = Err(String::new());
        for thumb_base_first in [false, true] {
            let mut q = rest.clone();
            if thumb_base_first {
                if thumb.closing.len() < 2 {
                    return Ok(result);
                }
                close(&mut q, thumb, &thumb.closing[..1])?;
                close(&mut q, thumb, &thumb.closing[1..])?;
            } else {
                close(&mut q, thumb, &thumb.closing)?;
            }
            let how = Closing {
                centred,
                thumb_base_first,
            };
            result = self.judge(ctx, shape, cfg, dir, t, &rot, &q, how)?;
            if !matches!(&result, Err(why) if why == NO_OPPOSITION) {
                break;
            }
        }
        Ok(result)
    }

    /// The exact checks and the lift test of the closed hand at wrist `t`, `rot`.
    #[allow(clippy::too_many_arguments)]
    fn judge(
        &self,
        ctx: &ObjectContext,
        shape: &sim::ObjectShape,
        cfg: &Config,
        dir: [f64; 3],
        t: [f64; 3],
        rot: &[[f64; 3]; 3],
        q: &[f64],
        how: Closing,
    ) -> Result<Result<RobotGrasp, String>, SynthError> {
        let s = &cfg.synth;
        let pose = self.pose(rot, t, q);
        let frame = self.rig.frame(&pose)?;
        // Exact checks.
        let all = self.points(&frame, None, true);
        if all.iter().any(|p| p[2] < s.table_clearance) {
            return Ok(Err("below the table (closed)".into()));
        }
        let d = ctx.exact.distance_many(&all);
        let deepest = -d.iter().copied().fold(f64::INFINITY, f64::min);
        if deepest > s.max_depth {
            return Ok(Err("too deep".into()));
        }
        let touches = |links: &[usize]| -> Result<bool, SynthError> {
            let pts = self.points(&frame, Some(links), true);
            Ok(ctx
                .exact
                .distance_many(&pts)
                .into_iter()
                .any(|x| x < s.contact_distance))
        };
        let mut contacts = Vec::new();
        if touches(&[0])? {
            contacts.push("palm".to_string());
        }
        for f in &self.fingers {
            if touches(&f.links)? {
                contacts.push(f.name.clone());
            }
        }
        let thumb = contacts.iter().any(|c| c == "thumb");
        let other = contacts.iter().any(|c| c.starts_with("finger"));
        if !(thumb && other) {
            return Ok(Err(NO_OPPOSITION.into()));
        }
        // The lift test after a straight reach.
        let frames = s.approach_frames.max(3);
        let reach = (2 * frames).div_ceil(3);
        let approach: Vec<Vec<f64>> = (0..=frames)
            .map(|i| {
                let a = (i as f64 / reach as f64).min(1.0);
                let c = ((i as f64 - reach as f64) / (frames - reach) as f64).clamp(0.0, 1.0);
                let at = add(t, scale(dir, REACH_BACK * (1.0 - a)));
                let qi: Vec<f64> = self
                    .open
                    .iter()
                    .zip(q)
                    .map(|(o, x)| o + c * (x - o))
                    .collect();
                self.pose(rot, at, &qi)
            })
            .collect();
        let link_frames: Vec<HandFrame> = approach
            .iter()
            .map(|p| self.rig.frame(p))
            .collect::<Result<_, _>>()?;
        let r = sim::lift_test(
            &self.rig.rig,
            &link_frames,
            shape,
            cfg.data.fps,
            &cfg.sim,
            false,
        )?;
        if !r.success {
            return Ok(Err(format!("lift: {:?}", r.outcome)));
        }
        let sd = sim::simulation_displacement(&self.rig.posed_pieces(&frame), shape, &cfg.sim)?;
        Ok(Ok(RobotGrasp {
            pose,
            approach_dir: dir,
            approach,
            max_depth_mm: deepest.max(0.0) * 1e3,
            contacts,
            lift_cm: r.height_gain_cm,
            sd_cm: sd.sd_cm,
            sd_hold_cm: sd.sd_hold_cm,
            placed_at_grasp_centre: how.centred,
            thumb_base_first: how.thumb_base_first,
        }))
    }
}
