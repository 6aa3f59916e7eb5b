//! The paper's tables from stored records: our numbers as means with 95 % cluster-
//! bootstrap intervals (objects, then samples, resampled; [`crate::stats`]) and the
//! counts of episodes, samples and objects behind them; sample-level paired comparisons;
//! a per-object table; the paper's own numbers beside ours (labelled); and the methods
//! we do not have marked rather than dropped.

use std::collections::{BTreeMap, BTreeSet};

use crate::records::Record;
use crate::stats::{self, Episode, Estimate};

/// One aggregated cell: the mean over episodes with its cluster-bootstrap interval.
pub type Cell = Estimate;

/// The cell of `values` per record (paired with the record's object and sample).
pub fn cell(records: &[&Record], value: impl Fn(&Record) -> Option<f64>) -> Cell {
    let episodes: Vec<Episode<'_>> = records
        .iter()
        .filter_map(|r| {
            value(r).map(|v| Episode {
                object: &r.object,
                sample: r.sample,
                value: v,
            })
        })
        .collect();
    stats::cluster_bootstrap(&episodes, stats::REPLICATES, stats::BOOTSTRAP_SEED)
}

fn show(c: &Cell, digits: usize) -> String {
    if c.episodes == 0 {
        return "–".into();
    }
    format!(
        "{:.*} [{:.*}, {:.*}]",
        digits, c.mean, digits, c.lo, digits, c.hi
    )
}

/// `episodes / samples / objects`.
fn counts(c: &Cell) -> String {
    format!("{} / {} / {}", c.episodes, c.samples, c.objects)
}

fn pct(b: bool) -> f64 {
    100.0 * f64::from(u8::from(b))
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
}

/// Aggregates the records of `method`.
pub fn row(records: &[Record], method: &str) -> Row {
    let mine: Vec<&Record> = records.iter().filter(|r| r.method == method).collect();
    let col = |f: fn(&Record) -> f64| cell(&mine, |r| Some(f(r)));
    Row {
        method: method.to_owned(),
        gsr: col(|r| pct(r.success)),
        tpv: col(|r| r.tpv_cm3),
        se: col(|r| r.se_cm_s3),
        seconds: col(|r| r.seconds),
        sd: col(|r| r.sd_cm),
        gpv: col(|r| r.gpv_cm3),
        gpv_surface: cell(&mine, |r| r.gpv_surface_cm3),
        cr: col(|r| pct(r.in_contact)),
    }
}

/// A method against a reference method on the same (sample, seed) pairs: the same
/// object, start and noisy input target, so per-pair differences cancel what the two
/// share (a problem's difficulty). The unit of the test is the sample, not the episode:
/// a sample's seeds are noise draws around one grasp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paired {
    /// Matched episodes (their samples and objects are in `d_gsr`).
    pub pairs: usize,
    /// Samples whose GSR over their matched seeds is higher with the method, and lower.
    pub samples_better: usize,
    pub samples_worse: usize,
    /// Exact two-sided sign test over those samples ([`stats::sign_test`]).
    pub p_gsr: f64,
    /// Per-pair differences (method − reference): GSR in points, TPV and GPV in cm³,
    /// with cluster-bootstrap intervals.
    pub d_gsr: Cell,
    pub d_tpv: Cell,
    pub d_gpv: Cell,
    /// The smallest GSR difference (points) this comparison could detect at 80 % power:
    /// [`stats::MDE_FACTOR`] × the bootstrap standard error of `d_gsr`.
    pub mde_gsr: f64,
}

/// Pairs `method`'s records with `reference`'s by (sample, seed).
pub fn paired(records: &[Record], method: &str, reference: &str) -> Paired {
    let of = |m: &str| -> BTreeMap<(usize, u64), &Record> {
        records
            .iter()
            .filter(|r| r.method == m)
            .map(|r| ((r.sample, r.seed), r))
            .collect()
    };
    let (mine, base) = (of(method), of(reference));
    let pairs: Vec<(&Record, &Record)> = mine
        .iter()
        .filter_map(|(k, a)| base.get(k).map(|b| (*a, *b)))
        .collect();
    let diff = |f: fn(&Record) -> f64| {
        let episodes: Vec<Episode<'_>> = pairs
            .iter()
            .map(|(a, b)| Episode {
                object: &a.object,
                sample: a.sample,
                value: f(a) - f(b),
            })
            .collect();
        stats::cluster_bootstrap(&episodes, stats::REPLICATES, stats::BOOTSTRAP_SEED)
    };
    // Per sample: the GSR difference over its matched seeds.
    let mut per_sample: BTreeMap<usize, (i64, usize)> = BTreeMap::new();
    for (a, b) in &pairs {
        let e = per_sample.entry(a.sample).or_default();
        e.0 += i64::from(a.success) - i64::from(b.success);
        e.1 += 1;
    }
    let better = per_sample.values().filter(|(d, _)| *d > 0).count();
    let worse = per_sample.values().filter(|(d, _)| *d < 0).count();
    let d_gsr = diff(|r| pct(r.success));
    Paired {
        pairs: pairs.len(),
        samples_better: better,
        samples_worse: worse,
        p_gsr: stats::sign_test(better, worse),
        d_gsr,
        d_tpv: diff(|r| r.tpv_cm3),
        d_gpv: diff(|r| r.gpv_cm3),
        mde_gsr: stats::MDE_FACTOR * d_gsr.se,
    }
}

fn p_value(p: f64) -> String {
    if p < 1e-3 {
        "< 0.001".to_owned()
    } else {
        format!("{p:.3}")
    }
}

/// Per object: samples, and each method's GSR and GPV over its episodes there.
fn per_object(records: &[Record], methods: &[&str]) -> String {
    let objects: BTreeSet<&str> = records.iter().map(|r| r.object.as_str()).collect();
    let mut md = String::from("| Object | samples |");
    for m in methods {
        md.push_str(&format!(" {m} GSR (%) | {m} GPV (cm³) |"));
    }
    md.push_str(
        "
| --- | --- |",
    );
    for _ in methods {
        md.push_str(" --- | --- |");
    }
    md.push('\n');
    for o in objects {
        let here: Vec<&Record> = records.iter().filter(|r| r.object == o).collect();
        let samples: BTreeSet<usize> = here.iter().map(|r| r.sample).collect();
        md.push_str(&format!("| {o} | {} |", samples.len()));
        for m in methods {
            let mine: Vec<&Record> = here.iter().copied().filter(|r| r.method == *m).collect();
            if mine.is_empty() {
                md.push_str(" – | – |");
                continue;
            }
            let n = mine.len() as f64;
            let gsr = mine.iter().map(|r| pct(r.success)).sum::<f64>() / n;
            let gpv = mine.iter().map(|r| r.gpv_cm3).sum::<f64>() / n;
            md.push_str(&format!(" {gsr:.1} | {gpv:.2} |"));
        }
        md.push('\n');
    }
    md
}

/// Per family (when the records come from more than one): objects, samples, and each
/// method's GSR over its episodes there.
fn per_family(records: &[Record], methods: &[&str]) -> Option<String> {
    gsr_by(records, methods, "Family", |r| &r.family, 2, true)
}

/// Per group of records (`key`; an empty key is in none), when there are at least
/// `groups`: (objects,) samples, and each method's GSR over its episodes in the group.
fn gsr_by(
    records: &[Record],
    methods: &[&str],
    heading: &str,
    key: fn(&Record) -> &str,
    groups: usize,
    objects: bool,
) -> Option<String> {
    let keys: BTreeSet<&str> = records.iter().map(key).filter(|k| !k.is_empty()).collect();
    if keys.len() < groups.max(1) {
        return None;
    }
    let (cols, rule) = if objects {
        (" objects |", "\n| --- | --- | --- |")
    } else {
        ("", "\n| --- | --- |")
    };
    let mut md = format!("| {heading} |{cols} samples |");
    for m in methods {
        md.push_str(&format!(" {m} GSR (%) |"));
    }
    md.push_str(rule);
    for _ in methods {
        md.push_str(" --- |");
    }
    md.push('\n');
    for k in keys {
        let here: Vec<&Record> = records.iter().filter(|r| key(r) == k).collect();
        md.push_str(&format!("| {k} |"));
        if objects {
            let objs: BTreeSet<&str> = here.iter().map(|r| r.object.as_str()).collect();
            md.push_str(&format!(" {} |", objs.len()));
        }
        let samples: BTreeSet<usize> = here.iter().map(|r| r.sample).collect();
        md.push_str(&format!(" {} |", samples.len()));
        for m in methods {
            let mine: Vec<&Record> = here.iter().copied().filter(|r| r.method == *m).collect();
            if mine.is_empty() {
                md.push_str(" – |");
            } else {
                let gsr = mine.iter().map(|r| pct(r.success)).sum::<f64>() / mine.len() as f64;
                md.push_str(&format!(" {gsr:.1} |"));
            }
        }
        md.push('\n');
    }
    Some(md)
}

/// One method's records from each of two runs (e.g. one method under two configs on the
/// same benchmark split), compared on their common (sample, seed) episodes: Table I's
/// columns for A and B, their lift-test verdicts, and A paired against B (cluster
/// bootstrap, exact sign test over samples). Markdown; an error when the runs disagree
/// on which object a sample is (different benchmarks) or share no episode.
pub fn compare(
    a: &[Record],
    method_a: &str,
    b: &[Record],
    method_b: &str,
) -> Result<String, String> {
    let tagged = |rs: &[Record], m: &str, t: &str| -> BTreeMap<(usize, u64), Record> {
        rs.iter()
            .filter(|r| r.method == m)
            .map(|r| {
                let mut r = r.clone();
                r.method = t.to_owned();
                ((r.sample, r.seed), r)
            })
            .collect()
    };
    let (ra, rb) = (tagged(a, method_a, "A"), tagged(b, method_b, "B"));
    let mut all = Vec::new();
    for (k, x) in &ra {
        if let Some(y) = rb.get(k) {
            if x.object != y.object {
                return Err(format!(
                    "sample {} is `{}` in A and `{}` in B: the runs are on different benchmarks",
                    k.0, x.object, y.object
                ));
            }
            all.push(x.clone());
            all.push(y.clone());
        }
    }
    if all.is_empty() {
        return Err(format!(
            "no common (sample, seed) episodes ({} records of {method_a} in A, {} of {method_b} in B)",
            ra.len(),
            rb.len()
        ));
    }
    let mut md = String::from(
        "| Run | n | GSR (%) ↑ | TPV (cm³) ↓ | SE (cm/s³) ↓ | GPV (cm³) ↓ | SD (cm) ↓ |\n| --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for (t, m) in [("A", method_a), ("B", method_b)] {
        let r = row(&all, t);
        md.push_str(&format!(
            "| {t}: {m} | {} | {} | {} | {} | {} | {} |\n",
            counts(&r.gsr),
            show(&r.gsr, 1),
            show(&r.tpv, 2),
            show(&r.se, 2),
            show(&r.gpv, 2),
            show(&r.sd, 2)
        ));
    }
    md.push('\n');
    md.push_str(&failures(&all, &["A", "B"]));
    if let Some(t) = knock_overs(&all, &["A", "B"]) {
        md.push('\n');
        md.push_str(&t);
    }
    let d = paired(&all, "A", "B");
    md.push_str(&format!(
        "\nA against B: {} samples better, {} worse, p {} (exact sign test over samples; pairs {}); ΔGSR {} points, MDE {:.1} points; ΔTPV {} cm³, ΔGPV {} cm³\n",
        d.samples_better,
        d.samples_worse,
        p_value(d.p_gsr),
        counts(&d.d_gsr),
        show(&d.d_gsr, 1),
        d.mde_gsr,
        show(&d.d_tpv, 2),
        show(&d.d_gpv, 2)
    ));
    Ok(md)
}

/// The lift test's verdicts, as records name them, and how the tables print them.
const OUTCOMES: [(&str, &str); 5] = [
    ("Success", "lifted"),
    ("KnockedOver", "knocked over"),
    ("NeverContacted", "never contacted"),
    ("DroppedDuringLift", "dropped in the lift"),
    ("SlippedDuringHold", "slipped in the hold"),
];

/// Per method: its episodes' lift-test verdicts as shares (%), so that a GSR difference
/// can be traced to where the episodes fail.
fn failures(records: &[Record], methods: &[&str]) -> String {
    let mut md = String::from("| Method | episodes |");
    for (_, name) in OUTCOMES {
        md.push_str(&format!(" {name} (%) |"));
    }
    md.push_str("\n| --- | --- |");
    for _ in OUTCOMES {
        md.push_str(" --- |");
    }
    md.push('\n');
    for m in methods {
        let mine: Vec<&Record> = records.iter().filter(|r| r.method == *m).collect();
        if mine.is_empty() {
            continue;
        }
        let n = mine.len() as f64;
        md.push_str(&format!("| {m} | {} |", mine.len()));
        for (key, _) in OUTCOMES {
            let k = mine.iter().filter(|r| r.outcome == key).count();
            md.push_str(&format!(" {:.1} |", 100.0 * k as f64 / n));
        }
        md.push('\n');
    }
    md
}

/// Per method, how its knock-overs happened (when records carry the lift test's
/// approach timeline): which part of the hand touched the object first, and when the
/// hand touched it and the object had moved 1 cm, as medians over those episodes of the
/// approach's duration (0 its first frame, 1 the target). A late touch by a finger is
/// the grasp arriving; an early one, or the palm, is the path running into the object.
fn knock_overs(records: &[Record], methods: &[&str]) -> Option<String> {
    let knocked = |m: &str| -> Vec<&Record> {
        records
            .iter()
            .filter(|r| r.method == m && r.outcome == "KnockedOver")
            .collect()
    };
    if !records
        .iter()
        .any(|r| r.outcome == "KnockedOver" && r.se_thirds.is_some())
    {
        return None;
    }
    let median = |v: Vec<f64>| -> String {
        let mut v: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return "–".into();
        }
        v.sort_by(f64::total_cmp);
        format!("{:.2}", crate::stats::quantile(&v, 0.5))
    };
    let mut md = String::from(
        "| Method | knocked over | first touch: palm (%) | a finger (%) | thumb (%) | no touch (%) | touched at (median) | moved 1 cm at (median) |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for m in methods {
        let all = knocked(m);
        if all.is_empty() {
            continue;
        }
        // Records from before the timeline carry no SE thirds either (both came in one
        // change): they are left out, not counted as never touched.
        let k: Vec<&Record> = all
            .iter()
            .copied()
            .filter(|r| r.se_thirds.is_some())
            .collect();
        if k.is_empty() {
            md.push_str(&format!(
                "| {m} | {} (not recorded) | – | – | – | – | – | – |\n",
                all.len()
            ));
            continue;
        }
        let n = k.len() as f64;
        let share = |f: &dyn Fn(&Record) -> bool| {
            format!(
                "{:.1}",
                100.0 * k.iter().filter(|r| f(r)).count() as f64 / n
            )
        };
        md.push_str(&format!(
            "| {m} | {} | {} | {} | {} | {} | {} | {} |\n",
            k.len(),
            share(&|r| r.touch_part == "palm"),
            share(&|r| !r.touch_part.is_empty() && r.touch_part != "palm"),
            share(&|r| r.touch_part == "thumb"),
            share(&|r| r.touch_part.is_empty()),
            median(k.iter().filter_map(|r| r.touch_at).collect()),
            median(k.iter().filter_map(|r| r.moved_at).collect()),
        ));
    }
    Some(md)
}

/// Per ground-truth grasp type (when records carry it): samples, and each method's GSR
/// over its episodes of that type.
fn per_grasp_type(records: &[Record], methods: &[&str]) -> Option<String> {
    gsr_by(records, methods, "Grasp type", |r| &r.grasp, 1, false)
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

/// The methods that refine a grasp (Table II's refiner rows), with what each row is.
const REFINER_ROWS: [(&str, &str); 13] = [
    (
        "jto",
        "JTO (Eq. 7) alone on the input target, reached by the straight line",
    ),
    (
        "refinenet",
        "RefineNet (our reimplementation of GrabNet's, trained on this benchmark's train split), reached by the straight line",
    ),
    (
        "tpgp-refinenet",
        "TPGP with HPoser planning to RefineNet's target instead of its own JTO",
    ),
    (
        "tpgp-refinenet-jto",
        "TPGP with HPoser and JTO planning to RefineNet's target (ours: JTO starts from RefineNet's output)",
    ),
    (
        "tpgp-refinenet-close",
        "TPGP with HPoser planning to RefineNet's target as a pre-grasp, then closing onto JTO's refinement of it in `planner.close_frames` more frames (ours)",
    ),
    (
        "grasptta",
        "GraspTTA's test-time adaptation (our reimplementation; its ContactNet trained on this benchmark's train split), reached by the straight line",
    ),
    (
        "tpgp-grasptta",
        "TPGP with HPoser planning to GraspTTA's target instead of its own JTO",
    ),
    (
        "tpgp-grasptta-jto",
        "TPGP with HPoser and JTO planning to GraspTTA's target (ours: JTO starts from GraspTTA's output)",
    ),
    (
        "tpgp-grasptta-close",
        "TPGP with HPoser planning to GraspTTA's target as a pre-grasp, then closing onto JTO's refinement of it (ours)",
    ),
    (
        "contactopt",
        "ContactOpt's optimisation towards its DeepContact's contact (our reimplementation; DeepContact trained on this benchmark's train split), reached by the straight line",
    ),
    (
        "tpgp-contactopt",
        "TPGP with HPoser planning to ContactOpt's target instead of its own JTO",
    ),
    (
        "tpgp-contactopt-jto",
        "TPGP with HPoser and JTO planning to ContactOpt's target (ours: JTO starts from ContactOpt's output)",
    ),
    (
        "tpgp-contactopt-close",
        "TPGP with HPoser planning to ContactOpt's target as a pre-grasp, then closing onto JTO's refinement of it (ours)",
    ),
];

/// The method key of a paper's learned row (Tables I and II) this build has (`None`:
/// not implemented yet).
fn implemented(paper_row: &str) -> Option<&'static str> {
    match paper_row {
        "GOAL" => Some("goal"),
        "TOCH" => Some("toch"),
        "RefineNet" => Some("refinenet"),
        "GraspTTA" => Some("grasptta"),
        "ContactOpt" => Some("contactopt"),
        _ => None,
    }
}

/// A table line for each of the paper's learned rows that `methods` did not run: "not in
/// this run" with the method to ask for, or "not implemented yet".
fn absent_rows(md: &mut String, paper_rows: &[&str], methods: &[&str]) {
    for m in paper_rows {
        match implemented(m) {
            Some(key) if methods.contains(&key) => {}
            Some(key) => md.push_str(&format!(
                "| {m} | – | not in this run (method `{key}`) | | | |\n"
            )),
            None => md.push_str(&format!("| {m} | – | not implemented yet | | | |\n")),
        }
    }
}

/// "`key` = what it is" for each of `rows` that `methods` ran, after `heading`, as a
/// paragraph (nothing when none ran).
fn row_notes(md: &mut String, heading: &str, rows: &[(&str, &str)], methods: &[&str]) {
    let notes: Vec<String> = rows
        .iter()
        .filter(|(k, _)| methods.contains(k))
        .map(|(k, what)| format!("`{k}` = {what}"))
        .collect();
    if !notes.is_empty() {
        md.push_str(&format!("\n{heading}: {}.\n", notes.join("; ")));
    }
}

/// Table I's learned motion rows of the paper (those this build has are run as
/// methods, see [`implemented`]).
const PAPER_MOTION_ROWS: [&str; 2] = ["GOAL", "TOCH"];

/// What the learned motion methods' rows are.
const MOTION_ROWS: [(&str, &str); 3] = [
    (
        "goal",
        "GOAL's MNet on the hand (reimpl., trained on this benchmark's train split), rolled out from the start to the input target",
    ),
    (
        "goal-jto",
        "the same roll-out to JTO's refinement of the input target (ours)",
    ),
    (
        "toch",
        "TOCH (reimpl., trained on this benchmark's train split): the straight line to the input target, its correspondence field denoised and the motion fitted to it",
    ),
];
/// Table II's refiner rows of the paper (those this build has are run as methods,
/// see [`implemented`]).
const PAPER_REFINER_ROWS: [&str; 4] = ["RefineNet", "ContactOpt", "GraspTTA", "TOCH"];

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
        "table,method,episodes,samples,objects,gsr,gsr_lo,gsr_hi,tpv_cm3,tpv_lo,tpv_hi,se_cm_s3,se_lo,se_hi,seconds,seconds_lo,seconds_hi,sd_cm,sd_lo,sd_hi,gpv_cm3,gpv_lo,gpv_hi,cr,cr_lo,cr_hi,gpv_surface_cm3,gpv_surface_lo,gpv_surface_hi\n",
    );
    md.push_str(&format!(
        "Ours: {provenance}. Mean [95 % cluster-bootstrap interval: {} replicates resampling \
         objects, then samples within them, a sample's seeds together]; n = episodes / \
         samples / objects.\n\n",
        stats::REPLICATES
    ));
    md.push_str("**Table I — trajectories**\n\n| Method | n | GSR (%) ↑ | TPV (cm³) ↓ | SE (cm/s³) ↓ | Time (s) ↓ |\n| --- | --- | --- | --- | --- | --- |\n");
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.method,
            counts(&r.gsr),
            show(&r.gsr, 1),
            show(&r.tpv, 2),
            show(&r.se, 2),
            show(&r.seconds, 3)
        ));
    }
    absent_rows(&mut md, &PAPER_MOTION_ROWS, methods);
    row_notes(&mut md, "Learned motion rows", &MOTION_ROWS, methods);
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
            counts(&r.sd),
            show(&r.sd, 2),
            show(&r.gpv, 2),
            show(&r.cr, 1),
            show(&r.gpv_surface, 2)
        ));
    }
    absent_rows(&mut md, &PAPER_REFINER_ROWS, methods);
    row_notes(&mut md, "Refiner rows", &REFINER_ROWS, methods);
    md.push_str("\nThe paper's Table II (ContactPose, its numbers — not ours):\n\n| Method | SD (cm) ↓ | GPV (cm³) ↓ | CR (%) ↑ |\n| --- | --- | --- | --- |\n");
    for (m, sd, g, c) in PAPER_TABLE2 {
        md.push_str(&format!("| {m} | {sd:.2} | {g:.2} | {c:.2} |\n"));
    }
    if methods.contains(&"linear") && methods.len() > 1 {
        md.push_str(
            "\n**Paired with linear interpolation** (the same sample and noise draw; \
            Δ = method − linear with its cluster-bootstrap interval; the test's unit is the \
            sample: samples whose GSR over their seeds is higher / lower with the method, \
            p from the exact two-sided sign test; MDE: the smallest ΔGSR this comparison \
            detects at 80 % power)\n\n| Method | pairs (episodes / samples / objects) | \
            samples better / worse | p | ΔGSR (points) | MDE (points) | ΔTPV (cm³) | ΔGPV (cm³) |\n\
            | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        );
        for m in methods.iter().filter(|m| **m != "linear") {
            let d = paired(records, m, "linear");
            if d.pairs == 0 {
                continue;
            }
            md.push_str(&format!(
                "| {m} | {} | {} / {} | {} | {} | {:.1} | {} | {} |\n",
                counts(&d.d_gsr),
                d.samples_better,
                d.samples_worse,
                p_value(d.p_gsr),
                show(&d.d_gsr, 1),
                d.mde_gsr,
                show(&d.d_tpv, 2),
                show(&d.d_gpv, 2)
            ));
        }
    }
    if methods.len() > 2 {
        md.push_str("\n**Every pair of methods** (as above, the row's method − the column's; \
            ΔGSR in points, sign-test p over samples)\n\n| Method | vs | samples better / worse | p | ΔGSR (points) |\n\
            | --- | --- | --- | --- | --- |\n");
        for (i, a) in methods.iter().enumerate() {
            for b in &methods[i + 1..] {
                let d = paired(records, a, b);
                if d.pairs == 0 {
                    continue;
                }
                md.push_str(&format!(
                    "| {a} | {b} | {} / {} | {} | {} |\n",
                    d.samples_better,
                    d.samples_worse,
                    p_value(d.p_gsr),
                    show(&d.d_gsr, 1)
                ));
            }
        }
    }
    md.push_str("\n**Failures** (the lift test's verdict, % of each method's episodes)\n\n");
    md.push_str(&failures(records, methods));
    if let Some(t) = knock_overs(records, methods) {
        md.push_str("\n**Knock-overs** (which part of the hand touched the object first, and when, as a fraction of the approach)\n\n");
        md.push_str(&t);
    }
    if let Some(t) = per_grasp_type(records, methods) {
        md.push_str("\n**Per grasp type** (the ground truth's; mean over its episodes)\n\n");
        md.push_str(&t);
    }
    if let Some(t) = per_family(records, methods) {
        md.push_str("\n**Per family** (mean over its episodes)\n\n");
        md.push_str(&t);
    }
    md.push_str("\n**Per object** (mean over its episodes)\n\n");
    md.push_str(&per_object(records, methods));
    let three: Vec<(&str, &str, &str, &str)> = vec![
        ("tpgp-nojto-nohposer", "TPGP", "×", "×"),
        ("tpgp-nojto", "TPGP", "×", "✓"),
        ("tpgp-nohposer", "TPGP", "✓", "×"),
        ("tpgp", "TPGP", "✓", "✓"),
        ("chomp", "CHOMP", "×", "-"),
        ("chomp-jto", "CHOMP", "✓", "-"),
        ("linear", "Baseline", "-", "-"),
        (
            "tpgp-refinenet",
            "TPGP, RefineNet's target (ours)",
            "×",
            "✓",
        ),
        ("tpgp-grasptta", "TPGP, GraspTTA's target (ours)", "×", "✓"),
        (
            "tpgp-contactopt",
            "TPGP, ContactOpt's target (ours)",
            "×",
            "✓",
        ),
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
                counts(&r.gsr),
                show(&r.gsr, 1),
                show(&r.tpv, 2),
                show(&r.se, 2)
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
        let mut line = |label: String, key: &str| {
            let r = row(records, key);
            md.push_str(&format!(
                "| {label} | {} | {} | {} | {} | {} |\n",
                counts(&r.gsr),
                show(&r.gsr, 1),
                show(&r.tpv, 2),
                show(&r.se, 2),
                show(&r.seconds, 3)
            ));
        };
        if methods.contains(&"tpgp-nohposer") {
            line("w/o Z".into(), "tpgp-nohposer");
        }
        for (n, key) in &dz {
            line(n.to_string(), key);
        }
        md.push_str("\nThe paper's Table IV (ContactPose, its numbers — not ours):\n\n| dz | GSR (%) ↑ | TPV (cm³) ↓ | SE (cm/s³) ↓ | Time (s) ↓ |\n| --- | --- | --- | --- | --- |\n");
        for (d, g, t, se, tm) in PAPER_TABLE4 {
            md.push_str(&format!("| {d} | {g:.2} | {t:.2} | {se:.2} | {tm:.2} |\n"));
        }
    }
    for r in &rows {
        let c = |x: &Cell| format!("{},{},{}", x.mean, x.lo, x.hi);
        csv.push_str(&format!(
            "I+II,{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.method,
            r.gsr.episodes,
            r.gsr.samples,
            r.gsr.objects,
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
            family: String::new(),
            grasp: String::new(),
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
            se_thirds: None,
            se_wrist: None,
            touch_at: None,
            touch_part: String::new(),
            moved_at: None,
            target_moved_cm: None,
            from_gt_cm: None,
        }
    }

    #[test]
    fn the_per_family_table_counts_objects_and_samples_and_averages_episodes() {
        let mut r = Vec::new();
        for (i, (fam, obj, ok)) in [
            ("can", "can_0", true),
            ("can", "can_0", false),
            ("can", "can_4", true),
            ("ring", "ring_0", false),
        ]
        .into_iter()
        .enumerate()
        {
            let mut x = rec("linear", ok);
            x.sample = i;
            x.object = obj.into();
            x.family = fam.into();
            r.push(x);
        }
        let t = per_family(&r, &["linear"]).expect("two families");
        assert!(t.contains("| can | 2 | 3 | 66.7 |"), "{t}");
        assert!(t.contains("| ring | 1 | 1 | 0.0 |"), "{t}");
        // One family (or none recorded): no table.
        assert!(per_family(&r[..3], &["linear"]).is_none());
    }

    #[test]
    fn failures_and_grasp_types_count_each_methods_episodes() {
        let mut r = Vec::new();
        for (i, (m, outcome, grasp)) in [
            ("tpgp", "Success", "power"),
            ("tpgp", "KnockedOver", "precision"),
            ("tpgp", "DroppedDuringLift", "precision"),
            ("tpgp", "Success", "precision"),
            ("linear", "NeverContacted", "power"),
            ("linear", "SlippedDuringHold", ""),
        ]
        .into_iter()
        .enumerate()
        {
            let mut x = rec(m, outcome == "Success");
            x.sample = i % 4;
            x.outcome = outcome.into();
            x.grasp = grasp.into();
            r.push(x);
        }
        let t = failures(&r, &["tpgp", "linear", "chomp"]);
        assert!(
            t.contains("| tpgp | 4 | 50.0 | 25.0 | 0.0 | 25.0 | 0.0 |"),
            "{t}"
        );
        assert!(
            t.contains("| linear | 2 | 0.0 | 0.0 | 50.0 | 0.0 | 50.0 |"),
            "{t}"
        );
        assert!(
            !t.contains("chomp"),
            "a method without records has no row: {t}"
        );
        assert!(
            knock_overs(&r, &["tpgp"]).is_none(),
            "no timeline recorded, no table"
        );
        // Two knock-overs of tpgp: the thumb at 0.6 (moved at 0.7), the palm at 0.2
        // (moved at 0.5); medians 0.40 and 0.60.
        let mut k = r.clone();
        let ko: Vec<usize> = (0..k.len())
            .filter(|&i| k[i].method == "tpgp" && k[i].outcome == "KnockedOver")
            .collect();
        assert_eq!(ko.len(), 1);
        let mut second = k[ko[0]].clone();
        second.sample = 9;
        k.push(second);
        let n = k.len();
        for (i, part, at, moved) in [(ko[0], "thumb", 0.6, 0.7), (n - 1, "palm", 0.2, 0.5)] {
            k[i].touch_part = part.into();
            k[i].touch_at = Some(at);
            k[i].moved_at = Some(moved);
            k[i].se_thirds = Some([1.0; 3]);
        }
        let t = knock_overs(&k, &["tpgp", "linear"]).expect("a timeline");
        assert!(
            t.contains("| tpgp | 2 | 50.0 | 50.0 | 50.0 | 0.0 | 0.40 | 0.60 |"),
            "{t}"
        );
        assert!(!t.contains("| linear"), "linear knocked nothing over: {t}");
        // A method whose records predate the timeline says so instead of "no touch".
        let mut old = k.clone();
        for x in old.iter_mut().filter(|x| x.method == "tpgp") {
            x.method = "cem".into();
            x.se_thirds = None;
        }
        old.extend(k.iter().filter(|x| x.method == "tpgp").cloned());
        let t = knock_overs(&old, &["tpgp", "cem"]).expect("tpgp's timeline");
        assert!(t.contains("| cem | 2 (not recorded) |"), "{t}");
        let g = per_grasp_type(&r, &["tpgp", "linear"]).expect("types recorded");
        // Sample 0 is a power grasp in both methods' records; the record without a type
        // counts in no row.
        assert!(g.contains("| power | 1 | 100.0 | 0.0 |"), "{g}");
        assert!(g.contains("| precision | 3 | 33.3 | – |"), "{g}");
        for x in &mut r {
            x.grasp.clear();
        }
        assert!(per_grasp_type(&r, &["tpgp"]).is_none());
    }

    #[test]
    fn compare_pairs_two_runs_by_sample_and_seed_and_refuses_other_benchmarks() {
        let run = |ok: [bool; 3]| -> Vec<Record> {
            ok.iter()
                .enumerate()
                .map(|(i, &s)| {
                    let mut x = rec("tpgp", s);
                    x.sample = i;
                    x.object = format!("obj{i}");
                    x.outcome = if s { "Success" } else { "KnockedOver" }.into();
                    x
                })
                .collect()
        };
        let (a, mut b) = (run([true, true, false]), run([false, true, false]));
        // A sample only B has is left out.
        let mut extra = rec("tpgp", true);
        extra.sample = 7;
        b.push(extra);
        let md = compare(&a, "tpgp", &b, "tpgp").unwrap();
        assert!(md.contains("| A: tpgp | 3 / 3 / 3 | 66.7"), "{md}");
        assert!(md.contains("| B: tpgp | 3 / 3 / 3 | 33.3"), "{md}");
        assert!(md.contains("1 samples better, 0 worse, p 1.000"), "{md}");
        assert!(md.contains("| A | 3 | 66.7 | 33.3 |"), "{md}");
        b[1].object = "other".into();
        let e = compare(&a, "tpgp", &b, "tpgp").unwrap_err();
        assert!(
            e.contains("sample 1") && e.contains("different benchmarks"),
            "{e}"
        );
        let e = compare(&a, "tpgp", &b, "chomp").unwrap_err();
        assert!(e.contains("no common"), "{e}");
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
            iv.find("| w/o Z | 1 / 1 / 1 |").unwrap(),
            iv.find("| 3 | 2 / 1 / 1 | 50.0 [50.0, 50.0] ").unwrap(),
            iv.find("| 20 | 1 / 1 / 1 |").unwrap(),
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
                .contains("| tpgp | 2 / 1 / 1 | 0.50 [0.50, 0.50] | 0.20 [0.20, 0.20] | 100.0 [100.0, 100.0] | 0.25 [0.25, 0.25] |")
        );
        assert!(
            out.markdown
                .contains("| linear | 1 / 1 / 1 | 0.50 [0.50, 0.50] | 0.20 [0.20, 0.20] | 100.0 [100.0, 100.0] | – |")
        );
        let header: Vec<&str> = out.csv.lines().next().unwrap_or("").split(',').collect();
        let row: Vec<&str> = out.csv.lines().nth(1).unwrap_or("").split(',').collect();
        assert_eq!(header.len(), row.len());
        assert_eq!(header.last(), Some(&"gpv_surface_hi"));
        // Every learned row of the paper's is named by its method; none is missing.
        for (paper, key) in [
            ("RefineNet", "refinenet"),
            ("ContactOpt", "contactopt"),
            ("GraspTTA", "grasptta"),
            ("TOCH", "toch"),
        ] {
            let line = format!("| {paper} | – | not in this run (method `{key}`) |");
            assert!(out.markdown.contains(&line), "{line}");
        }
        assert!(!out.markdown.contains("not implemented yet"));
        let toch = tables(&[rec("toch", false)], &["toch"], "test");
        assert!(!toch.markdown.contains("| TOCH | – |"));
        assert!(toch.markdown.contains("`toch` = TOCH (reimpl."));
        assert!(
            out.markdown
                .contains("| GOAL | – | not in this run (method `goal`) |")
        );
        let goal = tables(&[rec("goal", false)], &["goal"], "test");
        assert!(
            goal.markdown
                .contains("| goal | 1 / 1 / 1 | 0.0 [0.0, 0.0] |")
        );
        assert!(!goal.markdown.contains("| GOAL | – |"));
        assert!(
            goal.markdown
                .contains("`goal` = GOAL's MNet on the hand (reimpl.")
        );
        let with = tables(&[rec("contactopt", true)], &["contactopt"], "test");
        assert!(with.markdown.contains("| contactopt | 1 / 1 / 1 |"));
        assert!(!with.markdown.contains("| ContactOpt | – |"));
        assert!(
            with.markdown
                .contains("`contactopt` = ContactOpt's optimisation")
        );
    }

    #[test]
    fn the_sign_test_matches_exact_binomial_sums() {
        // References: 2·Σ_{i ≤ min} C(n, i) / 2ⁿ in exact rationals (Python's fractions).
        for (b, c, want) in [
            (32, 19, 0.09191454981585423),
            (0, 5, 0.0625),
            (10, 2, 0.03857421875),
            (600, 500, 0.0028195449914364275),
        ] {
            let p = stats::sign_test(b, c);
            assert!(((p - want) / want).abs() < 1e-9, "{b}/{c}: {p} vs {want}");
            assert_eq!(p, stats::sign_test(c, b));
        }
        assert_eq!(stats::sign_test(3, 3), 1.0);
        assert_eq!(stats::sign_test(1, 0), 1.0);
        assert_eq!(stats::sign_test(0, 0), 1.0);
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
        // Sample 0: seed 0 both lift, seed 1 only tpgp → better; sample 1 → worse.
        assert_eq!((d.pairs, d.samples_better, d.samples_worse), (3, 1, 1));
        assert_eq!((d.d_gsr.samples, d.d_gsr.objects), (2, 1));
        assert!((d.d_gsr.mean - 0.0).abs() < 1e-12);
        // (0.1 − 0.6, 0.2 − 1.2, 0.3 − 0.5) = (−0.5, −1.0, −0.2).
        assert!((d.d_tpv.mean - (-1.7 / 3.0)).abs() < 1e-12, "{:?}", d.d_tpv);
        assert_eq!(d.d_gpv.mean, 0.0);
        assert_eq!(d.p_gsr, 1.0);
        let out = tables(&r, &["tpgp", "linear"], "test");
        assert!(
            out.markdown
                .contains("| tpgp | 3 / 2 / 1 | 1 / 1 | 1.000 | 0.0 ["),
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
    fn cells_cluster_by_the_records_object_and_sample() {
        let at = |object: &str, sample: usize, seed: u64, tpv: f64| {
            let mut r = rec("tpgp", true);
            (r.object, r.sample, r.seed, r.tpv_cm3) = (object.into(), sample, seed, tpv);
            r
        };
        let r = [at("a", 0, 0, 1.0), at("a", 0, 1, 3.0), at("b", 1, 0, 5.0)];
        let refs: Vec<&Record> = r.iter().collect();
        let c = cell(&refs, |r| Some(r.tpv_cm3));
        assert_eq!((c.episodes, c.samples, c.objects), (3, 2, 2));
        assert_eq!(c.mean, 3.0);
        // Object a's sample always brings both its seeds: a replicate is a's pair alone
        // (2), b alone (5), or both (3): never 1 or 3 alone.
        assert_eq!((c.lo, c.hi), (2.0, 5.0));
        let per = per_object(&r, &["tpgp"]);
        assert!(per.contains("| a | 1 | 100.0 | 0.20 |"), "{per}");
    }
}
