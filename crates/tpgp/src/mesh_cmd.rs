//! `tpgp mesh …`: check meshes, query signed distances, overlap volumes, object set.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use mesh::validate::{self, Options};

#[derive(Subcommand)]
pub enum MeshCmd {
    /// Validation report for each file (closed, oriented, scale, self-intersections);
    /// non-zero exit when any file has errors.
    Check {
        files: Vec<PathBuf>,
        #[command(flatten)]
        opts: LoadOpts,
        /// Write each checked (scaled / re-oriented) mesh into this folder as OBJ.
        #[arg(long)]
        write_fixed: Option<PathBuf>,
    },
    /// Signed distances, closest points and normals of query points.
    Sdf {
        file: PathBuf,
        /// JSON list of [x, y, z] points, metres.
        #[arg(long)]
        points: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        opts: LoadOpts,
    },
    /// Solid intersection volume of two closed meshes by voxel counting.
    Overlap {
        a: PathBuf,
        b: PathBuf,
        /// Voxel edge, metres (the paper's TPV uses 0.5 cm).
        #[arg(long, default_value_t = 0.005)]
        voxel: f64,
        #[command(flatten)]
        opts: LoadOpts,
    },
    /// Write the procedural household object set (OBJ per object + manifest.json).
    Objects {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

#[derive(Args, Clone, Copy)]
pub struct LoadOpts {
    /// Multiply coordinates by this first (0.001 for a millimetre file).
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Re-orient inconsistent or inside-out faces instead of refusing the mesh.
    #[arg(long)]
    fix_orientation: bool,
}

impl LoadOpts {
    fn options(self) -> Options {
        Options {
            scale: self.scale,
            fix_orientation: self.fix_orientation,
            ..Options::default()
        }
    }
}

fn load(path: &std::path::Path, opts: LoadOpts) -> anyhow::Result<mesh::TriMesh> {
    let r = validate::load(path, &opts.options())?;
    for w in r.defects.iter().filter(|d| !d.is_error()) {
        eprintln!("{}: {w}", path.display());
    }
    Ok(r.mesh)
}

pub fn run(cmd: MeshCmd) -> anyhow::Result<()> {
    match cmd {
        MeshCmd::Check {
            files,
            opts,
            write_fixed,
        } => {
            if files.is_empty() {
                bail!("give at least one mesh file");
            }
            let mut bad = 0;
            for f in &files {
                let m = match mesh::read(f) {
                    Ok(m) => m,
                    Err(e) => {
                        println!("{e}");
                        bad += 1;
                        continue;
                    }
                };
                let r = validate::check(&m, &opts.options());
                let status = if r.is_valid() { "ok" } else { "INVALID" };
                println!(
                    "{}: {status} — {} vertices, {} faces, volume {:.2} cm³, extent {:.3} m{}",
                    f.display(),
                    r.mesh.vertices.len(),
                    r.mesh.faces.len(),
                    r.volume * 1e6,
                    r.extent,
                    if r.flipped_faces > 0 {
                        format!(", {} faces flipped", r.flipped_faces)
                    } else {
                        String::new()
                    }
                );
                for d in &r.defects {
                    println!("    {}{d}", if d.is_error() { "error: " } else { "" });
                }
                if !r.is_valid() {
                    bad += 1;
                } else if let Some(dir) = &write_fixed {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("creating {}", dir.display()))?;
                    let name = f
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    mesh::write::obj(&r.mesh, &dir.join(format!("{name}.obj")))?;
                }
            }
            if bad > 0 {
                bail!("{bad} of {} meshes have errors", files.len());
            }
        }
        MeshCmd::Sdf {
            file,
            points,
            out,
            opts,
        } => {
            let m = load(&file, opts)?;
            let text = std::fs::read_to_string(&points)
                .with_context(|| format!("reading {}", points.display()))?;
            let pts: Vec<[f64; 3]> = serde_json::from_str(&text).with_context(|| {
                format!("{}: expected a JSON list of [x, y, z]", points.display())
            })?;
            if let Some(i) = pts.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
                bail!("{}: point {i} is not finite", points.display());
            }
            let s = sdf::ExactSdf::new(&m, &file.display().to_string())?;
            let q = s.query_many(&pts);
            let json: Vec<serde_json::Value> = q
                .iter()
                .map(|q| serde_json::json!({"distance": q.distance, "closest": q.closest, "normal": q.normal}))
                .collect();
            util::atomic::write_bytes(&out, serde_json::to_string(&json)?.as_bytes())?;
            println!(
                "wrote {} signed distances (negative inside, metres) to {}",
                q.len(),
                out.display()
            );
        }
        MeshCmd::Overlap { a, b, voxel, opts } => {
            if !(voxel.is_finite() && voxel > 0.0 && voxel < 0.1) {
                bail!("--voxel {voxel}: give a voxel edge in metres, e.g. 0.005");
            }
            let (ma, mb) = (load(&a, opts)?, load(&b, opts)?);
            let v = mesh::voxel::overlap_volume(&ma, &mb, voxel);
            println!(
                "overlap {:.3} cm³ (voxel {:.1} mm; {} {:.2} cm³, {} {:.2} cm³ by the same count)",
                v * 1e6,
                voxel * 1e3,
                a.display(),
                mesh::voxel::solid_volume(&ma, voxel) * 1e6,
                b.display(),
                mesh::voxel::solid_volume(&mb, voxel) * 1e6
            );
        }
        MeshCmd::Objects { out, seed } => {
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let set = sdf::objects::default_set(seed);
            let mut manifest = Vec::new();
            for o in &set {
                let p = out.join(format!("{}.obj", o.name));
                mesh::write::obj(&o.mesh, &p)?;
                let (lo, hi) = o.mesh.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
                manifest.push(serde_json::json!({
                    "name": o.name, "file": format!("{}.obj", o.name), "kind": o.kind,
                    "volume_cm3": o.mesh.signed_volume() * 1e6, "bbox_min": lo, "bbox_max": hi,
                    "vertices": o.mesh.vertices.len(), "faces": o.mesh.faces.len()
                }));
            }
            let m = serde_json::json!({"seed": seed, "units": "m", "up": "+z, objects stand on z = 0", "objects": manifest});
            util::atomic::write_bytes(
                &out.join("manifest.json"),
                serde_json::to_string_pretty(&m)?.as_bytes(),
            )?;
            println!(
                "wrote {} objects and manifest.json to {}",
                set.len(),
                out.display()
            );
        }
    }
    Ok(())
}
