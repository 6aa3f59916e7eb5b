//! Is this mesh a solid we can trust for signed distances and volumes?
//!
//! Errors (the mesh is refused): no triangles, NaN/inf coordinates, holes, non-manifold
//! edges, inconsistent orientation, inside-out (negative volume), degenerate (zero-area)
//! faces, an implausible scale for a household object in metres (a millimetre file is
//! ~1000× too big). Warnings (reported, tolerated): self-intersections, which real scans
//! (several YCB meshes) have and which winding-number signs tolerate.
//!
//! An inside-out or inconsistently oriented mesh is repaired only when asked
//! ([`Options::fix_orientation`]), never silently.

use std::collections::HashMap;
use std::fmt;

use crate::TriMesh;

/// What the user allows.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// Multiply coordinates by this first (0.001 for a millimetre file).
    pub scale: f64,
    /// Re-orient faces consistently (and outward) instead of refusing the mesh.
    pub fix_orientation: bool,
    /// Largest plausible bounding-box diagonal, metres.
    pub max_extent: f64,
    /// Smallest plausible bounding-box diagonal, metres.
    pub min_extent: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            scale: 1.0,
            fix_orientation: false,
            max_extent: 3.0,
            min_extent: 0.005,
        }
    }
}

/// One problem found.
#[derive(Debug, Clone, PartialEq)]
pub enum Defect {
    Empty,
    NonFinite { vertex: usize },
    Holes { boundary_edges: usize },
    NonManifold { edges: usize, vertices: usize },
    Misoriented { edges: usize },
    InsideOut { volume: f64 },
    Degenerate { faces: usize },
    Scale { extent: f64, hint: String },
    SelfIntersections { pairs: usize },
}

impl Defect {
    /// Warnings do not make a mesh unusable.
    pub fn is_error(&self) -> bool {
        !matches!(self, Defect::SelfIntersections { .. })
    }
}

impl fmt::Display for Defect {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Defect::Empty => write!(f, "no triangles"),
            Defect::NonFinite { vertex } => {
                write!(f, "vertex {vertex} has a NaN or infinite coordinate")
            }
            Defect::Holes { boundary_edges } => write!(
                f,
                "not closed: {boundary_edges} edges belong to one face only (a hole or missing face)"
            ),
            Defect::NonManifold { edges, vertices } => write!(
                f,
                "not manifold: {edges} edges shared by 3+ faces, {vertices} pinched vertices"
            ),
            Defect::Misoriented { edges } => write!(
                f,
                "inconsistent orientation: {edges} edges traversed the same way by both faces \
                 (use --fix-orientation to re-orient)"
            ),
            Defect::InsideOut { volume } => write!(
                f,
                "inside out: signed volume {volume:.3e} m³ is negative (use --fix-orientation to flip)"
            ),
            Defect::Degenerate { faces } => write!(f, "{faces} degenerate (zero-area) faces"),
            Defect::Scale { extent, hint } => write!(
                f,
                "implausible size: bounding-box diagonal {extent:.4} m; {hint}"
            ),
            Defect::SelfIntersections { pairs } => write!(
                f,
                "warning: {pairs} pairs of faces intersect (tolerated: inside tests stay right away from the crossings)"
            ),
        }
    }
}

/// The result of [`check`]: the (possibly scaled / re-oriented) mesh and what was found.
#[derive(Debug, Clone)]
pub struct Report {
    pub mesh: TriMesh,
    pub defects: Vec<Defect>,
    /// Faces flipped by `fix_orientation`.
    pub flipped_faces: usize,
    pub volume: f64,
    pub extent: f64,
}

impl Report {
    pub fn errors(&self) -> impl Iterator<Item = &Defect> {
        self.defects.iter().filter(|d| d.is_error())
    }
    pub fn is_valid(&self) -> bool {
        self.errors().next().is_none()
    }
    /// All errors in one line, for an error message.
    pub fn error_summary(&self) -> String {
        self.errors()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// A mesh file that could not be read, or was read and refused.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error(transparent)]
    Read(#[from] crate::read::ReadError),
    #[error("{path}: {summary}")]
    Invalid {
        path: std::path::PathBuf,
        summary: String,
        report: Box<Report>,
    },
}

/// Reads a mesh file and checks it; an invalid mesh is an error naming the file and
/// every defect. Warnings stay in the returned report.
pub fn load(path: &std::path::Path, opts: &Options) -> Result<Report, LoadError> {
    let m = crate::read(path)?;
    let r = check(&m, opts);
    if r.is_valid() {
        Ok(r)
    } else {
        Err(LoadError::Invalid {
            path: path.to_owned(),
            summary: r.error_summary(),
            report: Box::new(r),
        })
    }
}

/// Checks (and, if asked, scales and re-orients) `mesh`.
pub fn check(mesh: &TriMesh, opts: &Options) -> Report {
    let mut m = mesh.clone();
    let mut defects = Vec::new();
    let mut flipped = 0;
    if opts.scale != 1.0 {
        for v in &mut m.vertices {
            for c in v.iter_mut() {
                *c *= opts.scale;
            }
        }
    }
    if m.faces.is_empty() {
        defects.push(Defect::Empty);
    }
    if let Some(i) = m
        .vertices
        .iter()
        .position(|v| v.iter().any(|x| !x.is_finite()))
    {
        defects.push(Defect::NonFinite { vertex: i });
        return Report {
            mesh: m,
            defects,
            flipped_faces: 0,
            volume: f64::NAN,
            extent: f64::NAN,
        };
    }
    let degenerate = m
        .faces
        .iter()
        .filter(|f| {
            let [a, b, c] = f.map(|i| m.vertices[i as usize]);
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            n[0] * n[0] + n[1] * n[1] + n[2] * n[2] == 0.0
        })
        .count();
    if degenerate > 0 {
        defects.push(Defect::Degenerate { faces: degenerate });
    }
    let mut topo = m.topology();
    if topo.misoriented_edges > 0 && opts.fix_orientation && topo.nonmanifold_edges == 0 {
        flipped = reorient(&mut m);
        topo = m.topology();
    }
    if topo.boundary_edges > 0 {
        defects.push(Defect::Holes {
            boundary_edges: topo.boundary_edges,
        });
    }
    if topo.nonmanifold_edges > 0 || topo.nonmanifold_vertices > 0 {
        defects.push(Defect::NonManifold {
            edges: topo.nonmanifold_edges,
            vertices: topo.nonmanifold_vertices,
        });
    }
    if topo.misoriented_edges > 0 {
        defects.push(Defect::Misoriented {
            edges: topo.misoriented_edges,
        });
    }
    let mut volume = m.signed_volume();
    let closed = topo.boundary_edges == 0 && topo.misoriented_edges == 0;
    if closed && volume < 0.0 {
        if opts.fix_orientation {
            m.flip_orientation();
            flipped += m.faces.len();
            volume = -volume;
        } else {
            defects.push(Defect::InsideOut { volume });
        }
    }
    let extent = m
        .bounds()
        .map(|(lo, hi)| {
            ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt()
        })
        .unwrap_or(0.0);
    if extent > opts.max_extent {
        let hint = if extent / 1000.0 <= opts.max_extent && extent / 1000.0 >= opts.min_extent {
            "this looks like millimetres: rerun with --scale 0.001".to_owned()
        } else if extent / 100.0 <= opts.max_extent {
            "this looks like centimetres: rerun with --scale 0.01".to_owned()
        } else {
            format!(
                "lengths must be metres; objects larger than {} m are refused",
                opts.max_extent
            )
        };
        defects.push(Defect::Scale { extent, hint });
    } else if extent < opts.min_extent && !m.faces.is_empty() {
        defects.push(Defect::Scale {
            extent,
            hint: format!(
                "smaller than {} m: lengths must be metres (--scale to convert)",
                opts.min_extent
            ),
        });
    }
    let pairs = crate::intersect::self_intersections(&m);
    if pairs > 0 {
        defects.push(Defect::SelfIntersections { pairs });
    }
    Report {
        mesh: m,
        defects,
        flipped_faces: flipped,
        volume,
        extent,
    }
}

/// Makes orientation consistent per connected component by flood fill across shared
/// edges, then turns each component outward. Returns the number of faces flipped.
pub fn reorient(m: &mut TriMesh) -> usize {
    let nf = m.faces.len();
    let original = m.faces.clone();
    let mut by_edge: HashMap<(u32, u32), Vec<usize>> = HashMap::new();
    for (fi, f) in m.faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            by_edge.entry((a.min(b), a.max(b))).or_default().push(fi);
        }
    }
    let has_directed =
        |f: &[u32; 3], a: u32, b: u32| (0..3).any(|k| f[k] == a && f[(k + 1) % 3] == b);
    let mut seen = vec![false; nf];
    for start in 0..nf {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        let mut stack = vec![start];
        let mut component = vec![start];
        while let Some(fi) = stack.pop() {
            let f = m.faces[fi];
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                for &g in &by_edge[&(a.min(b), a.max(b))] {
                    if seen[g] {
                        continue;
                    }
                    seen[g] = true;
                    // A consistent neighbour traverses the shared edge b → a.
                    if has_directed(&m.faces[g], a, b) {
                        m.faces[g].swap(1, 2);
                    }
                    stack.push(g);
                    component.push(g);
                }
            }
        }
        let sub = TriMesh::new(
            m.vertices.clone(),
            component.iter().map(|&i| m.faces[i]).collect(),
        );
        if sub.signed_volume() < 0.0 {
            for &i in &component {
                m.faces[i].swap(1, 2);
            }
        }
    }
    m.faces
        .iter()
        .zip(&original)
        .filter(|(a, b)| a != b)
        .count()
}
