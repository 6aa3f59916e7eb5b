//! Exact and grid SDFs against analytic shapes, winding numbers on real YCB scans, and
//! finite differences.

use std::path::{Path, PathBuf};

use mesh::primitives::{cuboid, cylinder, icosphere, icosphere_sagitta};
use sdf::grid::{Backend, CacheOutcome, GridData, cached};
use sdf::{ExactSdf, GridSdf, winding::winding_number};
use tch::{Device, Kind, Tensor};
use util::SplitMix;

fn box_sdf(p: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> f64 {
    let c = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let h = [0, 1, 2].map(|k| 0.5 * (hi[k] - lo[k]));
    let q = [0, 1, 2].map(|k| (p[k] - c[k]).abs() - h[k]);
    let out = q.map(|x| x.max(0.0));
    (out[0] * out[0] + out[1] * out[1] + out[2] * out[2]).sqrt() + q[0].max(q[1]).max(q[2]).min(0.0)
}

#[test]
fn box_distances_are_exact() {
    let (lo, hi) = ([-0.04, -0.02, 0.0], [0.05, 0.03, 0.12]);
    let s = ExactSdf::new(&cuboid(lo, hi), "box").unwrap();
    let mut rng = SplitMix(1);
    let mut worst: f64 = 0.0;
    for _ in 0..5000 {
        let p = rng.in_box([-0.1, -0.1, -0.1], [0.1, 0.1, 0.2]);
        let q = s.query(p);
        worst = worst.max((q.distance - box_sdf(p, lo, hi)).abs());
        // The closest point lies on the box surface, at |distance| from p.
        let dc = (0..3)
            .map(|k| (q.closest[k] - p[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!((dc - q.distance.abs()).abs() < 1e-6);
        assert!(box_sdf(q.closest, lo, hi).abs() < 1e-6);
    }
    // parry works in f32: ~1e-8 m at these sizes.
    assert!(worst < 1e-6, "max |error| {worst} m");
}

#[test]
fn sphere_and_cylinder_agree_within_their_tessellation_bound() {
    let (c, r) = ([0.01, -0.02, 0.05], 0.04);
    let m = icosphere(c, r, 5);
    let sag = icosphere_sagitta(&m, c, r);
    let s = ExactSdf::new(&m, "sphere").unwrap();
    let mut rng = SplitMix(2);
    for _ in 0..3000 {
        let p = rng.in_box([-0.08, -0.1, -0.05], [0.1, 0.08, 0.15]);
        let exact =
            ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt() - r;
        let d = s.distance(p);
        // The polyhedron lies between the sphere and the sphere shrunk by the sagitta.
        assert!(
            d >= exact - 1e-6 && d <= exact + sag + 1e-6,
            "{p:?}: {d} vs {exact} (sagitta {sag})"
        );
    }
    assert!(sag < 2e-5, "sagitta {sag}");

    let (r, h, n) = (0.03, 0.1, 256);
    let s = ExactSdf::new(&cylinder(r, h, n), "cylinder").unwrap();
    let bound = r * (1.0 - (std::f64::consts::PI / n as f64).cos());
    for _ in 0..3000 {
        let p = rng.in_box([-0.06, -0.06, -0.04], [0.06, 0.06, 0.14]);
        let rad = (p[0] * p[0] + p[1] * p[1]).sqrt() - r;
        let ax = (p[2] - h / 2.0).abs() - h / 2.0;
        let exact = (rad.max(0.0).powi(2) + ax.max(0.0).powi(2)).sqrt() + rad.max(ax).min(0.0);
        let d = s.distance(p);
        assert!(
            d >= exact - 1e-6 && d <= exact + bound + 1e-6,
            "{p:?}: {d} vs {exact}"
        );
    }
}

#[test]
fn open_or_inverted_meshes_are_refused() {
    let mut open = cuboid([0.0; 3], [0.1; 3]);
    open.faces.pop();
    let e = ExactSdf::new(&open, "open.obj").err().unwrap().to_string();
    assert!(e.contains("open.obj") && e.contains("boundary"), "{e}");
    let mut inv = cuboid([0.0; 3], [0.1; 3]);
    inv.flip_orientation();
    let e = ExactSdf::new(&inv, "inv.obj").err().unwrap().to_string();
    assert!(e.contains("inside out"), "{e}");
}

fn ycb_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/ycb");
    if d.is_dir() {
        Some(d)
    } else {
        eprintln!("skipped: {} not found", d.display());
        None
    }
}

#[test]
fn ycb_signs_agree_with_winding_numbers() {
    let Some(dir) = ycb_dir() else { return };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("lowpoly"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "obj"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 16);
    let (mut agree, mut total) = (0usize, 0usize);
    for f in &files {
        let m = mesh::read(f).unwrap();
        let s = ExactSdf::new(&m, &f.display().to_string()).unwrap();
        let (lo, hi) = s.bounds();
        let mut rng = SplitMix(7);
        let pts: Vec<[f64; 3]> = (0..400).map(|_| rng.in_box(lo, hi)).collect();
        let d = s.distance_many(&pts);
        for (p, di) in pts.iter().zip(&d) {
            let inside = winding_number(&m, *p) > 0.5;
            agree += usize::from(inside == (*di < 0.0));
            total += 1;
        }
    }
    let rate = agree as f64 / total as f64;
    println!(
        "YCB lowpoly: SDF sign = winding-number sign on {agree}/{total} points ({:.3} %)",
        100.0 * rate
    );
    assert!(rate >= 0.999, "{rate}");
}

#[test]
fn ycb_volumes_and_self_intersections_match_the_manifest() {
    let Some(dir) = ycb_dir() else { return };
    let text = std::fs::read_to_string(dir.join("manifest.tsv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split('\t').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (fcol, vcol, scol) = (
        col("lowpoly_file"),
        col("volume_cm3"),
        col("lowpoly_self_intersecting_faces"),
    );
    let ratio_col = col("lowpoly_volume_ratio");
    for line in lines.filter(|l| !l.trim().is_empty()) {
        let c: Vec<&str> = line.split('\t').collect();
        let m = mesh::read(&dir.join(c[fcol])).unwrap();
        let r = mesh::validate::check(&m, &Default::default());
        let expect = c[vcol].parse::<f64>().unwrap() * c[ratio_col].parse::<f64>().unwrap();
        assert!(
            (r.volume * 1e6 / expect - 1.0).abs() < 2e-3,
            "{}: {} vs {expect} cm³",
            c[fcol],
            r.volume * 1e6
        );
        let theirs = c[scol].parse::<usize>().unwrap();
        let ours = r.defects.iter().find_map(|d| match d {
            mesh::validate::Defect::SelfIntersections { pairs } => Some(*pairs),
            _ => None,
        });
        assert_eq!(
            theirs > 0,
            ours.is_some(),
            "{}: manifest {theirs} faces, ours {ours:?} pairs",
            c[fcol]
        );
        assert!(r.is_valid(), "{}: {}", c[fcol], r.error_summary());
    }
}

#[test]
fn grid_lookup_matches_cpu_interpolation_and_errors_shrink_with_resolution() {
    let o = &sdf::objects::default_set(0)[6]; // the mug
    let exact = ExactSdf::new(&o.mesh, &o.name).unwrap();
    let mut last = f64::MAX;
    for h in [0.004, 0.002, 0.001] {
        let g = GridData::sample(&exact, h, 0.02, None).unwrap();
        let (max, mean) = g.error_against(&exact, 0.01, 2000, 3);
        println!(
            "mug grid SDF, cell {:.1} mm: max error {:.3} mm, mean {:.4} mm",
            h * 1e3,
            max * 1e3,
            mean * 1e3
        );
        assert!(mean < last, "mean error must fall with the cell size");
        assert!(max < 0.6 * h + 2e-4, "max error {max} at cell {h}");
        last = mean;
        if h == 0.002 {
            let t = GridSdf::new(&[&g], Device::Cpu, Kind::Double).unwrap();
            let mut rng = SplitMix(5);
            let (lo, hi) = exact.bounds();
            let pts: Vec<[f64; 3]> = (0..500)
                .map(|_| rng.in_box(lo.map(|x| x - 0.05), hi.map(|x| x + 0.05)))
                .collect();
            let flat: Vec<f64> = pts.iter().flatten().copied().collect();
            let v: Vec<f64> = Vec::try_from(
                t.lookup(&Tensor::from_slice(&flat).reshape([1, -1, 3]))
                    .unwrap()
                    .flatten(0, -1),
            )
            .unwrap();
            for (p, vi) in pts.iter().zip(v) {
                assert!((vi - g.value_at(*p)).abs() < 1e-9, "{p:?}");
            }
        }
    }
}

#[test]
fn grid_gradient_matches_finite_differences_inside_and_outside_the_box() {
    let o = &sdf::objects::default_set(0)[0]; // the can
    let exact = ExactSdf::new(&o.mesh, &o.name).unwrap();
    let g = GridData::sample(&exact, 0.003, 0.015, None).unwrap();
    let t = GridSdf::new(&[&g], Device::Cpu, Kind::Double).unwrap();
    let mut rng = SplitMix(9);
    let (lo, hi) = exact.bounds();
    // Points away from cell faces (where trilinear interpolation has kinks).
    let mut pts = Vec::new();
    while pts.len() < 40 {
        let p = rng.in_box(lo.map(|x| x - 0.04), hi.map(|x| x + 0.04));
        let f = [0, 1, 2].map(|k| ((p[k] - g.lo[k]) / g.h).fract());
        if f.iter().all(|x| (0.05..0.95).contains(x)) {
            pts.push(p);
        }
    }
    let flat: Vec<f64> = pts.iter().flatten().copied().collect();
    let x = Tensor::from_slice(&flat)
        .reshape([1, -1, 3])
        .set_requires_grad(true);
    t.lookup(&x).unwrap().sum(Kind::Double).backward();
    let grad: Vec<f64> = Vec::try_from(x.grad().flatten(0, -1)).unwrap();
    let eps = 1e-6;
    for (i, p) in pts.iter().enumerate() {
        for k in 0..3 {
            let (mut a, mut b) = (*p, *p);
            a[k] += eps;
            b[k] -= eps;
            let fd = (g.value_at(a) - g.value_at(b)) / (2.0 * eps);
            assert!(
                (fd - grad[3 * i + k]).abs() < 1e-5,
                "{p:?} axis {k}: fd {fd}, autograd {}",
                grad[3 * i + k]
            );
        }
    }
    // Far outside the grid the value grows like the distance and the gradient points out.
    let far = Tensor::from_slice(&[0.5f64, 0.0, 0.05]).reshape([1, 1, 3]);
    let v = f64::try_from(t.lookup(&far).unwrap().flatten(0, -1).get(0)).unwrap();
    let d = exact.distance([0.5, 0.0, 0.05]);
    assert!(v >= d - 1e-3 && v < d + 0.02, "{v} vs exact {d}");
}

#[test]
fn batched_grids_of_different_sizes_answer_their_own_points_on_both_backends() {
    let set = sdf::objects::default_set(0);
    let grids: Vec<GridData> = set[..3]
        .iter()
        .map(|o| {
            let e = ExactSdf::new(&o.mesh, &o.name).unwrap();
            GridData::sample(&e, 0.004, 0.01, None).unwrap()
        })
        .collect();
    assert!(
        grids[0].dims != grids[1].dims,
        "the test wants lattices of different sizes"
    );
    // Rows 0..3 are the objects, row 3 repeats object 0 (stored once).
    let rows: Vec<&GridData> = vec![&grids[0], &grids[1], &grids[2], &grids[0]];
    let native = GridSdf::new(&rows, Device::Cpu, Kind::Double).unwrap();
    assert_eq!(native.backend(), Backend::Native);
    let torch = GridSdf::with_backend(&rows, Device::Cpu, Kind::Double, Backend::Tensor).unwrap();
    let mut rng = SplitMix(11);
    let n = 300;
    let mut pts = Vec::new();
    for g in [&grids[0], &grids[1], &grids[2], &grids[0]] {
        let (lo, hi) = (g.lo, g.hi());
        for _ in 0..n {
            // Inside the box and up to 3 cm outside it.
            pts.push(rng.in_box(lo.map(|x| x - 0.03), hi.map(|x| x + 0.03)));
        }
    }
    let flat: Vec<f64> = pts.iter().flatten().copied().collect();
    let x = || {
        Tensor::from_slice(&flat)
            .reshape([4, n as i64, 3])
            .set_requires_grad(true)
    };
    let run = |t: &GridSdf| {
        let x = x();
        let v = t.lookup(&x).unwrap();
        v.sum(Kind::Double).backward();
        let v: Vec<f64> = Vec::try_from(v.flatten(0, -1)).unwrap();
        let g: Vec<f64> = Vec::try_from(x.grad().flatten(0, -1)).unwrap();
        (v, g)
    };
    let (vn, gn) = run(&native);
    let (vt, gt) = run(&torch);
    for (k, p) in pts.iter().enumerate() {
        let own = &grids[[0, 1, 2, 0][k / n]];
        assert!(
            (vn[k] - own.value_at(*p)).abs() < 1e-12,
            "row {} {p:?}",
            k / n
        );
        assert!(
            (vn[k] - vt[k]).abs() < 1e-9,
            "{p:?}: native {} vs libtorch {}",
            vn[k],
            vt[k]
        );
        for a in 0..3 {
            let (x, y) = (gn[3 * k + a], gt[3 * k + a]);
            // Cell faces may pick different one-sided derivatives: allow those rare points.
            let f = (p[a] - own.lo[a]) / own.h;
            if (f - f.round()).abs() > 1e-6 {
                assert!(
                    (x - y).abs() < 1e-7,
                    "{p:?} axis {a}: native {x} vs libtorch {y}"
                );
            }
        }
    }
    // Enough points for the multi-threaded path (rows of 40 001: chunks that end
    // mid-row), each answered exactly as its own grid answers it alone.
    let big = 40_001;
    let pts: Vec<[f64; 3]> = [&grids[0], &grids[1], &grids[2], &grids[0]]
        .iter()
        .flat_map(|g| {
            let (lo, hi) = (g.lo, g.hi());
            (0..big)
                .map(|_| rng.in_box(lo.map(|x| x - 0.03), hi.map(|x| x + 0.03)))
                .collect::<Vec<_>>()
        })
        .collect();
    let flat: Vec<f64> = pts.iter().flatten().copied().collect();
    let x = Tensor::from_slice(&flat)
        .reshape([4, big as i64, 3])
        .set_requires_grad(true);
    let v = native.lookup(&x).unwrap();
    v.sum(Kind::Double).backward();
    let v: Vec<f64> = Vec::try_from(v.flatten(0, -1)).unwrap();
    let g: Vec<f64> = Vec::try_from(x.grad().flatten(0, -1)).unwrap();
    for (k, p) in pts.iter().enumerate() {
        let (want, grad) = grids[[0, 1, 2, 0][k / big]].value_and_gradient(*p);
        assert_eq!(v[k], want, "point {k} {p:?}");
        assert_eq!(g[3 * k..3 * k + 3], grad, "point {k} {p:?}");
    }
    // The same on flat points (what the hand's CPU pass composes): bit for bit, in f64
    // and, for an f32 field, as the f32 lookup answers; none on the tensor path.
    let (fv, fg) = native.evaluate_f64(&flat, big).unwrap().unwrap();
    assert!(fv == v && fg == g);
    assert!(native.evaluate_f64(&flat, big + 1).is_err());
    assert!(torch.evaluate_f64(&flat, big).unwrap().is_none());
    let single = GridSdf::new(&rows, Device::Cpu, Kind::Float).unwrap();
    let flat32: Vec<f32> = flat.iter().map(|&x| x as f32).collect();
    let (sv, sg) = single.evaluate_f32(&flat32, big).unwrap().unwrap();
    let x32 = Tensor::from_slice(&flat32)
        .reshape([4, big as i64, 3])
        .set_requires_grad(true);
    let v32 = single.lookup(&x32).unwrap();
    v32.sum(Kind::Float).backward();
    assert_eq!(sv, Vec::<f32>::try_from(v32.flatten(0, -1)).unwrap());
    assert_eq!(sg, Vec::<f32>::try_from(x32.grad().flatten(0, -1)).unwrap());
    assert!(
        native
            .lookup(&Tensor::zeros([2, 1, 3], (Kind::Double, Device::Cpu)))
            .is_err()
    );
    // A NaN point gives NaN, never a clamped, plausible number.
    let bad = Tensor::from_slice(&[f64::NAN, 0.0, 0.0]).reshape([1, 1, 3]);
    let one = GridSdf::new(&[&grids[0]], Device::Cpu, Kind::Double).unwrap();
    assert!(
        f64::try_from(one.lookup(&bad).unwrap().flatten(0, -1).get(0))
            .unwrap()
            .is_nan()
    );
    assert!(GridSdf::new(&[], Device::Cpu, Kind::Double).is_err());
}

#[test]
fn cache_hits_rebuilds_when_corrupt_and_never_mixes_meshes() {
    let dir = tempfile::tempdir().unwrap();
    let set = sdf::objects::default_set(0);
    let (a, b) = (&set[3].mesh, &set[4].mesh);
    let (g1, o1) = cached(a, "ball", 0.004, 0.01, None, dir.path()).unwrap();
    assert!(matches!(o1, CacheOutcome::Built(_)));
    let (g2, o2) = cached(a, "ball", 0.004, 0.01, None, dir.path()).unwrap();
    assert!(matches!(o2, CacheOutcome::Hit(_)));
    assert_eq!(g1, g2);
    let (g3, _) = cached(b, "apple", 0.004, 0.01, None, dir.path()).unwrap();
    assert_ne!(g1.values, g3.values);
    // Corrupt the ball's entry: it is rebuilt, not trusted.
    let CacheOutcome::Hit(path) = o2 else {
        unreachable!()
    };
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 3]).unwrap();
    let (g4, o4) = cached(a, "ball", 0.004, 0.01, None, dir.path()).unwrap();
    assert!(matches!(o4, CacheOutcome::Rebuilt { .. }), "{o4:?}");
    assert_eq!(g4, g1);
}

#[test]
fn surface_points_lie_on_both_faces_of_a_thin_bowl_wall_and_only_in_the_region() {
    // A bowl: a spherical shell 5 mm thick about (0, 0, r), cut at its height — at 2 mm
    // cells the thinnest wall a penetration test has to see from both sides.
    let object = sdf::objects::family_set(0, 1)
        .into_iter()
        .find(|o| o.family == "bowl")
        .unwrap();
    let sdf::objects::Kind::Bowl {
        radius: r,
        height: h,
    } = object.kind
    else {
        panic!("{:?}", object.kind)
    };
    let bowl = object.mesh;
    let exact = ExactSdf::new(&bowl, "bowl").unwrap();
    let grid = GridData::sample(&exact, 0.002, 0.02, None).unwrap();
    let all = ([-1.0; 3], [1.0; 3]);
    let pts = grid.surface_points(all, 0.003);
    assert!(pts.len() > 1000, "{} points", pts.len());
    let (mut outer, mut inner, mut off) = (0usize, 0usize, 0usize);
    for p in &pts {
        // On the surface up to trilinear interpolation's error, larger at sharp edges
        // (the foot's).
        let d = exact.distance(*p);
        assert!(d.abs() < 1e-3, "{p:?} is {d} m off the surface");
        off += usize::from(d.abs() > 3e-4);
        // The side wall away from the rim and the foot: which face?
        let c = len3([p[0], p[1], p[2] - r]);
        if p[2] > 0.02 && p[2] < h - 0.006 {
            outer += usize::from((c - r).abs() < 1e-3);
            inner += usize::from((c - (r - 0.005)).abs() < 1e-3);
        }
    }
    assert!(
        off * 100 < 3 * pts.len(),
        "{off} of {} more than 0.3 mm off",
        pts.len()
    );
    // Both faces, in proportion to their areas ((r − 5 mm)² / r² = 0.86).
    let ratio = inner as f64 / outer as f64;
    assert!(
        outer > 200 && (0.65..1.05).contains(&ratio),
        "{outer} outer, {inner} inner"
    );
    // About one point per 3 mm cube: the whole surface's area over 9 mm², within a factor.
    let area: f64 = bowl
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| bowl.vertices[i as usize]);
            let u = [0, 1, 2].map(|k| b[k] - a[k]);
            let v = [0, 1, 2].map(|k| c[k] - a[k]);
            0.5 * len3([
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ])
        })
        .sum();
    let per_area = pts.len() as f64 / (area / 9e-6);
    assert!(
        (0.7..2.5).contains(&per_area),
        "{} points for {area} m²",
        pts.len()
    );
    // A region: only points inside it; one that misses the object: none; bad input: none.
    let region = ([0.0, -0.02, 0.0], [0.1, 0.02, 0.06]);
    let part = grid.surface_points(region, 0.003);
    assert!(!part.is_empty() && part.len() < pts.len() / 4);
    assert!(
        part.iter()
            .all(|p| (0..3).all(|k| p[k] >= region.0[k] && p[k] <= region.1[k]))
    );
    assert!(grid.surface_points(([0.5; 3], [0.6; 3]), 0.003).is_empty());
    assert!(grid.surface_points(all, f64::NAN).is_empty());
    // Deterministic.
    assert_eq!(pts, grid.surface_points(all, 0.003));
}

fn len3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
