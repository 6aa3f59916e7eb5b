//! Procedural household objects of real sizes, each a closed, outward, manifold mesh by
//! construction (an implicit solid polygonised with surface nets, then simplified). z is
//! up and every object stands (or lies) on z = 0, centred over the origin in x and y.
//!
//! - [`families`]: fifteen families (cans, boxes from cubes to flat packs, balls, fruit,
//!   bottles, mugs, bowls, plates, bananas, markers, hammers, spatulas, rings, …) whose
//!   dimensions and proportions are drawn per object; [`family_set`] makes `n` of each.
//!   Object `i` of a family depends on (seed, family, i) only, so a smaller set is the
//!   first objects of a larger one.
//! - [`default_set`]: ten fixed, named objects (sizes within ±8 % with the seed), the
//!   shapes the tests measure.
//!
//! The same seed always gives the same meshes.

use mesh::TriMesh;

use util::SplitMix;

/// What kind of object, with its nominal size (metres).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Kind {
    /// Cylinder with rounded rims (a soup can).
    Can { radius: f64, height: f64 },
    /// Box with rounded edges.
    Box { size: [f64; 3] },
    /// A ball.
    Sphere { radius: f64 },
    /// A sphere with dimples at the stem and the calyx.
    Apple { radius: f64 },
    /// Revolved profile: body, shoulder, neck and cap.
    Bottle { radius: f64, height: f64 },
    /// Cup with a torus handle.
    Mug { radius: f64, height: f64 },
    /// Spherical shell cut at its rim, standing on its foot.
    Bowl { radius: f64, height: f64 },
    /// A curved, tapering capsule lying on its side.
    Banana { length: f64, radius: f64 },
    /// A long capsule lying on its side.
    Marker { length: f64, radius: f64 },
    /// A plate: a dish on a foot (half its radius), its underside rising to a 4.5 mm rim
    /// that stands clear of the table by the height less 4.5 mm, as a real plate's does,
    /// so fingers can reach under it.
    Plate { radius: f64, height: f64 },
    /// A torus lying flat on the table.
    Ring { radius: f64, tube: f64 },
    /// A handle lying along x with a head at its +x end (a hammer; a spatula when the
    /// head is a thin blade), both resting on the table.
    Tool {
        handle_length: f64,
        handle_radius: f64,
        head: [f64; 3],
    },
}

/// One family: its name and a draw of its dimensions from uniform ranges.
#[derive(Debug, Clone, Copy)]
pub struct Family {
    pub name: &'static str,
    draw: fn(&mut dyn FnMut(f64, f64) -> f64) -> Kind,
}

impl Family {
    /// The `i`-th object's shape of this family for `seed` (`attempt` > 0: a fresh draw,
    /// for when a draw's mesh fails validation).
    pub fn kind(&self, seed: u64, i: usize, attempt: u64) -> Kind {
        let mut rng = SplitMix(
            seed ^ util::hash_str(self.name)
                ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ attempt.wrapping_mul(0xD1B5_4A32_D192_ED03),
        );
        (self.draw)(&mut |lo, hi| lo + (hi - lo) * rng.uniform())
    }
}

/// The procedural families, with the ranges their dimensions are drawn from (metres): from
/// 2.4 cm balls to 25 cm bottles and tools.
pub fn families() -> Vec<Family> {
    fn f(name: &'static str, draw: fn(&mut dyn FnMut(f64, f64) -> f64) -> Kind) -> Family {
        Family { name, draw }
    }
    vec![
        f("can", |u| Kind::Can {
            radius: u(0.025, 0.05),
            height: u(0.06, 0.16),
        }),
        f("box", |u| Kind::Box {
            size: [u(0.05, 0.12), u(0.03, 0.08), u(0.06, 0.20)],
        }),
        f("cube", |u| {
            let s = u(0.035, 0.08);
            Kind::Box {
                size: [s * u(0.9, 1.1), s * u(0.9, 1.1), s * u(0.9, 1.1)],
            }
        }),
        f("flat_pack", |u| Kind::Box {
            size: [u(0.08, 0.16), u(0.05, 0.10), u(0.012, 0.03)],
        }),
        f("ball", |u| Kind::Sphere {
            radius: u(0.012, 0.06),
        }),
        f("fruit", |u| Kind::Apple {
            radius: u(0.03, 0.05),
        }),
        f("bottle", |u| Kind::Bottle {
            radius: u(0.022, 0.04),
            height: u(0.14, 0.25),
        }),
        f("mug", |u| Kind::Mug {
            radius: u(0.032, 0.05),
            height: u(0.07, 0.12),
        }),
        f("bowl", |u| Kind::Bowl {
            radius: u(0.05, 0.10),
            height: u(0.035, 0.07),
        }),
        f("plate", |u| Kind::Plate {
            radius: u(0.06, 0.11),
            height: u(0.018, 0.03),
        }),
        f("banana", |u| Kind::Banana {
            length: u(0.14, 0.21),
            radius: u(0.014, 0.021),
        }),
        f("marker", |u| Kind::Marker {
            length: u(0.08, 0.16),
            radius: u(0.006, 0.013),
        }),
        f("hammer", |u| Kind::Tool {
            handle_length: u(0.15, 0.25),
            handle_radius: u(0.010, 0.016),
            head: [u(0.025, 0.04), u(0.08, 0.13), u(0.035, 0.045)],
        }),
        f("spatula", |u| Kind::Tool {
            handle_length: u(0.12, 0.2),
            handle_radius: u(0.008, 0.012),
            head: [u(0.06, 0.10), u(0.05, 0.08), u(0.005, 0.008)],
        }),
        f("ring", |u| Kind::Ring {
            radius: u(0.025, 0.05),
            tube: u(0.007, 0.015),
        }),
    ]
}

/// `per_family` objects of every family (named `{family}_{i}`), in family order, each
/// placed on the table. A draw whose mesh fails [`mesh::validate::check`] (a thin shell
/// the simplifier pinched) is replaced by the next draw, up to eight tries.
pub fn family_set(seed: u64, per_family: usize) -> Vec<Object> {
    let jobs: Vec<(Family, usize)> = families()
        .into_iter()
        .flat_map(|f| (0..per_family).map(move |i| (f, i)))
        .collect();
    jobs.into_iter()
        .map(|(f, i)| {
            let mut attempt = 0;
            loop {
                let kind = f.kind(seed, i, attempt);
                let mesh = build(kind);
                attempt += 1;
                if attempt < 8 && !mesh::validate::check(&mesh, &Default::default()).is_valid() {
                    continue;
                }
                break Object {
                    name: format!("{}_{i}", f.name),
                    family: f.name.to_owned(),
                    kind,
                    mesh: on_table(mesh),
                };
            }
        })
        .collect()
}

/// One object of the set.
#[derive(Debug, Clone)]
pub struct Object {
    pub name: String,
    /// Its family ([`families`]); for the default set, the object's own name.
    pub family: String,
    pub kind: Kind,
    pub mesh: TriMesh,
}

/// The names and nominal shapes of the default set.
pub fn catalogue() -> Vec<(&'static str, Kind)> {
    vec![
        (
            "can",
            Kind::Can {
                radius: 0.0335,
                height: 0.101,
            },
        ),
        (
            "sugar_box",
            Kind::Box {
                size: [0.089, 0.038, 0.175],
            },
        ),
        (
            "gelatin_box",
            Kind::Box {
                size: [0.085, 0.030, 0.070],
            },
        ),
        ("ball", Kind::Sphere { radius: 0.033 }),
        ("apple", Kind::Apple { radius: 0.038 }),
        (
            "bottle",
            Kind::Bottle {
                radius: 0.031,
                height: 0.20,
            },
        ),
        (
            "mug",
            Kind::Mug {
                radius: 0.040,
                height: 0.095,
            },
        ),
        (
            "bowl",
            Kind::Bowl {
                radius: 0.080,
                height: 0.055,
            },
        ),
        (
            "banana",
            Kind::Banana {
                length: 0.18,
                radius: 0.018,
            },
        ),
        (
            "marker",
            Kind::Marker {
                length: 0.125,
                radius: 0.0095,
            },
        ),
    ]
}

/// The default set for a seed.
pub fn default_set(seed: u64) -> Vec<Object> {
    catalogue()
        .into_iter()
        .map(|(name, kind)| {
            let mut rng = SplitMix(seed ^ util::hash_str(name));
            let s = 1.0 + 0.08 * (2.0 * rng.uniform() - 1.0);
            let kind = scaled(kind, s);
            Object {
                name: name.to_owned(),
                family: name.to_owned(),
                kind,
                mesh: build(kind),
            }
        })
        .collect()
}

fn scaled(k: Kind, s: f64) -> Kind {
    match k {
        Kind::Can { radius, height } => Kind::Can {
            radius: radius * s,
            height: height * s,
        },
        Kind::Box { size } => Kind::Box {
            size: size.map(|x| x * s),
        },
        Kind::Sphere { radius } => Kind::Sphere { radius: radius * s },
        Kind::Apple { radius } => Kind::Apple { radius: radius * s },
        Kind::Bottle { radius, height } => Kind::Bottle {
            radius: radius * s,
            height: height * s,
        },
        Kind::Mug { radius, height } => Kind::Mug {
            radius: radius * s,
            height: height * s,
        },
        Kind::Bowl { radius, height } => Kind::Bowl {
            radius: radius * s,
            height: height * s,
        },
        Kind::Banana { length, radius } => Kind::Banana {
            length: length * s,
            radius: radius * s,
        },
        Kind::Marker { length, radius } => Kind::Marker {
            length: length * s,
            radius: radius * s,
        },
        Kind::Plate { radius, height } => Kind::Plate {
            radius: radius * s,
            height: height * s,
        },
        Kind::Ring { radius, tube } => Kind::Ring {
            radius: radius * s,
            tube: tube * s,
        },
        Kind::Tool {
            handle_length,
            handle_radius,
            head,
        } => Kind::Tool {
            handle_length: handle_length * s,
            handle_radius: handle_radius * s,
            head: head.map(|x| x * s),
        },
    }
}

type V = [f64; 3];

fn len(p: V) -> f64 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
}
fn smin(a: f64, b: f64, k: f64) -> f64 {
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    b + (a - b) * h - k * h * (1.0 - h)
}
/// Vertical cylinder from z0 to z1 with edges rounded by `rr` (exact SDF).
fn cylinder(p: V, r: f64, z0: f64, z1: f64, rr: f64) -> f64 {
    let rad = (p[0] * p[0] + p[1] * p[1]).sqrt() - (r - rr);
    let half = 0.5 * (z1 - z0);
    let dz = (p[2] - 0.5 * (z0 + z1)).abs() - (half - rr);
    let outside = (rad.max(0.0).powi(2) + dz.max(0.0).powi(2)).sqrt();
    outside + rad.max(dz).min(0.0) - rr
}
fn round_box(p: V, c: V, half: V, rr: f64) -> f64 {
    let q = [0, 1, 2].map(|k| (p[k] - c[k]).abs() - (half[k] - rr));
    len(q.map(|x| x.max(0.0))) + q[0].max(q[1]).max(q[2]).min(0.0) - rr
}
fn capsule(p: V, a: V, b: V, ra: f64, rb: f64) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let t = ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2])
        / (ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2]))
        .clamp(0.0, 1.0);
    len([ap[0] - ab[0] * t, ap[1] - ab[1] * t, ap[2] - ab[2] * t]) - (ra + (rb - ra) * t)
}

/// Signed distance in the plane to a simple polygon (negative inside; the crossing
/// rule decides the sign, so either winding works).
fn polygon(v: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let n = v.len();
    let sub = |a: [f64; 2], b: [f64; 2]| [a[0] - b[0], a[1] - b[1]];
    let dot2 = |a: [f64; 2], b: [f64; 2]| a[0] * b[0] + a[1] * b[1];
    let mut d = f64::INFINITY;
    let mut sign = 1.0;
    for i in 0..n {
        let j = (i + n - 1) % n;
        let (e, w) = (sub(v[j], v[i]), sub(p, v[i]));
        let t = (dot2(w, e) / dot2(e, e)).clamp(0.0, 1.0);
        let b = [w[0] - e[0] * t, w[1] - e[1] * t];
        d = d.min(dot2(b, b));
        let c = [p[1] >= v[i][1], p[1] < v[j][1], e[0] * w[1] > e[1] * w[0]];
        if c.iter().all(|&x| x) || c.iter().all(|&x| !x) {
            sign = -sign;
        }
    }
    sign * d.sqrt()
}

/// The implicit solid of a kind (negative inside) and its bounding box.
fn implicit(k: Kind) -> (Box<dyn Fn(V) -> f64>, V, V) {
    match k {
        Kind::Can {
            radius: r,
            height: h,
        } => (
            Box::new(move |p| cylinder(p, r, 0.0, h, 0.003)),
            [-r, -r, 0.0],
            [r, r, h],
        ),
        Kind::Box { size } => {
            let half = size.map(|x| x / 2.0);
            (
                Box::new(move |p| round_box(p, [0.0, 0.0, half[2]], half, 0.003)),
                [-half[0], -half[1], 0.0],
                [half[0], half[1], size[2]],
            )
        }
        Kind::Sphere { radius: r } => (
            Box::new(move |p| len([p[0], p[1], p[2] - r]) - r),
            [-r, -r, 0.0],
            [r, r, 2.0 * r],
        ),
        Kind::Apple { radius: r } => (
            Box::new(move |p| {
                let body = len([p[0], p[1], (p[2] - 0.92 * r) / 0.92]) - r;
                // Dimples: carve small spheres at the poles.
                let top = len([p[0], p[1], p[2] - 1.95 * r]) - 0.28 * r;
                let bottom = len([p[0], p[1], p[2] + 0.08 * r]) - 0.22 * r;
                // Smooth subtraction: max(a, −b), blended.
                let carve = |a: f64, b: f64| -smin(-a, b, 0.12 * r);
                carve(carve(body, top), bottom)
            }),
            [-r, -r, 0.0],
            [r, r, 1.84 * r],
        ),
        Kind::Bottle {
            radius: r,
            height: h,
        } => (
            Box::new(move |p| {
                let body = cylinder(p, r, 0.0, 0.62 * h, 0.006);
                let neck = cylinder(p, 0.42 * r, 0.55 * h, 0.97 * h, 0.002);
                let cap = cylinder(p, 0.5 * r, 0.9 * h, h, 0.002);
                smin(smin(body, neck, 0.35 * r), cap, 0.003)
            }),
            [-r, -r, 0.0],
            [r, r, h],
        ),
        Kind::Mug {
            radius: r,
            height: h,
        } => (
            Box::new(move |p| {
                let outer = cylinder(p, r, 0.0, h, 0.003);
                let inner = cylinder(p, r - 0.005, 0.007, h + 0.02, 0.002);
                let cup = outer.max(-inner);
                // Handle: a torus in the x–z plane on the +x side.
                let (cx, cz, big, tube) = (r + 0.012, 0.52 * h, 0.030, 0.0065);
                let q = [p[0] - cx, p[2] - cz];
                let ring = ((q[0] * q[0] + q[1] * q[1]).sqrt() - big).hypot(p[1]) - tube;
                let handle = ring.max(r - 0.002 - (p[0] * p[0] + p[1] * p[1]).sqrt());
                smin(cup, handle, 0.004)
            }),
            [-r, -r, 0.0],
            [r + 0.012 + 0.030 + 0.0065, r, h],
        ),
        Kind::Bowl {
            radius: r,
            height: h,
        } => (
            Box::new(move |p| {
                let c = [0.0, 0.0, r];
                let d = len([p[0] - c[0], p[1] - c[1], p[2] - c[2]]);
                let shell = (d - r + 0.0025).abs() - 0.0025;
                let cut = p[2] - h;
                let foot = cylinder(p, 0.45 * r, 0.0, 0.012, 0.002);
                smin(shell.max(cut), foot.max(-(d - r + 0.005)), 0.003)
            }),
            [-r, -r, 0.0],
            [r, r, h],
        ),
        Kind::Banana {
            length: l,
            radius: rad,
        } => {
            let big = 0.7 * l;
            let ang = l / big;
            let pts: Vec<(V, f64)> = (0..=10)
                .map(|i| {
                    let t = i as f64 / 10.0;
                    let a = -0.5 * ang + ang * t;
                    let taper = 1.0 - 0.55 * (2.0 * t - 1.0).powi(2);
                    (
                        [
                            big * a.sin(),
                            big * (1.0 - a.cos()) - 0.5 * big * (1.0 - (0.5 * ang).cos()),
                            rad,
                        ],
                        rad * taper,
                    )
                })
                .collect();
            let ext = big * (0.5 * ang).sin() + rad;
            (
                Box::new(move |p| {
                    let mut d = f64::INFINITY;
                    for w in pts.windows(2) {
                        let c = capsule(p, w[0].0, w[1].0, w[0].1, w[1].1);
                        d = if d.is_infinite() {
                            c
                        } else {
                            smin(d, c, 0.004)
                        };
                    }
                    d
                }),
                [-ext, -0.3 * big, 0.0],
                [ext, 0.3 * big, 2.0 * rad],
            )
        }
        Kind::Marker {
            length: l,
            radius: r,
        } => {
            let a = [-(0.5 * l - r), 0.0, r];
            let b = [0.5 * l - r, 0.0, r];
            (
                Box::new(move |p| capsule(p, a, b, r, r)),
                [-0.5 * l, -r, 0.0],
                [0.5 * l, r, 2.0 * r],
            )
        }
        Kind::Plate {
            radius: r,
            height: h,
        } => {
            // The profile (radius, height) of a thin skeleton, revolved about z and
            // inflated by `rr` (which rounds every edge): a solid foot, the underside
            // rising from it to the rim, the rim's flat top 1.2 cm wide, the well's
            // floor 3.5 mm up.
            let rr = 0.0015;
            let (rf, top, skin) = (0.5 * r, h - 2.0 * rr, 0.0015);
            let profile = [
                [-0.01, 0.0],
                [rf, 0.0],
                [r - rr, top - skin],
                [r - rr, top],
                [r - 0.012, top],
                [rf + 0.006, 0.0035],
                [-0.01, 0.0035],
            ];
            (
                Box::new(move |p| {
                    let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
                    polygon(&profile, [rho, p[2] - rr]) - rr
                }),
                [-r, -r, 0.0],
                [r, r, h],
            )
        }
        Kind::Ring {
            radius: big,
            tube: t,
        } => (
            Box::new(move |p| ((p[0] * p[0] + p[1] * p[1]).sqrt() - big).hypot(p[2] - t) - t),
            [-big - t, -big - t, 0.0],
            [big + t, big + t, 2.0 * t],
        ),
        Kind::Tool {
            handle_length: l,
            handle_radius: r,
            head,
        } => {
            // Centred on the whole length: the handle from −L/2 to the head's near face.
            let half = [0.5 * head[0], 0.5 * head[1], 0.5 * head[2]];
            let total = l + head[0];
            let x0 = -0.5 * total;
            let hc = [x0 + l + half[0], 0.0, half[2]];
            let a = [x0 + r, 0.0, r];
            let b = [x0 + l + 0.5 * half[0], 0.0, r];
            let rr = 0.002_f64.min(0.4 * half[2]);
            (
                Box::new(move |p| smin(capsule(p, a, b, r, r), round_box(p, hc, half, rr), 0.004)),
                [x0, -half[1].max(r), 0.0],
                [x0 + total, half[1].max(r), head[2].max(2.0 * r)],
            )
        }
    }
}

/// `m` moved so its lowest point is on z = 0 and its bounding box centred over the
/// origin (blended shapes reach a little past their nominal box).
fn on_table(mut m: TriMesh) -> TriMesh {
    if let Some((lo, hi)) = m.bounds() {
        let d = [-0.5 * (lo[0] + hi[0]), -0.5 * (lo[1] + hi[1]), -lo[2]];
        for v in &mut m.vertices {
            for k in 0..3 {
                v[k] += d[k];
            }
        }
    }
    m
}

/// Builds the mesh of one kind (≈ 1.5 mm grid, simplified to ≈ 3000 vertices).
///
/// The solid is polygonised on a grid turned 0.3 rad about an oblique axis: on a grid
/// aligned with a box's faces, surface-nets vertices fall on exact lines and the
/// simplifier can leave zero-area triangles.
pub fn build(k: Kind) -> TriMesh {
    let (f, lo, hi) = implicit(k);
    let r = rotation([1.0, 2.0, 3.0], 0.3);
    let apply = |m: &[[f64; 3]; 3], p: V| {
        [0, 1, 2].map(|i| m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2])
    };
    let rt = [0, 1, 2].map(|i| [r[0][i], r[1][i], r[2][i]]);
    // Bounds of the object's box seen in the grid frame.
    let mut glo = [f64::MAX; 3];
    let mut ghi = [f64::MIN; 3];
    for corner in mesh::vec3::box_corners(lo, hi) {
        let g = apply(&rt, corner);
        for k in 0..3 {
            glo[k] = glo[k].min(g[k]);
            ghi[k] = ghi[k].max(g[k]);
        }
    }
    let dense = mesh::implicit::polygonise(|p| f(apply(&r, p)), glo, ghi, 0.0015);
    let mut m = mesh::implicit::simplify(&dense, 3000, None);
    for v in &mut m.vertices {
        *v = apply(&r, *v);
    }
    m
}

/// Rotation matrix about a unit-normalised `axis` by `angle` radians.
fn rotation(axis: V, angle: f64) -> [[f64; 3]; 3] {
    let l = len(axis);
    let k = axis.map(|x| x / l);
    let (s, c) = angle.sin_cos();
    let kk = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = if i == j { c } else { 0.0 } + s * kk[i][j] + (1.0 - c) * k[i] * k[j];
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::polygon;

    #[test]
    fn the_polygon_distance_is_exact_and_signed_either_way_round() {
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let mut reversed = square;
        reversed.reverse();
        for v in [&square, &reversed] {
            assert!((polygon(v, [0.5, 0.25]) + 0.25).abs() < 1e-12);
            assert!((polygon(v, [2.0, 0.5]) - 1.0).abs() < 1e-12);
            assert!((polygon(v, [2.0, 2.0]) - 2f64.sqrt()).abs() < 1e-12);
            assert!((polygon(v, [0.5, -0.5]) - 0.5).abs() < 1e-12);
        }
        // A concave L: the notch is outside.
        let l = [
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 2.0],
            [0.0, 2.0],
        ];
        assert!((polygon(&l, [1.5, 1.5]) - 0.5).abs() < 1e-12);
        assert!((polygon(&l, [0.5, 1.5]) + 0.5).abs() < 1e-12);
    }
}
