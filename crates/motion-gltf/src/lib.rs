//! Grasping motions as animated binary glTF 2.0 (`.glb`), for Blender, three.js, any
//! glTF viewer and the evaluation's HTML report.
//!
//! A file holds one or more motions side by side along x (say the straight line and the
//! plan), each with its own copy of the object. A motion's hand is one mesh whose frames
//! are **morph targets** (frame k = the first frame + target k), animated through its
//! node's weights at the trajectory's frame rate with linear interpolation: at every
//! keyframe the file reproduces the hand layer's vertices exactly (to f32 rounding), and
//! a hand model with pose-dependent correctives (MANO's) needs nothing a skin cannot
//! give. Skinning would be smaller but reproduces only linear blend skinning.
//!
//! Marked frames (penetrating ones, in the evaluation) show the hand in red: each motion
//! has two hand nodes sharing one geometry, a skin-coloured and a red one, and a
//! step-interpolated scale animation shows exactly one of them per frame.
//!
//! Coordinates: the project's frames are z-up, metres; glTF is y-up, metres. The root
//! node turns the one into the other (−90° about x), so the meshes' own coordinates stay
//! the project's.

pub mod read;

use std::path::Path;

use gltf_json as json;
use json::validation::Checked::Valid;
use json::validation::USize64;
use mesh::TriMesh;

/// What cannot be written, naming the file where there is one.
#[derive(Debug, thiserror::Error)]
pub enum GltfError {
    #[error("glTF motion: {0}")]
    Input(String),
    #[error(transparent)]
    File(#[from] util::FileError),
}

/// One hand motion: the vertices of every frame (the same count in each; the hand's
/// closed mesh) and which frames are marked.
#[derive(Debug, Clone)]
pub struct Motion {
    /// Shown by viewers (e.g. "plan", "straight line").
    pub name: String,
    /// `[F][V]` vertices, metres, in the object's frame.
    pub frames: Vec<Vec<[f64; 3]>>,
    /// `[F]`: frames drawn in the marked (red) material.
    pub marked: Vec<bool>,
}

/// The file's content: an object, the hand's triangles, motions to show side by side.
#[derive(Debug, Clone)]
pub struct Scene<'a> {
    pub object: &'a TriMesh,
    /// The hand's triangles, indexing every frame's vertices.
    pub hand_faces: &'a [[u32; 3]],
    pub motions: Vec<Motion>,
    /// Frames per second of every motion.
    pub fps: f64,
}

/// Gap between two motions' copies of the scene, metres.
const GAP: f64 = 0.05;
/// −90° about x: the project's z-up to glTF's y-up.
const Z_UP_TO_Y_UP: [f32; 4] = [
    -std::f32::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
    std::f32::consts::FRAC_1_SQRT_2,
];
const OBJECT_RGBA: [f32; 4] = [0.62, 0.66, 0.72, 1.0];
const HAND_RGBA: [f32; 4] = [0.88, 0.71, 0.58, 1.0];
const MARKED_RGBA: [f32; 4] = [0.86, 0.12, 0.10, 1.0];

/// Where each motion's copy of the scene sits along x (the project's frame), centred.
pub fn offsets(scene: &Scene<'_>) -> Vec<f64> {
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    let all = scene
        .object
        .vertices
        .iter()
        .chain(scene.motions.iter().flat_map(|m| m.frames.iter().flatten()));
    for v in all {
        lo = lo.min(v[0]);
        hi = hi.max(v[0]);
    }
    let step = (hi - lo).max(0.0) + GAP;
    let n = scene.motions.len() as f64;
    (0..scene.motions.len())
        .map(|i| (i as f64 - 0.5 * (n - 1.0)) * step)
        .collect()
}

fn check(scene: &Scene<'_>) -> Result<usize, GltfError> {
    let bad = |m: String| Err(GltfError::Input(m));
    if !(scene.fps.is_finite() && scene.fps > 0.0) {
        return bad(format!("frame rate {} is not a positive number", scene.fps));
    }
    if scene.motions.is_empty() {
        return bad("no motion to write".into());
    }
    let ov = scene.object.vertices.len();
    if ov == 0 || scene.object.faces.is_empty() {
        return bad("the object has no triangles".into());
    }
    if scene
        .object
        .vertices
        .iter()
        .flatten()
        .any(|x| !x.is_finite())
    {
        return bad("an object vertex is not finite".into());
    }
    if let Some(f) = scene
        .object
        .faces
        .iter()
        .find(|f| f.iter().any(|&i| i as usize >= ov))
    {
        return bad(format!(
            "object triangle {f:?} indexes past its {ov} vertices"
        ));
    }
    let nv = scene
        .motions
        .first()
        .and_then(|m| m.frames.first())
        .map_or(0, Vec::len);
    if nv == 0 || scene.hand_faces.is_empty() {
        return bad("the hand has no vertices or no triangles".into());
    }
    if let Some(f) = scene
        .hand_faces
        .iter()
        .find(|f| f.iter().any(|&i| i as usize >= nv))
    {
        return bad(format!(
            "hand triangle {f:?} indexes past its {nv} vertices"
        ));
    }
    let frames = scene.motions[0].frames.len();
    for m in &scene.motions {
        if m.frames.len() < 2 {
            return bad(format!(
                "motion `{}` has {} frame(s); an animation needs at least 2",
                m.name,
                m.frames.len()
            ));
        }
        if m.frames.len() != frames {
            return bad(format!(
                "motion `{}` has {} frames, the first motion {frames}",
                m.name,
                m.frames.len()
            ));
        }
        if m.marked.len() != m.frames.len() {
            return bad(format!(
                "motion `{}`: {} marks for {} frames",
                m.name,
                m.marked.len(),
                m.frames.len()
            ));
        }
        for (k, f) in m.frames.iter().enumerate() {
            if f.len() != nv {
                return bad(format!(
                    "motion `{}` frame {k} has {} vertices, frame 0 of the first motion {nv}",
                    m.name,
                    f.len()
                ));
            }
            if f.iter().flatten().any(|x| !x.is_finite()) {
                return bad(format!(
                    "motion `{}` frame {k}: a vertex is not finite",
                    m.name
                ));
            }
        }
    }
    Ok(frames)
}

/// The binary buffer and the JSON that indexes it, built together.
struct Builder {
    root: json::Root,
    bin: Vec<u8>,
}

impl Builder {
    fn view(
        &mut self,
        bytes: &[u8],
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::buffer::View> {
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        self.root.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            extensions: None,
            extras: Default::default(),
            name: None,
            target: target.map(Valid),
        })
    }

    fn accessor(
        &mut self,
        bytes: &[u8],
        count: usize,
        component: json::accessor::ComponentType,
        type_: json::accessor::Type,
        bounds: Option<(Vec<f32>, Vec<f32>)>,
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::Accessor> {
        let view = self.view(bytes, target);
        let (min, max) = match bounds {
            Some((lo, hi)) => (Some(json::Value::from(lo)), Some(json::Value::from(hi))),
            None => (None, None),
        };
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(type_),
            min,
            max,
            name: None,
            normalized: false,
            sparse: None,
        })
    }

    /// VEC3 f32 with the min/max glTF requires of positions.
    fn vec3s(
        &mut self,
        pts: &[[f32; 3]],
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::Accessor> {
        let (mut lo, mut hi) = ([f32::MAX; 3], [f32::MIN; 3]);
        for p in pts {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let bytes: Vec<u8> = pts.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
        self.accessor(
            &bytes,
            pts.len(),
            json::accessor::ComponentType::F32,
            json::accessor::Type::Vec3,
            Some((lo.to_vec(), hi.to_vec())),
            target,
        )
    }

    fn scalars(&mut self, xs: &[f32], bounds: bool) -> json::Index<json::Accessor> {
        let bytes: Vec<u8> = xs.iter().flat_map(|x| x.to_le_bytes()).collect();
        let b = bounds.then(|| {
            let lo = xs.iter().copied().fold(f32::MAX, f32::min);
            let hi = xs.iter().copied().fold(f32::MIN, f32::max);
            (vec![lo], vec![hi])
        });
        self.accessor(
            &bytes,
            xs.len(),
            json::accessor::ComponentType::F32,
            json::accessor::Type::Scalar,
            b,
            None,
        )
    }

    fn indices(&mut self, faces: &[[u32; 3]]) -> json::Index<json::Accessor> {
        let bytes: Vec<u8> = faces
            .iter()
            .flatten()
            .flat_map(|i| i.to_le_bytes())
            .collect();
        self.accessor(
            &bytes,
            faces.len() * 3,
            json::accessor::ComponentType::U32,
            json::accessor::Type::Scalar,
            None,
            Some(json::buffer::Target::ElementArrayBuffer),
        )
    }

    fn material(&mut self, name: &str, rgba: [f32; 4]) -> json::Index<json::Material> {
        self.root.push(json::Material {
            name: Some(name.into()),
            pbr_metallic_roughness: json::material::PbrMetallicRoughness {
                base_color_factor: json::material::PbrBaseColorFactor(rgba),
                metallic_factor: json::material::StrengthFactor(0.0),
                roughness_factor: json::material::StrengthFactor(0.8),
                ..Default::default()
            },
            ..Default::default()
        })
    }

    fn mesh(
        &mut self,
        name: String,
        positions: json::Index<json::Accessor>,
        indices: json::Index<json::Accessor>,
        material: json::Index<json::Material>,
        targets: Option<Vec<json::Index<json::Accessor>>>,
    ) -> json::Index<json::Mesh> {
        let weights = targets.as_ref().map(|t| vec![0.0; t.len()]);
        let targets = targets.map(|t| {
            t.into_iter()
                .map(|p| json::mesh::MorphTarget {
                    positions: Some(p),
                    normals: None,
                    tangents: None,
                })
                .collect()
        });
        let mut attributes = std::collections::BTreeMap::new();
        attributes.insert(Valid(json::mesh::Semantic::Positions), positions);
        self.root.push(json::Mesh {
            extensions: None,
            extras: Default::default(),
            name: Some(name),
            primitives: vec![json::mesh::Primitive {
                attributes,
                extensions: None,
                extras: Default::default(),
                indices: Some(indices),
                material: Some(material),
                mode: Valid(json::mesh::Mode::Triangles),
                targets,
            }],
            weights,
        })
    }
}

fn f32s(v: &[[f64; 3]]) -> Vec<[f32; 3]> {
    v.iter().map(|p| p.map(|x| x as f32)).collect()
}

/// The scene as the bytes of a `.glb` file.
pub fn to_glb(scene: &Scene<'_>) -> Result<Vec<u8>, GltfError> {
    let frames = check(scene)?;
    let mut b = Builder {
        root: json::Root::default(),
        bin: Vec::new(),
    };
    b.root.asset.generator = Some(format!("tpgp-rs motion-gltf {}", env!("CARGO_PKG_VERSION")));
    let object_mat = b.material("object", OBJECT_RGBA);
    let hand_mat = b.material("hand", HAND_RGBA);
    let marked_mat = b.material("hand, penetrating", MARKED_RGBA);
    let array = Some(json::buffer::Target::ArrayBuffer);
    let obj_pos = b.vec3s(&f32s(&scene.object.vertices), array);
    let obj_idx = b.indices(&scene.object.faces);
    let object_mesh = b.mesh("object".into(), obj_pos, obj_idx, object_mat, None);
    let hand_idx = b.indices(scene.hand_faces);
    let times: Vec<f32> = (0..frames).map(|k| (k as f64 / scene.fps) as f32).collect();
    let input = b.scalars(&times, true);
    // Frame k shows target k − 1 at weight 1 (frame 0 is the base): one-hot rows.
    let mut weights = vec![0f32; frames * (frames - 1)];
    for k in 1..frames {
        weights[k * (frames - 1) + (k - 1)] = 1.0;
    }
    let weights_out = b.scalars(&weights, false);
    let mut samplers = vec![json::animation::Sampler {
        extensions: None,
        extras: Default::default(),
        input,
        interpolation: Valid(json::animation::Interpolation::Linear),
        output: weights_out,
    }];
    let mut channels = Vec::new();
    let mut tracks = Vec::new();
    for (m, dx) in scene.motions.iter().zip(offsets(scene)) {
        let base = f32s(&m.frames[0]);
        let pos = b.vec3s(&base, array);
        let targets: Vec<_> = m.frames[1..]
            .iter()
            .map(|f| {
                let d: Vec<[f32; 3]> = f32s(f)
                    .iter()
                    .zip(&base)
                    .map(|(p, q)| [p[0] - q[0], p[1] - q[1], p[2] - q[2]])
                    .collect();
                b.vec3s(&d, array)
            })
            .collect();
        let hand = b.mesh(
            format!("{} hand", m.name),
            pos,
            hand_idx,
            hand_mat,
            Some(targets.clone()),
        );
        let red = b.mesh(
            format!("{} hand, penetrating", m.name),
            pos,
            hand_idx,
            marked_mat,
            Some(targets),
        );
        let object = b.root.push(json::Node {
            mesh: Some(object_mesh),
            name: Some(format!("{} object", m.name)),
            ..Default::default()
        });
        let mut hand_nodes = Vec::new();
        for (mesh, shown) in [(hand, false), (red, true)] {
            let first = m.marked[0] == shown;
            let node = b.root.push(json::Node {
                mesh: Some(mesh),
                name: Some(b.root.meshes[mesh.value()].name.clone().unwrap_or_default()),
                scale: Some(if first { [1.0; 3] } else { [0.0; 3] }),
                ..Default::default()
            });
            let scales: Vec<[f32; 3]> = m
                .marked
                .iter()
                .map(|&mk| if mk == shown { [1.0; 3] } else { [0.0; 3] })
                .collect();
            let out = b.vec3s(&scales, None);
            let sampler = json::Index::push(
                &mut samplers,
                json::animation::Sampler {
                    extensions: None,
                    extras: Default::default(),
                    input,
                    interpolation: Valid(json::animation::Interpolation::Step),
                    output: out,
                },
            );
            for (s, path) in [
                (
                    json::Index::new(0),
                    json::animation::Property::MorphTargetWeights,
                ),
                (sampler, json::animation::Property::Scale),
            ] {
                channels.push(json::animation::Channel {
                    sampler: s,
                    target: json::animation::Target {
                        extensions: None,
                        extras: Default::default(),
                        node,
                        path: Valid(path),
                    },
                    extensions: None,
                    extras: Default::default(),
                });
            }
            hand_nodes.push(node);
        }
        let mut children = vec![object];
        children.extend(hand_nodes);
        tracks.push(b.root.push(json::Node {
            name: Some(m.name.clone()),
            translation: Some([dx as f32, 0.0, 0.0]),
            children: Some(children),
            ..Default::default()
        }));
    }
    let root = b.root.push(json::Node {
        name: Some("z-up to y-up".into()),
        rotation: Some(json::scene::UnitQuaternion(Z_UP_TO_Y_UP)),
        children: Some(tracks),
        ..Default::default()
    });
    let names: Vec<&str> = scene.motions.iter().map(|m| m.name.as_str()).collect();
    b.root.push(json::Animation {
        extensions: None,
        extras: Default::default(),
        channels,
        name: Some(names.join(" | ")),
        samplers,
    });
    let s = b.root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: Some("grasping motion".into()),
        nodes: vec![root],
    });
    b.root.scene = Some(s);
    b.root.buffers.push(json::Buffer {
        byte_length: USize64::from(b.bin.len()),
        extensions: None,
        extras: Default::default(),
        name: None,
        uri: None,
    });
    let text = json::serialize::to_string(&b.root)
        .map_err(|e| GltfError::Input(format!("serialising the glTF JSON: {e}")))?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0, // written by `to_writer`
        },
        json: std::borrow::Cow::Owned(text.into_bytes()),
        bin: Some(std::borrow::Cow::Owned(b.bin)),
    };
    let mut out = Vec::new();
    glb.to_writer(&mut out)
        .map_err(|e| GltfError::Input(format!("writing the binary container: {e}")))?;
    if out.len() > u32::MAX as usize {
        return Err(GltfError::Input(format!(
            "{} bytes: past binary glTF's 4 GiB limit",
            out.len()
        )));
    }
    Ok(out)
}

/// Writes the scene as a `.glb` file (atomically: a temporary file renamed into place).
pub fn write(path: &Path, scene: &Scene<'_>) -> Result<(), GltfError> {
    let bytes = to_glb(scene).map_err(|e| match e {
        GltfError::Input(m) => GltfError::Input(format!("{}: {m}", path.display())),
        other => other,
    })?;
    util::atomic::write_bytes(path, &bytes)?;
    Ok(())
}
