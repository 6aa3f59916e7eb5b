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
//! What the hand is — its palm, fingers, thumb, palm normal and closing joints — is read
//! from its kinematics alone ([`robot_hand::RobotHand::palm`], `fingers`). Placing and closing
//! take distances at points sampled on every collision solid ([`SAMPLE_SPACING`] apart,
//! thinned to one per cell of that size); the acceptance checks at every sample and
//! every solid vertex.

use std::collections::{BTreeMap, HashSet};
use std::time::Instant;

use benchmark::Object;
use judge::ObjectContext;
use mesh::vec3::{add, cross, dot, mat_vec, normalize, scale, sub};
use rayon::prelude::*;
use robot_hand::RobotHand;
use sim::{HandFrame, LinkPose, RobotRig};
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
    palm_normal: [f64; 3],
    finger_dir: [f64; 3],
    /// The middle of the palm's face (its centroid moved out along the normal to its
    /// farthest point), at rest.
    palm_face: [f64; 3],
}

fn thin(points: Vec<[f64; 3]>, cell: f64) -> Vec<[f64; 3]> {
    let mut seen = HashSet::new();
    points
        .into_iter()
        .filter(|p| seen.insert(p.map(|x| (x / cell).floor() as i64)))
        .collect()
}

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

fn apply(l: &LinkPose, x: [f64; 3]) -> [f64; 3] {
    add(mat_vec(&l.rotation, x), l.translation)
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
            .map(|(k, p)| (*k, thin(p.clone(), SAMPLE_SPACING)))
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
        Ok(Self {
            rig,
            samples,
            full,
            fingers,
            open: hand.open_pose(),
            palm_normal: palm.normal,
            finger_dir: palm.finger_dir,
            palm_face: palm.face,
        })
    }

    pub fn rig(&self) -> &RobotRig {
        &self.rig
    }

    /// The palm normal, the fingers' direction and the palm face's middle, at rest.
    pub fn palm(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        (self.palm_normal, self.finger_dir, self.palm_face)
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
            .flat_map(|(k, p)| p.iter().map(|x| apply(&frame[*k], *x)))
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
        let b_w = cross(n_w, f_w);
        let (n_r, f_r) = (self.palm_normal, self.finger_dir);
        let b_r = cross(n_r, f_r);
        // R = [n_w f_w b_w] · [n_r f_r b_r]ᵀ
        [0, 1, 2].map(|i| [0, 1, 2].map(|j| n_w[i] * n_r[j] + f_w[i] * f_r[j] + b_w[i] * b_r[j]))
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

    /// One candidate: `Ok(Err(reason))` when it is rejected.
    fn candidate(
        &self,
        object: &Object,
        ctx: &ObjectContext,
        shape: &sim::ObjectShape,
        cfg: &Config,
        dir: [f64; 3],
        roll: f64,
    ) -> Result<Result<RobotGrasp, String>, SynthError> {
        let s = &cfg.synth;
        let rot = self.orientation(dir, roll);
        let centre = object.centre();
        let face = mat_vec(&rot, self.palm_face);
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
                return Ok(Err("below the table (open)".into()));
            }
            far = bisect(far, far + 0.3, 20, clear)?.1;
        }
        let t = wrist(far);
        // Close each finger until it presses `robot_press` into the object or reaches
        // the table (`table_clearance` above it), or to its limit.
        let mut q = self.open.clone();
        for f in &self.fingers {
            let at = |frac: f64| {
                let mut p = q.clone();
                for &(d, e) in &f.closing {
                    p[d] = self.open[d] + frac * (e - self.open[d]);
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
            q = at(frac);
        }
        let pose = self.pose(&rot, t, &q);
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
            return Ok(Err("no opposition".into()));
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
                    .zip(&q)
                    .map(|(o, x)| o + c * (x - o))
                    .collect();
                self.pose(&rot, at, &qi)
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
        }))
    }
}
