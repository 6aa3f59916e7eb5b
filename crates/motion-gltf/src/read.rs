//! Reads a motion file back through the `gltf` crate's parser and evaluates it the way
//! a viewer does (morph targets weighted by the animation's keyframes, node transforms,
//! visibility by scale): the independent half of the round-trip tests, and a check a
//! user can run on a file.

use crate::GltfError;

/// A motion as a viewer shows it at each keyframe.
#[derive(Debug, Clone)]
pub struct Shown {
    /// The motion's node name.
    pub name: String,
    /// Keyframe times, seconds.
    pub times: Vec<f64>,
    /// `[F][V]` hand vertices in the project's z-up frame (the side-by-side offset
    /// removed), metres.
    pub frames: Vec<Vec<[f64; 3]>>,
    /// `[F]`: whether the visible hand is the marked one.
    pub marked: Vec<bool>,
    /// The motion's offset along x in the project's frame, metres.
    pub offset: f64,
    /// The object's vertices in glTF's world frame (y-up), metres.
    pub object_world: Vec<[f64; 3]>,
}

fn bad(m: impl Into<String>) -> GltfError {
    GltfError::Input(m.into())
}

type Mat = [[f64; 4]; 4];
/// A hand node: whether its material is the marked one, its keyframes' vertices, and
/// whether it is visible at each.
type HandNode = (bool, Vec<Vec<[f64; 3]>>, Vec<bool>);

/// The node's local transform (the gltf crate composes T·R·S), row-major.
fn trs(node: &gltf::Node<'_>) -> Mat {
    let m = node.transform().matrix(); // column-major
    std::array::from_fn(|i| std::array::from_fn(|j| f64::from(m[j][i])))
}

fn mul(a: &Mat, b: &Mat) -> Mat {
    let mut c = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            c[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn apply(m: &Mat, p: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3])
}

/// Every motion of a `.glb` file, evaluated at its keyframes.
pub fn read(bytes: &[u8]) -> Result<Vec<Shown>, GltfError> {
    let doc = gltf::Gltf::from_slice(bytes).map_err(|e| bad(format!("not a glTF file: {e}")))?;
    let blob = doc.blob.as_deref();
    let get = |b: gltf::Buffer<'_>| if b.index() == 0 { blob } else { None };
    let anim = doc.animations().next().ok_or_else(|| bad("no animation"))?;
    let mut times: Vec<f64> = Vec::new();
    // Per node: weights keyframes, scale keyframes.
    let mut weights: std::collections::HashMap<usize, Vec<f32>> = Default::default();
    let mut scales: std::collections::HashMap<usize, Vec<[f32; 3]>> = Default::default();
    for ch in anim.channels() {
        let r = ch.reader(get);
        let t: Vec<f64> = r
            .read_inputs()
            .ok_or_else(|| bad("an animation input cannot be read"))?
            .map(f64::from)
            .collect();
        if times.is_empty() {
            times = t;
        } else if t != times {
            return Err(bad("the animation's channels have different keyframes"));
        }
        let node = ch.target().node().index();
        match r
            .read_outputs()
            .ok_or_else(|| bad("an animation output cannot be read"))?
        {
            gltf::animation::util::ReadOutputs::MorphTargetWeights(w) => {
                weights.insert(node, w.into_f32().collect());
            }
            gltf::animation::util::ReadOutputs::Scales(s) => {
                scales.insert(node, s.collect());
            }
            _ => return Err(bad("an animation channel other than weights or scale")),
        }
    }
    let scene = doc.default_scene().ok_or_else(|| bad("no default scene"))?;
    let root = scene.nodes().next().ok_or_else(|| bad("an empty scene"))?;
    let root_m = trs(&root);
    let mut out = Vec::new();
    for track in root.children() {
        let track_m = mul(&root_m, &trs(&track));
        let offset = f64::from(track.transform().decomposed().0[0]);
        let mut object_world = Vec::new();
        let mut hands: Vec<HandNode> = Vec::new();
        for child in track.children() {
            let Some(mesh) = child.mesh() else { continue };
            let prim = mesh
                .primitives()
                .next()
                .ok_or_else(|| bad("a mesh without primitives"))?;
            let r = prim.reader(get);
            let base: Vec<[f32; 3]> = r
                .read_positions()
                .ok_or_else(|| bad("positions cannot be read"))?
                .collect();
            let targets: Vec<Vec<[f32; 3]>> = r
                .read_morph_targets()
                .map(|(p, _, _)| p.map(Iterator::collect).unwrap_or_default())
                .collect();
            if targets.is_empty() {
                let m = mul(&track_m, &trs(&child));
                object_world = base.iter().map(|p| apply(&m, p.map(f64::from))).collect();
                continue;
            }
            let w = weights
                .get(&child.index())
                .ok_or_else(|| bad("a morphed hand without a weights channel"))?;
            let s = scales
                .get(&child.index())
                .ok_or_else(|| bad("a hand without a scale channel"))?;
            let nt = targets.len();
            if w.len() != times.len() * nt || s.len() != times.len() {
                return Err(bad("animation outputs do not match the keyframes"));
            }
            let frames: Vec<Vec<[f64; 3]>> = (0..times.len())
                .map(|k| {
                    base.iter()
                        .enumerate()
                        .map(|(v, p)| {
                            std::array::from_fn(|c| {
                                let mut x = f64::from(p[c]);
                                for (i, t) in targets.iter().enumerate() {
                                    x += f64::from(w[k * nt + i]) * f64::from(t[v][c]);
                                }
                                x
                            })
                        })
                        .collect()
                })
                .collect();
            let visible: Vec<bool> = s.iter().map(|x| x.iter().any(|&c| c != 0.0)).collect();
            let red = prim
                .material()
                .name()
                .is_some_and(|n| n.contains("penetrating"));
            hands.push((red, frames, visible));
        }
        let [(r0, f0, v0), (r1, _, v1)] = hands.as_slice() else {
            return Err(bad(format!(
                "motion `{}`: expected two hand nodes, found {}",
                track.name().unwrap_or(""),
                hands.len()
            )));
        };
        if r0 == r1 {
            return Err(bad("both hand nodes have the same material"));
        }
        if v0.iter().zip(v1).any(|(a, b)| a == b) {
            return Err(bad("a keyframe shows both hands or neither"));
        }
        let marked = if *r0 { v0.clone() } else { v1.clone() };
        out.push(Shown {
            name: track.name().unwrap_or("").to_owned(),
            times: times.clone(),
            frames: f0.clone(),
            marked,
            offset,
            object_world,
        });
    }
    Ok(out)
}
