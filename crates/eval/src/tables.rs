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

/// Rendered tables: Markdown and CSV.
pub struct Rendered {
    pub markdown: String,
    pub csv: String,
}

/// Table I (trajectories) and Table II (the last pose) for `methods`, with a line on
/// what produced the numbers (`provenance`).
pub fn render(records: &[Record], methods: &[&str], provenance: &str) -> Rendered {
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
    Rendered { markdown: md, csv }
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
        let t = render(&r, &["tpgp-nohposer", "tpgp-dz20", "tpgp-dz3"], "test");
        let iv = &t.markdown[t.markdown.find("Table IV").expect("Table IV")..];
        // Ours: w/o Z first, then by latent size (3 before 20); GSR of dz 3 is 50 %.
        let (wo, three, twenty) = (
            iv.find("| w/o Z | 1 |").unwrap(),
            iv.find("| 3 | 2 | 50.0 ± ").unwrap(),
            iv.find("| 20 | 1 |").unwrap(),
        );
        assert!(wo < three && three < twenty);
        assert!(iv.contains("| 8 | 69.87 |"), "the paper's rows");
        let none = render(&r[..1], &["tpgp-nohposer"], "test");
        assert!(!none.markdown.contains("Table IV"));
    }

    #[test]
    fn table_two_carries_the_surface_voxel_gpv_and_old_records_leave_it_empty() {
        let mut old = rec("linear", true);
        old.gpv_surface_cm3 = None;
        let r = vec![rec("tpgp", true), rec("tpgp", false), old];
        let out = render(&r, &["tpgp", "linear"], "test");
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
    fn cells_are_mean_and_normal_half_width() {
        let c = Cell::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(c.mean, 2.5);
        // s = sqrt(5/3), half-width = 1.96 s / 2.
        assert!((c.half_width - 1.96 * (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        assert_eq!(Cell::of(&[7.0]).half_width, 0.0);
        assert_eq!(Cell::of(&[]).n, 0);
    }
}
