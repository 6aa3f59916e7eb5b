//! What a robot hand's kinematics say about grasping with it: which joints close, its
//! fingers and thumb, its palm — read from the file alone, the same for every consumer
//! (the physics' squeeze, the grasp synthesiser, the planner's palm terms).

use mesh::vec3::{add, cross, dot, normalize, scale, sub};

use crate::{Joint, RobotHand, RobotHandError};

/// The share of a joint's range by which its middle must lean to one side for the joint
/// to count as closing toward that side (see [`Joint::closing_sign`]).
pub const CLOSING_LEAN: f64 = 0.1;

impl Joint {
    /// +1 where the middle of the joint's range leans more than [`CLOSING_LEAN`] of its
    /// half-range to the upper side (that side closes the hand: the flexion joints of
    /// LEAP and Allegro run from a little hyper-extension to deep flexion), −1 to the
    /// lower side, 0 for a range centred on zero (their abduction joints) or a continuous
    /// joint.
    pub fn closing_sign(&self) -> f64 {
        let (lo, hi) = (self.lower, self.upper);
        if !(lo.is_finite() && hi.is_finite()) {
            return 0.0;
        }
        let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
        if mid > CLOSING_LEAN * half {
            1.0
        } else if mid < -CLOSING_LEAN * half {
            -1.0
        } else {
            0.0
        }
    }

    /// The angle at the joint's closing limit (`None` where it does not close).
    pub fn closing_end(&self) -> Option<f64> {
        match self.closing_sign() {
            s if s > 0.0 => Some(self.upper),
            s if s < 0.0 => Some(self.lower),
            _ => None,
        }
    }
}

/// A finger: a chain of jointed links hanging from the palm.
#[derive(Debug, Clone, PartialEq)]
pub struct Finger {
    /// `thumb`, `finger 1`, `finger 2`, … (file order).
    pub name: String,
    /// Its links ([`RobotHand::links`] indices), the first the one jointed to the palm.
    pub links: Vec<usize>,
    /// Its closing degrees of freedom with their closing limits (pose column, angle).
    pub closing: Vec<(usize, f64)>,
}

/// The palm, in the root frame at the open pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Palm {
    /// The palm solids' vertex centroid.
    pub centre: [f64; 3],
    /// Out of the palm side: where the fingers start to go when they close (each
    /// finger's direction counted once; the one that agrees least with the rest, the
    /// thumb, left out when there are three or more).
    pub normal: [f64; 3],
    /// From the palm's centroid toward the fingers', square to the normal.
    pub finger_dir: [f64; 3],
    /// The middle of the palm's face: its centroid moved out along the normal to its
    /// farthest vertex.
    pub face: [f64; 3],
}

impl Palm {
    /// The wrist rotation (row-major) that turns the palm normal to `normal` and the
    /// finger direction to `fingers` (both unit, square to each other).
    pub fn facing(&self, normal: [f64; 3], fingers: [f64; 3]) -> [[f64; 3]; 3] {
        let (n_r, f_r) = (self.normal, self.finger_dir);
        let b_r = cross(n_r, f_r);
        let b_w = cross(normal, fingers);
        // R = [n_w f_w b_w] · [n_r f_r b_r]ᵀ
        [0, 1, 2]
            .map(|i| [0, 1, 2].map(|j| normal[i] * n_r[j] + fingers[i] * f_r[j] + b_w[i] * b_r[j]))
    }
}

impl RobotHand {
    /// Every degree of freedom at zero, or at its limit nearest zero.
    pub fn open_pose(&self) -> Vec<f64> {
        self.dofs
            .iter()
            .map(|&j| 0f64.clamp(self.joints[j].lower, self.joints[j].upper))
            .collect()
    }

    /// The links rigidly attached to the root (the root and its fixed descendants): the
    /// palm.
    pub fn palm_links(&self) -> Vec<usize> {
        let mut palm = vec![false; self.links.len()];
        for (i, l) in self.links.iter().enumerate() {
            palm[i] = match (l.parent, l.joint) {
                (None, _) => true,
                (Some(p), None) => palm[p],
                (Some(_), Some(_)) => false,
            };
        }
        (0..self.links.len()).filter(|&i| palm[i]).collect()
    }

    /// The fingers: each subtree from a jointed link whose parent is on the palm, with
    /// at least one closing joint; the thumb first (the finger whose first joint sits
    /// nearest the wrist along [`Palm::finger_dir`]), the others in file order.
    pub fn fingers(&self) -> Result<Vec<Finger>, RobotHandError> {
        let mut fingers = self.chains();
        let palm = self.palm()?;
        let frames = self.link_frames(&self.open_pose());
        let base = |f: &Finger| dot(sub(frames[f.links[0]].t, palm.centre), palm.finger_dir);
        let thumb = (0..fingers.len())
            .min_by(|&a, &b| base(&fingers[a]).total_cmp(&base(&fingers[b])))
            .unwrap_or(0);
        let mut k = 0;
        for (i, f) in fingers.iter_mut().enumerate() {
            f.name = if i == thumb {
                "thumb".into()
            } else {
                k += 1;
                format!("finger {k}")
            };
        }
        fingers.rotate_left(thumb);
        Ok(fingers)
    }

    /// The fingers in file order, unnamed.
    fn chains(&self) -> Vec<Finger> {
        let palm = self.palm_links();
        let mut top = vec![usize::MAX; self.links.len()];
        for (i, l) in self.links.iter().enumerate() {
            top[i] = match l.parent {
                None => usize::MAX,
                Some(_) if palm.contains(&i) => usize::MAX,
                Some(p) if palm.contains(&p) => i,
                Some(p) => top[p],
            };
        }
        (0..self.links.len())
            .filter(|&i| top[i] == i)
            .map(|c| {
                let links: Vec<usize> = (0..self.links.len()).filter(|&i| top[i] == c).collect();
                let closing = links
                    .iter()
                    .filter_map(|&i| self.links[i].joint)
                    .filter_map(|j| {
                        let d = self.dofs.iter().position(|&x| x == j)?;
                        Some((d, self.joints[j].closing_end()?))
                    })
                    .collect();
                Finger {
                    name: String::new(),
                    links,
                    closing,
                }
            })
            .filter(|f: &Finger| !f.closing.is_empty())
            .collect()
    }

    /// The vertices of `links`' solids at joint angles `q`, root frame.
    fn vertices_of(&self, links: &[usize], q: &[f64]) -> Vec<[f64; 3]> {
        let frames = self.link_frames(q);
        links
            .iter()
            .flat_map(|&i| {
                let f = frames[i];
                self.links[i]
                    .solids
                    .iter()
                    .flat_map(move |s| s.mesh.vertices.iter().map(move |&v| f.apply(v)))
            })
            .collect()
    }

    /// The palm's frame (see [`Palm`]). An error naming the file for a hand with fewer
    /// than two fingers, no palm geometry, or fingers that do not move or extend.
    pub fn palm(&self) -> Result<Palm, RobotHandError> {
        let fail = |m: String| RobotHandError::File {
            path: self.path.clone(),
            message: m,
        };
        let fingers = self.chains();
        if fingers.len() < 2 {
            return Err(fail(format!(
                "a grasp needs at least two fingers (chains of closing joints from the palm); this hand has {}",
                fingers.len()
            )));
        }
        let open = self.open_pose();
        let palm = self.vertices_of(&self.palm_links(), &open);
        if palm.is_empty() {
            return Err(fail(
                "the palm (the root and its fixed links) has no collision geometry".into(),
            ));
        }
        let mut dirs = Vec::new();
        for f in &fingers {
            let mut start = open.clone();
            for &(d, e) in &f.closing {
                start[d] += 0.1 * (e - open[d]);
            }
            let m = sub(
                centroid(&self.vertices_of(&f.links, &start)),
                centroid(&self.vertices_of(&f.links, &open)),
            );
            if dot(m, m).sqrt() > 1e-6 {
                dirs.push(normalize(m));
            }
        }
        let sum = |d: &[[f64; 3]]| d.iter().fold([0.0; 3], |a, x| add(a, *x));
        if dirs.len() >= 3 {
            let m = sum(&dirs);
            if let Some(worst) =
                (0..dirs.len()).min_by(|&a, &b| dot(dirs[a], m).total_cmp(&dot(dirs[b], m)))
            {
                dirs.remove(worst);
            }
        }
        let moved = sum(&dirs);
        if dot(moved, moved).sqrt() < 1e-3 {
            return Err(fail(
                "closing the fingers moves them nowhere: no palm side to grasp with".into(),
            ));
        }
        let normal = normalize(moved);
        let centre = centroid(&palm);
        let all: Vec<usize> = fingers
            .iter()
            .flat_map(|f| f.links.iter().copied())
            .collect();
        let along = sub(centroid(&self.vertices_of(&all, &open)), centre);
        let f_dir = sub(along, scale(normal, dot(along, normal)));
        if dot(f_dir, f_dir).sqrt() < 1e-4 {
            return Err(fail(
                "the fingers do not extend from the palm: no finger direction".into(),
            ));
        }
        let out = palm
            .iter()
            .map(|x| dot(sub(*x, centre), normal))
            .fold(0.0, f64::max);
        Ok(Palm {
            centre,
            normal,
            finger_dir: normalize(f_dir),
            face: add(centre, scale(normal, out)),
        })
    }
}

fn centroid(p: &[[f64; 3]]) -> [f64; 3] {
    let n = p.len().max(1) as f64;
    p.iter().fold([0.0; 3], |a, x| add(a, scale(*x, 1.0 / n)))
}
