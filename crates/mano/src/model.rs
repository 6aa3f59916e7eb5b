//! The data of a MANO-topology hand, independent of any tensor library.

use crate::{HAND_POSE_DIM, ManoError, NUM_JOINTS, PARENTS};
use mesh::TriMesh;

/// A finger, in the order the fingertips are stored (thumb first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Finger {
    Thumb,
    Index,
    Middle,
    Ring,
    Little,
}

impl Finger {
    pub const ALL: [Finger; 5] = [
        Finger::Thumb,
        Finger::Index,
        Finger::Middle,
        Finger::Ring,
        Finger::Little,
    ];

    /// The finger's three joints, proximal first.
    pub fn joints(self) -> [usize; 3] {
        match self {
            Finger::Thumb => [13, 14, 15],
            Finger::Index => [1, 2, 3],
            Finger::Middle => [4, 5, 6],
            Finger::Ring => [10, 11, 12],
            Finger::Little => [7, 8, 9],
        }
    }

    /// Position in the fingertip arrays (thumb 0 … little 4).
    pub fn tip_slot(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        match self {
            Finger::Thumb => "thumb",
            Finger::Index => "index",
            Finger::Middle => "middle",
            Finger::Ring => "ring",
            Finger::Little => "little",
        }
    }
}

/// Which part of the hand a vertex belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Part {
    Palm,
    Finger(Finger),
}

impl Part {
    /// The part a joint's link is: joint 0 the palm, the others their finger's
    /// ([`Finger::joints`]); `None` past the 16 joints.
    pub fn of_joint(joint: usize) -> Option<Part> {
        if joint == 0 {
            return Some(Part::Palm);
        }
        Finger::ALL
            .into_iter()
            .find(|f| f.joints().contains(&joint))
            .map(Part::Finger)
    }

    pub fn name(self) -> &'static str {
        match self {
            Part::Palm => "palm",
            Part::Finger(f) => f.name(),
        }
    }
}

/// An anatomical frame of one joint in the rest pose, from the rest joints alone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestFrame {
    /// Unit bone direction: child − joint (for the last joint of a finger, joint → tip).
    pub bone: [f64; 3],
    /// Unit flexion axis: ⟂ bone and the palm normal (for the thumb, ⟂ bone and the
    /// direction 0.4·normal + ulnar, as the thumb flexes
    /// across the palm); flexing is a positive rotation about it.
    pub flexion_axis: [f64; 3],
    /// Unit abduction axis `bone × flexion_axis` (± the palm normal): a positive
    /// rotation about it turns the bone toward the flexion axis, which for a right hand
    /// is the thumb (radial) side.
    pub abduction_axis: [f64; 3],
}

/// A hand model with MANO's joint tree. Arrays are row-major `f64`, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct HandModel {
    /// A short name for messages and file attributes (`open-hand`, `mano-right`, …).
    pub name: String,
    /// Rest-pose vertices, `[V][3]`.
    pub v_template: Vec<[f64; 3]>,
    /// Triangles, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
    /// Skinning weights, `V × 16` row-major; rows sum to 1.
    pub weights: Vec<f64>,
    /// Joint regressor, `16 × V` row-major: rest joints = J_regressor · v_template.
    pub j_regressor: Vec<f64>,
    /// Shape blend shapes, `V × 3 × num_betas` row-major (MANO's layout), or empty.
    pub shapedirs: Vec<f64>,
    pub num_betas: usize,
    /// Pose blend shapes, `V × 3 × 135` row-major (MANO's layout), or `None`.
    pub posedirs: Option<Vec<f64>>,
    /// PCA basis of θp, `K × 45` row-major (K ≤ 45 components), or `None`.
    pub hands_components: Option<Vec<f64>>,
    /// Mean θp added when `flat_hand_mean` is false.
    pub hands_mean: [f64; HAND_POSE_DIM],
    /// Fingertip vertex ids: thumb, index, middle, ring, little.
    pub tip_ids: [u32; 5],
    /// Vertex loop of an open wrist (real MANO); empty for a closed mesh.
    pub wrist_ring: Vec<u32>,
}

pub(crate) use mesh::vec3::normalize;
use mesh::vec3::{cross, dot, sub};

use mesh::vec3::scale as scale3;

/// A row-major 3 × 3 matrix.
pub type Mat3 = [[f64; 3]; 3];

/// Rotation matrix (row-major) of an axis-angle vector.
pub fn rotation_matrix(aa: [f64; 3]) -> Mat3 {
    let th = dot(aa, aa).sqrt();
    if th < 1e-15 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let k = scale3(aa, 1.0 / th);
    let (s, c) = th.sin_cos();
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let kk = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
            r[i][j] = if i == j { c } else { 0.0 } + s * kk[i][j] + (1.0 - c) * k[i] * k[j];
        }
    }
    r
}

/// Finger poses θp (15 axis-angles, 45 values) with every joint turned back by `angle`
/// (radians) about its rest flexion axis `axes[j]`, R(θⱼ)·R(−angle·axisⱼ): the hand
/// opened wider than the pose (negative `angle` closes it).
pub fn open_fingers(theta: &[f64], axes: &[[f64; 3]; 15], angle: f64) -> [f64; 45] {
    let mut out = [0.0; 45];
    for (j, axis) in axes.iter().enumerate() {
        let k = 3 * j;
        let r = mesh::vec3::mat_mul(
            &rotation_matrix([theta[k], theta[k + 1], theta[k + 2]]),
            &rotation_matrix(axis.map(|a| -a * angle)),
        );
        out[k..k + 3].copy_from_slice(&axis_angle(r));
    }
    out
}

/// Axis-angle vector of a rotation matrix (row-major).
pub fn axis_angle(r: Mat3) -> [f64; 3] {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let c = ((tr - 1.0) / 2.0).clamp(-1.0, 1.0);
    let th = c.acos();
    let v = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    if th < 1e-12 {
        return scale3(v, 0.5);
    }
    let s = th.sin();
    if s.abs() < 1e-9 {
        // θ ≈ π: axis from the diagonal.
        let k = [0, 1, 2].map(|i| ((r[i][i] + 1.0) / 2.0).max(0.0).sqrt());
        return scale3(k, th);
    }
    scale3(v, th / (2.0 * s))
}

/// Axis-angle of R(first)·R(second) (apply `second`, then `first`).
fn compose_axis_angle(first: [f64; 3], second: [f64; 3]) -> [f64; 3] {
    let (a, b) = (rotation_matrix(first), rotation_matrix(second));
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    axis_angle(m)
}

impl HandModel {
    pub fn num_vertices(&self) -> usize {
        self.v_template.len()
    }

    /// Checks every array's size and content; the error names the array.
    pub fn validate(&self) -> Result<(), ManoError> {
        let v = self.num_vertices();
        let bad = |message: String| ManoError::InvalidModel {
            name: self.name.clone(),
            message,
        };
        if v < 4 {
            return Err(bad(format!("v_template has {v} vertices")));
        }
        if self.v_template.iter().flatten().any(|x| !x.is_finite()) {
            return Err(bad("v_template has NaN or infinite coordinates".into()));
        }
        if let Some(f) = self.faces.iter().flatten().find(|&&i| i as usize >= v) {
            return Err(bad(format!(
                "faces reference vertex {f}, but there are {v}"
            )));
        }
        if self.weights.len() != v * NUM_JOINTS {
            return Err(bad(format!(
                "weights has {} values, expected V × 16 = {}",
                self.weights.len(),
                v * NUM_JOINTS
            )));
        }
        for (i, row) in self.weights.chunks(NUM_JOINTS).enumerate() {
            let s: f64 = row.iter().sum();
            if row.iter().any(|w| !w.is_finite()) || (s - 1.0).abs() > 1e-4 {
                return Err(bad(format!(
                    "skinning weights of vertex {i} sum to {s}, not 1"
                )));
            }
        }
        if self.j_regressor.len() != v * NUM_JOINTS
            || self.j_regressor.iter().any(|x| !x.is_finite())
        {
            return Err(bad(format!(
                "J_regressor must be 16 × {v} finite values, got {}",
                self.j_regressor.len()
            )));
        }
        if self.shapedirs.len() != v * 3 * self.num_betas {
            return Err(bad(format!(
                "shapedirs has {} values, expected V × 3 × {} = {}",
                self.shapedirs.len(),
                self.num_betas,
                v * 3 * self.num_betas
            )));
        }
        if let Some(p) = &self.posedirs
            && p.len() != v * 3 * 135
        {
            return Err(bad(format!(
                "posedirs has {} values, expected V × 3 × 135 = {}",
                p.len(),
                v * 3 * 135
            )));
        }
        if let Some(c) = &self.hands_components
            && (c.is_empty() || c.len() % HAND_POSE_DIM != 0 || c.len() > 45 * 45)
        {
            return Err(bad(format!(
                "hands_components has {} values, expected K × 45 with 1 ≤ K ≤ 45",
                c.len()
            )));
        }
        if let Some(t) = self.tip_ids.iter().find(|&&t| t as usize >= v) {
            return Err(bad(format!("fingertip id {t} is not a vertex (V = {v})")));
        }
        if let Some(t) = self.wrist_ring.iter().find(|&&t| t as usize >= v) {
            return Err(bad(format!(
                "wrist ring vertex {t} is not a vertex (V = {v})"
            )));
        }
        Ok(())
    }

    /// Rest joints `J_regressor · v_template`, `[16][3]`.
    pub fn rest_joints(&self) -> [[f64; 3]; NUM_JOINTS] {
        self.regress_joints(&self.v_template)
    }

    /// Joints `J_regressor · vertices` of another rest mesh of this topology (a subject's
    /// personalised template, as GRAB ships them), `[16][3]`. Vertices beyond the model's
    /// count are ignored; missing ones count as zero (check the length first).
    pub fn regress_joints(&self, vertices: &[[f64; 3]]) -> [[f64; 3]; NUM_JOINTS] {
        let v = self.num_vertices();
        let mut j = [[0.0; 3]; NUM_JOINTS];
        for (k, jk) in j.iter_mut().enumerate() {
            let row = &self.j_regressor[k * v..(k + 1) * v];
            for (w, p) in row.iter().zip(vertices) {
                for c in 0..3 {
                    jk[c] += w * p[c];
                }
            }
        }
        j
    }

    /// Palm centre (mean of wrist and the four finger MCPs) and unit palm normal
    /// (plane through wrist, index MCP and little MCP, pointing out of the palm side)
    /// of a set of joints. Model-agnostic; the same formula as the tensor version in
    /// [`crate::HandLayer::palm`].
    pub fn palm_of(joints: &[[f64; 3]; NUM_JOINTS]) -> ([f64; 3], [f64; 3]) {
        let mut c = [0.0; 3];
        for j in [0, 1, 4, 7, 10] {
            for k in 0..3 {
                c[k] += joints[j][k] / 5.0;
            }
        }
        // For a right hand, (index − wrist) × (little − wrist) points out of the palm.
        let n = cross(sub(joints[1], joints[0]), sub(joints[7], joints[0]));
        (c, normalize(n))
    }

    /// Anatomical frames of the 15 finger joints (index 0 = joint 1) in the rest pose.
    pub fn rest_frames(&self) -> [RestFrame; 15] {
        let j = self.rest_joints();
        let (_, normal) = Self::palm_of(&j);
        // Ulnar direction in the palm: index MCP → little MCP.
        let ulnar = normalize(sub(j[7], j[1]));
        let tips = self.tip_ids.map(|t| self.v_template[t as usize]);
        let mut out = [RestFrame {
            bone: [0.0; 3],
            flexion_axis: [0.0; 3],
            abduction_axis: [0.0; 3],
        }; 15];
        for f in Finger::ALL {
            let js = f.joints();
            for (k, &jj) in js.iter().enumerate() {
                let child = if k + 1 < 3 {
                    j[js[k + 1]]
                } else {
                    tips[f.tip_slot()]
                };
                let bone = normalize(sub(child, j[jj]));
                // A positive rotation about a = bone × t turns the bone toward t. For
                // the fingers t = n (the side the palm faces). The thumb is pronated:
                // it flexes across the palm, so t leans to the ulnar side (0.4 n + ulnar).
                let toward = if f == Finger::Thumb {
                    normalize([0, 1, 2].map(|c| 0.4 * normal[c] + ulnar[c]))
                } else {
                    normal
                };
                let axis = normalize(cross(bone, toward));
                out[jj - 1] = RestFrame {
                    bone,
                    flexion_axis: axis,
                    abduction_axis: normalize(cross(bone, axis)),
                };
            }
        }
        out
    }

    /// θp (45 values, flat-hand convention) from anatomical angles per finger joint
    /// (index 0 = joint 1), radians: `flexion[j]` about the joint's rest flexion axis,
    /// then `abduction[j]` about its abduction axis (composed as one axis-angle).
    /// Expressed in the rest frames, so the same angles mean the same motion on any model.
    pub fn anatomical_pose(&self, flexion: &[f64; 15], abduction: &[f64; 15]) -> [f64; 45] {
        let frames = self.rest_frames();
        let mut out = [0.0; 45];
        for j in 0..15 {
            let f = scale3(frames[j].flexion_axis, flexion[j]);
            let a = scale3(frames[j].abduction_axis, abduction[j]);
            let aa = compose_axis_angle(a, f);
            out[3 * j..3 * j + 3].copy_from_slice(&aa);
        }
        out
    }

    /// Part of each vertex: the finger whose three joints carry most of its skinning
    /// weight, or the palm when the wrist carries more than any finger.
    pub fn part_labels(&self) -> Vec<Part> {
        self.weights
            .chunks(NUM_JOINTS)
            .map(|w| {
                let mut best = (w[0], Part::Palm);
                for f in Finger::ALL {
                    let s: f64 = f.joints().iter().map(|&j| w[j]).sum();
                    if s > best.0 {
                        best = (s, Part::Finger(f));
                    }
                }
                best.1
            })
            .collect()
    }

    /// Vertices of the given fingers (by [`Self::part_labels`]), sorted.
    pub fn finger_vertices(&self, fingers: &[Finger]) -> Vec<u32> {
        self.part_labels()
            .iter()
            .enumerate()
            .filter(|(_, p)| matches!(p, Part::Finger(f) if fingers.contains(f)))
            .map(|(i, _)| i as u32)
            .collect()
    }

    /// Palm breadth, metres: the extent of the palm's vertices along the line from the
    /// index to the little finger's knuckle (model-agnostic; includes the thenar pad).
    pub fn palm_width(&self) -> f64 {
        let j = self.rest_joints();
        let u = normalize(sub(j[7], j[1]));
        let along: Vec<f64> = self
            .part_labels()
            .iter()
            .zip(&self.v_template)
            .filter(|(p, _)| **p == Part::Palm)
            .map(|(_, v)| dot(sub(*v, j[4]), u))
            .collect();
        along.iter().copied().fold(f64::MIN, f64::max)
            - along.iter().copied().fold(f64::MAX, f64::min)
    }

    /// For each vertex, the joint carrying its largest skinning weight: the rigid link a
    /// vertex belongs to (physics hulls, rigid exports, fingertip regions).
    pub fn dominant_joints(&self) -> Vec<usize> {
        self.weights
            .chunks(NUM_JOINTS)
            .map(|w| {
                (0..NUM_JOINTS)
                    .max_by(|&a, &b| w[a].total_cmp(&w[b]))
                    .unwrap_or(0)
            })
            .collect()
    }

    /// Fingertip regions: vertices of the last phalanx of each given finger (those
    /// whose largest skinning weight is the finger's distal joint), sorted.
    pub fn fingertip_vertices(&self, fingers: &[Finger]) -> Vec<u32> {
        let distal: Vec<usize> = fingers.iter().map(|f| f.joints()[2]).collect();
        self.dominant_joints()
            .iter()
            .enumerate()
            .filter(|(_, j)| distal.contains(j))
            .map(|(i, _)| i as u32)
            .collect()
    }

    /// The palmar side of the given fingers — the surface that closes on an object: their
    /// vertices (with `distal_only`, only their last phalanges') whose rest-pose normal
    /// lies within 60° of the direction their link moves when it flexes (flexion axis ×
    /// bone, [`Self::rest_frames`]), sorted. The counterpart of GraspTTA's finger contact
    /// regions for any MANO-topology model.
    pub fn palmar_vertices(&self, fingers: &[Finger], distal_only: bool) -> Vec<u32> {
        let normals = self.rest_normals();
        let frames = self.rest_frames();
        let links = self.dominant_joints();
        let parts = self.part_labels();
        let cos_max = 60f64.to_radians().cos();
        (0..self.num_vertices())
            .filter(|&i| {
                let Part::Finger(f) = parts[i] else {
                    return false;
                };
                if !fingers.contains(&f) || (distal_only && links[i] != f.joints()[2]) {
                    return false;
                }
                // The link the vertex moves with; a finger vertex weighted most to the
                // wrist moves with the finger's first joint.
                let j = if f.joints().contains(&links[i]) {
                    links[i]
                } else {
                    f.joints()[0]
                };
                let fr = &frames[j - 1];
                let palmar = cross(fr.flexion_axis, fr.bone);
                let n = normals[i];
                let (ln, lp) = (dot(n, n).sqrt(), dot(palmar, palmar).sqrt());
                ln > 0.0 && lp > 0.0 && dot(n, palmar) >= cos_max * ln * lp
            })
            .map(|i| i as u32)
            .collect()
    }

    /// The middle of the palm's palmar face: palm vertices within `radius` (metres) of
    /// the rest palm centre whose rest-pose normal lies within 45° of the palm normal,
    /// sorted — with [`Self::palmar_vertices`] of all fingers, the counterpart of
    /// GraspTTA's hand contact regions (its five finger sets and eight palm vertices).
    pub fn palm_contact_vertices(&self, radius: f64) -> Vec<u32> {
        let normals = self.rest_normals();
        let (centre, palm) = Self::palm_of(&self.rest_joints());
        let parts = self.part_labels();
        let cos_max = 45f64.to_radians().cos();
        (0..self.num_vertices())
            .filter(|&i| {
                let (v, n) = (self.v_template[i], normals[i]);
                let r = sub(v, centre);
                let ln = dot(n, n).sqrt();
                parts[i] == Part::Palm
                    && dot(r, r).sqrt() <= radius
                    && ln > 0.0
                    && dot(n, palm) >= cos_max * ln
            })
            .map(|i| i as u32)
            .collect()
    }

    /// Area-weighted rest-pose vertex normals (unnormalised), pointing out of the hand
    /// whatever the file's winding.
    fn rest_normals(&self) -> Vec<[f64; 3]> {
        let mut normals = vec![[0.0; 3]; self.num_vertices()];
        for f in &self.faces {
            let [a, b, c] = f.map(|i| self.v_template[i as usize]);
            // Area-weighted: the unnormalised cross product.
            let n = cross(sub(b, a), sub(c, a));
            for &i in f {
                for k in 0..3 {
                    normals[i as usize][k] += n[k];
                }
            }
        }
        // Faces wound inward (the closed rest mesh's volume negative) turn every normal
        // round; the set must not depend on the file's winding.
        if self.rest_mesh().signed_volume() < 0.0 {
            for n in &mut normals {
                *n = n.map(|x| -x);
            }
        }
        normals
    }

    /// The rest mesh, closed at the wrist when the model is open there (one centre
    /// vertex over the wrist ring, as TOCH does for MANO).
    pub fn rest_mesh(&self) -> TriMesh {
        let mut m = TriMesh::new(self.v_template.clone(), self.faces.clone());
        self.close_wrist(&mut m);
        m
    }

    /// Closes the open wrist of `mesh` (posed with this model) in place: appends the
    /// centroid of the wrist ring and a fan of triangles, oriented to match the mesh.
    pub fn close_wrist(&self, mesh: &mut TriMesh) {
        let ring = &self.wrist_ring;
        if ring.len() < 3 {
            return;
        }
        let mut c = [0.0; 3];
        for &i in ring {
            for k in 0..3 {
                c[k] += mesh.vertices[i as usize][k] / ring.len() as f64;
            }
        }
        let ci = mesh.vertices.len() as u32;
        mesh.vertices.push(c);
        // Orient the fan opposite to how the existing faces traverse the ring edges.
        let forward = mesh
            .faces
            .iter()
            .any(|f| (0..3).any(|k| f[k] == ring[0] && f[(k + 1) % 3] == ring[1]));
        for k in 0..ring.len() {
            let (a, b) = (ring[k], ring[(k + 1) % ring.len()]);
            mesh.faces
                .push(if forward { [b, a, ci] } else { [a, b, ci] });
        }
    }

    /// The parents as `usize` (wrist has none).
    pub fn parent(j: usize) -> Option<usize> {
        usize::try_from(PARENTS[j]).ok()
    }
}
