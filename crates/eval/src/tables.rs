//! The paper's tables from stored records: our numbers as mean ± 95 % confidence
//! half-width with the sample count, the paper's own numbers beside them (labelled), and
//! the methods we do not have marked rather than dropped.

use crate::records::Record;

/// One aggregated cell: mean, 95 % half-width (normal approximation), count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    pub mean: f64,
    pub half_width: f64,
    pub n: usize,
}

impl Cell {
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        if n == 0 {
            return Self {
                mean: f64::NAN,
                half_width: f64::NAN,
                n,
            };
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let var = if n > 1 {
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64
        } else {
            0.0
        };
        Self {
            mean,
            half_width: 1.96 * (var / n as f64).sqrt(),
            n,
        }
    }

    fn show(&self, digits: usize) -> String {
        if self.n == 0 {
            return "–".into();
        }
        format!("{:.*} ± {:.*}", digits, self.mean, digits, self.half_width)
    }
}

/// The columns of one method's row.
#[derive(Debug, Clone)]
pub struct Row {
    pub method: String,
    pub gsr: Cell,
    pub tpv: Cell,
    pub se: Cell,
    pub seconds: Cell,
    pub sd: Cell,
    pub gpv: Cell,
    /// GraspTTA's surface-voxel GPV, over the records that carry it.
    pub gpv_surface: Cell,
    pub cr: Cell,
    pub n: usize,
}

/// Aggregates the records of `method`.
pub fn row(records: &[Record], method: &str) -> Row {
    let mine: Vec<&Record> = records.iter().filter(|r| r.method == method).collect();
    let col = |f: fn(&Record) -> f64| Cell::of(&mine.iter().map(|r| f(r)).collect::<Vec<_>>());
    Row {
        method: method.to_owned(),
        gsr: col(|r| 100.0 * f64::from(u8::from(r.success))),
        tpv: col(|r| r.tpv_cm3),
        se: col(|r| r.se_cm_s3),
        seconds: col(|r| r.seconds),
        sd: col(|r| r.sd_cm),
        gpv: col(|r| r.gpv_cm3),
        gpv_surface: Cell::of(
            &mine
                .iter()
                .filter_map(|r| r.gpv_surface_cm3)
                .collect::<Vec<_>>(),
        ),
        cr: col(|r| 100.0 * f64::from(u8::from(r.in_contact))),
        n: mine.len(),
    }
}

/// A method against a reference method on the same (sample, seed) pairs: the same
/// object, start and noisy input target, so per-pair differences cancel what the two
/// share (a problem's difficulty) and test more sharply than two rows' intervals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paired {
    pub pairs: usize,
    /// Pairs the method lifts and the reference does not, and the reverse.
    pub only_method: usize,
    pub only_reference: usize,
    /// Exact two-sided McNemar p-value of the GSR difference ([`mcnemar_exact`]).
    pub p_gsr: f64,
    /// Per-pair differences (method − reference), cm³.
    pub d_tpv: Cell,
    pub d_gpv: Cell,
}

/// Pairs `method`'s records with `reference`'s by (sample, seed).
pub fn paired(records: &[Record], method: &str, reference: &str) -> Paired {
    use std::collections::HashMap;
    let of = |m: &str| -> HashMap<(usize, u64), &Record> {
        records
            .iter()
            .filter(|r| r.method == m)
            .map(|r| ((r.sample, r.seed), r))
            .collect()
    };
    let (mine, base) = (of(method), of(reference));
    let mut keys: Vec<&(usize, u64)> = mine.keys().filter(|k| base.contains_key(k)).collect();
    keys.sort();
    let pairs: Vec<(&Record, &Record)> = keys.iter().map(|k| (mine[k], base[k])).collect();
    let only_method = pairs
        .iter()
        .filter(|(a, b)| a.success && !b.success)
        .count();
    let only_reference = pairs
        .iter()
        .filter(|(a, b)| !a.success && b.success)
        .count();
    let diff = |f: fn(&Record) -> f64| {
        Cell::of(&pairs.iter().map(|(a, b)| f(a) - f(b)).collect::<Vec<_>>())
    };
    Paired {
        pairs: pairs.len(),
        only_method,
        only_reference,
        p_gsr: mcnemar_exact(only_method, only_reference),
        d_tpv: diff(|r| r.tpv_cm3),
        d_gpv: diff(|r| r.gpv_cm3),
    }
}

/// Exact two-sided McNemar test: with `b` and `c` discordant pairs, the probability
/// under "either is as likely" (Binomial(b + c, ½)) of a split at least as uneven,
/// 2·P(X ≤ min(b, c)) capped at 1. Summed in log space, so thousands of pairs do not
/// underflow.
pub fn mcnemar_exact(b: usize, c: usize) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let k = b.min(c);
    // ln C(n, i) − n ln 2, term by term.
    let mut log_term = -(n as f64) * std::f64::consts::LN_2;
    let mut logs = Vec::with_capacity(k + 1);
    for i in 0..=k {
        logs.push(log_term);
        log_term += ((n - i) as f64).ln() - ((i + 1) as f64).ln();
    }
    let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let sum: f64 = logs.iter().map(|l| (l - top).exp()).sum();
    (2.0 * top.exp() * sum).min(1.0)
}

/// The paper's Table I rows (GRAB, ContactPose): method, GSR, TPV, SE, Times.
const PAPER_TABLE1: [(&str, &str, f64, f64, f64, f64); 10] = [
    ("GRAB", "CEM", 49.16, 3.10, 4.27, 117.38),
    ("GRAB", "GOAL", 29.16, 7.97, 2.22, 29.27),
    ("GRAB", "TOCH", 52.33, 1.77, 2.31, 39.76),
    ("GRAB", "CHOMP", 54.41, 2.38, 2.85, 3.71),
    ("GRAB", "TPGP (ours in the paper)", 66.95, 1.45, 1.79, 4.28),
    ("ContactPose", "CEM", 47.33, 3.11, 4.01, 120.06),
    ("ContactPose", "GOAL", 28.19, 8.66, 2.01, 31.41),
    ("ContactPose", "TOCH", 51.67, 2.86, 2.93, 42.75),
    ("ContactPose", "CHOMP", 56.60, 2.17, 3.13, 4.01),
    (
        "ContactPose",
        "TPGP (ours in the paper)",
        71.25,
        1.63,
        1.80,
        4.32,
    ),
];

/// The paper's Table II (ContactPose): method, SD, GPV, CR.
const PAPER_TABLE2: [(&str, f64, f64, f64); 5] = [
    ("RefineNet", 1.34, 6.29, 99.86),
    ("ContactOpt", 2.03, 3.67, 100.0),
    ("GraspTTA", 1.52, 3.71, 100.0),
    ("TOCH", 1.97, 3.46, 99.97),
    ("TPGP (ours in the paper)", 1.49, 1.39, 100.0),
];

/// The paper's Table III (ContactPose): JTO, HPoser, GSR, TPV, SE.
const PAPER_TABLE3: [(&str, &str, &str, f64, f64, f64); 7] = [
    ("TPGP", "×", "×", 58.32, 2.47, 1.26),
    ("TPGP", "×", "✓", 67.21, 2.07, 1.81),
    ("TPGP", "✓", "×", 66.04, 1.66, 1.22),
    ("TPGP", "✓", "✓", 71.25, 1.63, 1.80),
    ("CHOMP", "×", "-", 52.77, 2.63, 3.13),
    ("CHOMP", "✓", "-", 57.69, 1.68, 2.87),
    ("Baseline", "-", "-", 44.33, 4.78, 1.41),
];

/// The paper's Table IV (ContactPose): dz, GSR, TPV, SE, Time.
const PAPER_TABLE4: [(&str, f64, f64, f64, f64); 5] = [
    ("w/o Z", 66.04, 1.66, 1.22, 3.81),
    ("3", 59.62, 1.99, 1.98, 4.11),
    ("5", 71.25, 1.63, 1.80, 4.32),
    ("8", 69.87, 1.46, 1.75, 5.07),
    ("20", 69.25, 1.37, 1.74, 7.14),
];

/// Methods of the paper's tables this build does not have.
const MISSING_TABLE1: [&str; 2] = ["GOAL", "TOCH"];
const MISSING_TABLE2: [&str; 4] = ["RefineNet", "ContactOpt", "GraspTTA", "TOCH"];

/// The tables as text: Markdown and CSV.
pub struct Tables {
    pub markdown: String,
    pub csv: String,
}

/// Table I (trajectories) and Table II (the last pose) for `methods`, with a line on
/// what produced the numbers (`provenance`).
pub fn tables(records: &[Record], methods: &[&str], provenance: &str) -> Tables {
    let rows: Vec<Row> = methods.iter().map(|m| row(records, m)).collect();
    let mut md = String::new();
    let mut csv = String::from(
        "table,method,n,gsr,gsr_ci,tpv_cm3,tpv_ci,se_cm_s3,se_ci,seconds,seconds_ci,sd_cm,sd_ci,gpv_cm3,gpv_ci,cr,cr_ci,gpv_surface_cm3,gpv_surface_ci\n",
    );
    md.push_str(&format!(
        "Ours: {provenance}. Mean ± 95 % CI; n samples per row.\n\n"
    ));
    md.push_str("**Table I — trajectories**\n\n| Method | n | GSR (%) ↑ | TPV (cm³) ↓ | SE (cm/s³) ↓ | Time (s) ↓ |\n| --- | --- | --- | --- | --- | --- |\n");
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.method,
            r.n,
            r.gsr.show(1),
            r.tpv.show(2),
            r.se.show(2),
            r.seconds.show(3)
        ));
    }
    for m in MISSING_TABLE1 {
        md.push_str(&format!("| {m} | – | not implemented yet | | | |\n"));
    }
    md.push_str("\nThe paper's Table I (its numbers, real MANO, RaiSim, RTX 3090 — not ours):\n\n| Dataset | Method | GSR (%) ↑ | TPV (cm³) ↓ | SE (cm/s³) ↓ | Time (s) ↓ |\n| --- | --- | --- | --- | --- | --- |\n");
    for (d, m, g, t, s, tm) in PAPER_TABLE1 {
        md.push_str(&format!(
            "| {d} | {m} | {g:.2} | {t:.2} | {s:.2} | {tm:.2} |\n"
        ));
    }
    md.push_str("\n**Table II — the grasp (last pose)**\n\n| Method | n | SD (cm) ↓ | GPV (cm³) ↓ | CR (%) ↑ | GPV, GraspTTA's surface voxels (cm³) ↓ |\n| --- | --- | --- | --- | --- | --- |\n");
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.method,
            r.n,
            r.sd.show(2),
            r.gpv.show(2),
            r.cr.show(1),
            r.gpv_surface.show(2)
        ));
    }
    for m in MISSING_TABLE2 {
        md.push_str(&format!("| {m} | – | not implemented yet | | | |\n"));
    }
    md.push_str("\nThe paper's Table II (ContactPose, its numbers — not ours):\n\n| Method | SD (cm) ↓ | GPV (cm³) ↓ | CR (%) ↑ |\n| --- | --- | --- | --- |\n");
    for (m, sd, g, c) in PAPER_TABLE2 {
        md.push_str(&format!("| {m} | {sd:.2} | {g:.2} | {c:.2} |\n"));
    }
    if methods.contains(&"linear") && methods.len() > 1 {
        md.push_str("\n**Paired with linear interpolation** (the same sample and noise draw; \
            Δ = method − linear, mean ± 95 % CI; p: exact two-sided McNemar test of the GSR \
            difference)\n\n| Method | pairs | lifts, only it / only linear | p | ΔTPV (cm³) | ΔGPV (cm³) |\n| --- | --- | --- | --- | --- | --- |\n");
        for m in methods.iter().filter(|m| **m != "linear") {
            let d = paired(records, m, "linear");
            if d.pairs == 0 {
                continue;
            }
            md.push_str(&format!(
                "| {m} | {} | {} / {} | {} | {} | {} |\n",
                d.pairs,
                d.only_method,
                d.only_reference,
                if d.p_gsr < 1e-3 {
                    "< 0.001".to_owned()
                } else {
                    format!("{:.3}", d.p_gsr)
                },
                d.d_tpv.show(2),
                d.d_gpv.show(2)
            ));
        }
    }
    let three: Vec<(&str, &str, &str, &str)> = vec![
        ("tpgp-nojto-nohposer", "TPGP", "×", "×"),
        ("tpgp-nojto", "TPGP", "×", "✓"),
        ("tpgp-nohposer", "TPGP", "✓", "×"),
        ("tpgp", "TPGP", "✓", "✓"),
        ("chomp", "CHOMP", "×", "-"),
        ("chomp-jto", "CHOMP", "✓", "-"),
        ("linear", "Baseline", "-", "-"),
    ];
    if three.iter().filter(|t| methods.contains(&t.0)).count() > 1 {
        md.push_str("\n**Table III — ablation**\n\n| Method | JTO | HPoser | n | GSR (%) ↑ | TPV (cm³) ↓ | SE (cm/s³) ↓ |\n| --- | --- | --- | --- | --- | --- | --- |\n");
        for (key, name, j, h) in &three {
            if !methods.contains(key) {
                continue;
            }
            let r = row(records, key);
            md.push_str(&format!(
                "| {name} | {j} | {h} | {} | {} | {} | {} |\n",
                r.n,
                r.gsr.show(1),
                r.tpv.show(2),
                r.se.show(2)
            ));
        }
        md.push_str("\nThe paper's Table III (ContactPose, its numbers — not ours):\n\n| Method | JTO | HPoser | GSR (%) ↑ | TPV (cm³) ↓ | SE (cm/s³) ↓ |\n| --- | --- | --- | --- | --- | --- |\n");
        for (m, j, h, g, t, s) in PAPER_TABLE3 {
            md.push_str(&format!("| {m} | {j} | {h} | {g:.2} | {t:.2} | {s:.2} |\n"));
        }
    }
    let mut dz: Vec<(u32, &str)> = methods
        .iter()
        .filter_map(|m| {
            m.strip_prefix("tpgp-dz")
                .and_then(|n| n.parse().ok())
                .map(|n| (n, *m))
        })
        .collect();
    dz.sort();
    if !dz.is_empty() {
        md.push_str("\n**Table IV — latent size of HPoser (TPGP with JTO)**\n\n| dz | n | GSR (%) ↑ | TPV (cm³) ↓ | SE (cm/s³) ↓ | Time (s) ↓ |\n| --- | --- | --- | --- | --- | --- |\n");
        let mut show = |label: String, key: &str| {
            let r = row(records, key);
            md.push_str(&format!(
                "| {label} | {} | {} | {} | {} | {} |\n",
                r.n,
                r.gsr.show(1),
                r.tpv.show(2),
                r.se.show(2),
                r.seconds.show(3)
            ));
        };
        if methods.contains(&"tpgp-nohposer") {
            show("w/o Z".into(), "tpgp-nohposer");
        }
        for (n, key) in &dz {
            show(n.to_string(), key);
        }
        md.push_str("\nThe paper's Table IV (ContactPose, its numbers — not ours):\n\n| dz | GSR (%) ↑ | TPV (cm³) ↓ | SE (cm/s³) ↓ | Time (s) ↓ |\n| --- | --- | --- | --- | --- |\n");
        for (d, g, t, se, tm) in PAPER_TABLE4 {
            md.push_str(&format!("| {d} | {g:.2} | {t:.2} | {se:.2} | {tm:.2} |\n"));
        }
    }
    for r in &rows {
        let c = |x: &Cell| format!("{},{}", x.mean, x.half_width);
        csv.push_str(&format!(
            "I+II,{},{},{},{},{},{},{},{},{},{}\n",
            r.method,
            r.n,
            c(&r.gsr),
            c(&r.tpv),
            c(&r.se),
            c(&r.seconds),
            c(&r.sd),
            c(&r.gpv),
            c(&r.cr),
            c(&r.gpv_surface)
        ));
    }
    Tables { markdown: md, csv }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(method: &str, success: bool) -> Record {
        Record {
            method: method.into(),
            sample: 0,
            seed: 0,
            object: "ball".into(),
            success,
            outcome: "Success".into(),
            tpv_cm3: 0.5,
            gpv_cm3: 0.2,
            tpv_surface_cm3: Some(0.75),
            gpv_surface_cm3: Some(0.25),
            se_cm_s3: 3.0,
            in_contact: true,
            max_depth_mm: 1.0,
            sd_cm: 0.5,
            seconds: 0.25,
            batch: 1,
            status: "-".into(),
        }
    }

    #[test]
    fn table_four_appears_with_the_latent_sizes_and_the_papers_rows() {
        let r = vec![
            rec("tpgp-nohposer", true),
            rec("tpgp-dz3", false),
            rec("tpgp-dz3", true),
            rec("tpgp-dz20", true),
        ];
        let t = tables(&r, &["tpgp-nohposer", "tpgp-dz20", "tpgp-dz3"], "test");
        let iv = &t.markdown[t.markdown.find("Table IV").expect("Table IV")..];
        // Ours: w/o Z first, then by latent size (3 before 20); GSR of dz 3 is 50 %.
        let (wo, three, twenty) = (
            iv.find("| w/o Z | 1 |").unwrap(),
            iv.find("| 3 | 2 | 50.0 ± ").unwrap(),
            iv.find("| 20 | 1 |").unwrap(),
        );
        assert!(wo < three && three < twenty);
        assert!(iv.contains("| 8 | 69.87 |"), "the paper's rows");
        let none = tables(&r[..1], &["tpgp-nohposer"], "test");
        assert!(!none.markdown.contains("Table IV"));
    }

    #[test]
    fn table_two_carries_the_surface_voxel_gpv_and_old_records_leave_it_empty() {
        let mut old = rec("linear", true);
        old.gpv_surface_cm3 = None;
        let r = vec![rec("tpgp", true), rec("tpgp", false), old];
        let out = tables(&r, &["tpgp", "linear"], "test");
        assert!(out.markdown.contains("GraspTTA's surface voxels"));
        assert!(
            out.markdown
                .contains("| tpgp | 2 | 0.50 ± 0.00 | 0.20 ± 0.00 | 100.0 ± 0.0 | 0.25 ± 0.00 |")
        );
        assert!(
            out.markdown
                .contains("| linear | 1 | 0.50 ± 0.00 | 0.20 ± 0.00 | 100.0 ± 0.0 | – |")
        );
        let header: Vec<&str> = out.csv.lines().next().unwrap_or("").split(',').collect();
        let row: Vec<&str> = out.csv.lines().nth(1).unwrap_or("").split(',').collect();
        assert_eq!(header.len(), row.len());
        assert_eq!(header.last(), Some(&"gpv_surface_ci"));
    }

    #[test]
    fn mcnemar_matches_exact_binomial_sums() {
        // References: 2·Σ_{i ≤ min} C(n, i) / 2ⁿ in exact rationals (Python's fractions).
        for (b, c, want) in [
            (32, 19, 0.09191454981585423),
            (0, 5, 0.0625),
            (10, 2, 0.03857421875),
            (600, 500, 0.0028195449914364275),
        ] {
            let p = mcnemar_exact(b, c);
            assert!(((p - want) / want).abs() < 1e-9, "{b}/{c}: {p} vs {want}");
            assert_eq!(p, mcnemar_exact(c, b));
        }
        assert_eq!(mcnemar_exact(3, 3), 1.0);
        assert_eq!(mcnemar_exact(1, 0), 1.0);
        assert_eq!(mcnemar_exact(0, 0), 1.0);
    }

    #[test]
    fn pairs_match_by_sample_and_seed_and_differences_are_per_pair() {
        let at = |m: &str, sample: usize, seed: u64, success: bool, tpv: f64| {
            let mut r = rec(m, success);
            (r.sample, r.seed, r.tpv_cm3) = (sample, seed, tpv);
            r
        };
        let r = vec![
            at("tpgp", 0, 0, true, 0.1),
            at("tpgp", 0, 1, true, 0.2),
            at("tpgp", 1, 0, false, 0.3),
            at("tpgp", 2, 0, true, 9.0), // no linear record: unpaired
            at("linear", 0, 1, false, 1.2),
            at("linear", 0, 0, true, 0.6),
            at("linear", 1, 0, true, 0.5),
        ];
        let d = paired(&r, "tpgp", "linear");
        assert_eq!((d.pairs, d.only_method, d.only_reference), (3, 1, 1));
        // (0.1 − 0.6, 0.2 − 1.2, 0.3 − 0.5) = (−0.5, −1.0, −0.2).
        assert!((d.d_tpv.mean - (-1.7 / 3.0)).abs() < 1e-12, "{:?}", d.d_tpv);
        assert_eq!(d.d_gpv.mean, 0.0);
        assert_eq!(d.p_gsr, 1.0);
        let out = tables(&r, &["tpgp", "linear"], "test");
        assert!(
            out.markdown
                .contains("| tpgp | 3 | 1 / 1 | 1.000 | -0.57 ± "),
            "{}",
            out.markdown
        );
        assert!(
            !tables(&r, &["tpgp"], "test")
                .markdown
                .contains("Paired with linear")
        );
    }

    #[test]
    fn cells_are_mean_and_normal_half_width() {
        let c = Cell::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(c.mean, 2.5);
        // s = sqrt(5/3), half-width = 1.96 s / 2.
        assert!((c.half_width - 1.96 * (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        assert_eq!(Cell::of(&[7.0]).half_width, 0.0);
        assert_eq!(Cell::of(&[]).n, 0);
    }
}
