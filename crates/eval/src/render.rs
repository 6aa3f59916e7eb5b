//! Trajectory figures in the spirit of the paper's Fig. 1/3: the object and a few hand
//! frames of each trajectory, ghosted, side by side on one shared camera, with the hand
//! triangles that lie inside the object drawn red. A small software rasteriser
//! (orthographic, per-layer depth buffers, back-to-front blending); PNG out.

use mesh::TriMesh;
use mesh::vec3::{cross, dot, normalize, sub};

use crate::EvalError;

/// One panel: the object and a trajectory's hand meshes, in order (the last is the
/// grasp). `inside[k][v]` marks the vertices of frame k that are inside the object.
pub struct Panel<'a> {
    pub object: &'a TriMesh,
    pub hands: Vec<TriMesh>,
    pub inside: Vec<Vec<bool>>,
}

/// Image size per panel, pixels, and how many hand frames each panel shows.
#[derive(Debug, Clone, Copy)]
pub struct Style {
    pub width: usize,
    pub height: usize,
    pub frames_shown: usize,
}

impl Default for Style {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            frames_shown: 6,
        }
    }
}

struct Camera {
    right: [f64; 3],
    up: [f64; 3],
    /// Points away from the viewer.
    view: [f64; 3],
    centre: [f64; 3],
    scale: f64,
    w: usize,
    h: usize,
}

impl Camera {
    /// A side view of the approach (perpendicular to start → end in the horizontal
    /// plane), looking 25° down, framing every mesh of every panel with a margin.
    fn fit(panels: &[Panel<'_>], w: usize, h: usize) -> Result<Self, EvalError> {
        let pts: Vec<[f64; 3]> = vertices(panels).copied().collect();
        if pts.is_empty() || pts.iter().flatten().any(|x| !x.is_finite()) {
            return Err(EvalError::Input(
                "render: no geometry, or a vertex is NaN".into(),
            ));
        }
        let mean = |m: &TriMesh| {
            let n = m.vertices.len().max(1) as f64;
            [0, 1, 2].map(|k| m.vertices.iter().map(|v| v[k]).sum::<f64>() / n)
        };
        let approach = panels
            .iter()
            .find(|p| p.hands.len() >= 2)
            .map(|p| sub(mean(&p.hands[p.hands.len() - 1]), mean(&p.hands[0])))
            .unwrap_or([1.0, 0.0, 0.0]);
        let flat = [approach[0], approach[1], 0.0];
        let side = if dot(flat, flat) < 1e-12 {
            [0.0, 1.0, 0.0]
        } else {
            normalize(cross([0.0, 0.0, 1.0], flat))
        };
        let down = 25f64.to_radians();
        let view = normalize([side[0] * down.cos(), side[1] * down.cos(), -down.sin()]);
        let right = normalize(cross(view, [0.0, 0.0, 1.0]));
        let up = cross(right, view);
        let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
        for p in &pts {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let centre = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
        let (mut ex, mut ey) = (1e-6f64, 1e-6f64);
        for p in &pts {
            let d = sub(*p, centre);
            ex = ex.max(dot(d, right).abs());
            ey = ey.max(dot(d, up).abs());
        }
        let scale = 0.45 * (w as f64 / ex).min(h as f64 / ey);
        Ok(Self {
            right,
            up,
            view,
            centre,
            scale,
            w,
            h,
        })
    }

    /// Pixel coordinates and depth (larger = farther).
    fn project(&self, p: [f64; 3]) -> [f64; 3] {
        let d = sub(p, self.centre);
        [
            self.w as f64 / 2.0 + self.scale * dot(d, self.right),
            self.h as f64 / 2.0 - self.scale * dot(d, self.up),
            dot(d, self.view),
        ]
    }
}

/// One layer: depth and colour per pixel (depth +∞ where empty).
struct Layer {
    depth: Vec<f64>,
    rgb: Vec<[f64; 3]>,
    alpha: Vec<f64>,
}

/// Per face: colour and opacity.
type Paint<'p> = &'p dyn Fn(usize) -> ([f64; 3], f64);

fn rasterise(cam: &Camera, m: &TriMesh, paint: Paint<'_>, shaded: bool) -> Layer {
    let (w, h) = (cam.w, cam.h);
    let mut l = Layer {
        depth: vec![f64::INFINITY; w * h],
        rgb: vec![[1.0; 3]; w * h],
        alpha: vec![0.0; w * h],
    };
    let proj: Vec<[f64; 3]> = m.vertices.iter().map(|v| cam.project(*v)).collect();
    for (fi, f) in m.faces.iter().enumerate() {
        let [a, b, c] = f.map(|i| proj[i as usize]);
        let n = cross(
            sub(m.vertices[f[1] as usize], m.vertices[f[0] as usize]),
            sub(m.vertices[f[2] as usize], m.vertices[f[0] as usize]),
        );
        let len = dot(n, n).sqrt();
        if len < 1e-18 {
            continue;
        }
        // A headlight, two-sided: meshes may be seen from inside.
        let shade = if shaded {
            0.3 + 0.7 * (dot(n, cam.view) / len).abs()
        } else {
            1.0
        };
        let (rgb, alpha) = paint(fi);
        let base = rgb.map(|x| x * shade);
        let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = a[0].min(b[0]).min(c[0]).floor().max(0.0) as usize;
        let x1 = (a[0].max(b[0]).max(c[0]).ceil() as usize).min(w.saturating_sub(1));
        let y0 = a[1].min(b[1]).min(c[1]).floor().max(0.0) as usize;
        let y1 = (a[1].max(b[1]).max(c[1]).ceil() as usize).min(h.saturating_sub(1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = ((b[0] - px) * (c[1] - py) - (b[1] - py) * (c[0] - px)) / area;
                let w1 = ((c[0] - px) * (a[1] - py) - (c[1] - py) * (a[0] - px)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * a[2] + w1 * b[2] + w2 * c[2];
                let i = y * w + x;
                if z < l.depth[i] {
                    l.depth[i] = z;
                    l.rgb[i] = base;
                    l.alpha[i] = alpha;
                }
            }
        }
    }
    l
}

/// Every vertex drawn: the objects and all hand frames of every panel.
fn vertices<'p>(panels: &'p [Panel<'_>]) -> impl Iterator<Item = &'p [f64; 3]> {
    panels.iter().flat_map(|p| {
        p.object
            .vertices
            .iter()
            .chain(p.hands.iter().flat_map(|m| m.vertices.iter()))
    })
}

/// The table top z = 0 under everything drawn, a little wider than it.
fn table(panels: &[Panel<'_>]) -> TriMesh {
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for v in vertices(panels) {
        for k in 0..2 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    let pad = 0.3 * (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let (x0, x1, y0, y1) = (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad);
    TriMesh::new(
        vec![[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]],
        vec![[0, 1, 2], [0, 2, 3]],
    )
}

/// The panels side by side as RGB bytes (`panels × width` by `height`).
pub fn render_rgb(panels: &[Panel<'_>], style: Style) -> Result<Vec<u8>, EvalError> {
    let (w, h) = (style.width.max(16), style.height.max(16));
    let cam = Camera::fit(panels, w, h)?;
    let full_w = w * panels.len();
    let mut out = vec![255u8; full_w * h * 3];
    for (pi, p) in panels.iter().enumerate() {
        if p.inside.len() != p.hands.len()
            || p.hands
                .iter()
                .zip(&p.inside)
                .any(|(m, f)| f.len() != m.vertices.len())
        {
            return Err(EvalError::Input(
                "render: one inside flag per hand vertex and frame".into(),
            ));
        }
        let mut layers = vec![
            rasterise(&cam, &table(panels), &|_| ([0.93, 0.93, 0.91], 1.0), false),
            rasterise(&cam, p.object, &|_| ([0.55, 0.62, 0.72], 0.45), true),
        ];
        let n = p.hands.len();
        let shown = style.frames_shown.clamp(1, n.max(1));
        let pick: Vec<usize> = (0..shown)
            .map(|k| {
                if shown == 1 {
                    n - 1
                } else {
                    k * (n - 1) / (shown - 1)
                }
            })
            .collect();
        for (rank, &k) in pick.iter().enumerate() {
            let m = &p.hands[k];
            let inside = &p.inside[k];
            let last = rank + 1 == pick.len();
            // Early frames light, the grasp dark; penetrating triangles red.
            let t = rank as f64 / (pick.len().max(2) - 1) as f64;
            let skin = [0.95 - 0.25 * t, 0.80 - 0.30 * t, 0.62 - 0.30 * t];
            let ghost = if last { 0.95 } else { 0.45 };
            layers.push(rasterise(
                &cam,
                m,
                &|fi| {
                    if m.faces[fi].iter().any(|&v| inside[v as usize]) {
                        ([0.9, 0.05, 0.05], 0.95)
                    } else {
                        (skin, ghost)
                    }
                },
                true,
            ));
        }
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let mut hits: Vec<&Layer> =
                    layers.iter().filter(|l| l.depth[i].is_finite()).collect();
                hits.sort_by(|a, b| b.depth[i].total_cmp(&a.depth[i]));
                let mut c = [1.0f64; 3];
                for l in hits {
                    let a = l.alpha[i];
                    for k in 0..3 {
                        c[k] = c[k] * (1.0 - a) + l.rgb[i][k] * a;
                    }
                }
                let o = (y * full_w + pi * w + x) * 3;
                for k in 0..3 {
                    out[o + k] = (c[k].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        }
        // A thin separator between panels.
        if pi > 0 {
            for y in 0..h {
                let o = (y * full_w + pi * w) * 3;
                out[o..o + 3].copy_from_slice(&[80, 80, 80]);
            }
        }
    }
    Ok(out)
}

/// Writes the panels as a PNG file.
pub fn write_png(
    path: &std::path::Path,
    panels: &[Panel<'_>],
    style: Style,
) -> Result<(), EvalError> {
    let rgb = render_rgb(panels, style)?;
    let file_err = |e: &dyn std::fmt::Display| EvalError::File {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let (w, h) = (style.width.max(16) * panels.len(), style.height.max(16));
    util::atomic::write_with(path, |bw| {
        let mut enc = png::Encoder::new(bw, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(std::io::Error::other)?;
        wr.write_image_data(&rgb).map_err(std::io::Error::other)?;
        wr.finish().map_err(std::io::Error::other)
    })
    .map_err(|e| file_err(&e.message))
}

/// The panel of a trajectory: closed hand meshes of `frames` (posed vertices) and which
/// vertices lie inside the object by its exact signed distance.
pub fn panel<'a>(
    model: &mano::HandModel,
    object: &'a TriMesh,
    exact: &sdf::ExactSdf,
    frames: &[Vec<[f64; 3]>],
) -> Panel<'a> {
    let hands: Vec<TriMesh> = frames
        .iter()
        .map(|v| metrics::closed_hand(model, v))
        .collect();
    let inside = hands
        .iter()
        .map(|m| {
            exact
                .distance_many(&m.vertices)
                .into_iter()
                .map(|d| d < 0.0)
                .collect()
        })
        .collect();
    Panel {
        object,
        hands,
        inside,
    }
}
