//! The paired comparisons of a sweep (`summary.json`'s `"comparisons"`), made in a second
//! pass over `trials.csv`, one cell group at a time.
//!
//! **Pairs.** A *cell group* is the cells that share everything but the compared factor:
//! for the estimators, the law, noise level and outlier fraction (and a pose sweep's
//! distance and angle); for the laws, the estimator, noise and outliers. Within a group,
//! trial k of one cell and trial k of another share their start (pose) and, by the common
//! random numbers of [`super::trial_seed`], every random draw: they are a pair. For every
//! pair of estimators (of laws) in a group, each metric gets one test:
//! - converged and success (a pose sweep: an estimate at all) by McNemar's exact test
//!   ([`crate::stats::mcnemar`]): b = the first succeeded and the second did not, c the
//!   reverse;
//! - final true error (mm, °), steps to converge and time to true tolerance (a pose sweep:
//!   the translation and rotation errors) by Wilcoxon's signed-rank test of the paired
//!   differences first − second ([`crate::stats::signed_rank`], zeros dropped as Wilcoxon
//!   did), with the Hodges–Lehmann median difference and its 95 % interval.
//!
//! **Failures take the worst rank.** A trial that never got there — for steps, one that did
//! not converge; for the time to true tolerance, one that never stayed within it; for the
//! final error, one that stopped because its features were lost, its estimator or the
//! robot failed or the desired image could not be read (a run at its step limit keeps its
//! final error); in a pose sweep, a failed estimate — counts as +∞: its difference with a
//! trial that got there is ±∞, which takes the largest rank, and two failures tie (a zero
//! difference, dropped). The Hodges–Lehmann estimate and its interval are over the pairs
//! where both got there (an average with ∞ is no number); the counts of pairs where one or
//! both failed are given beside.
//!
//! **Multiplicity.** Holm's correction ([`crate::stats::holm`]) within each table: one
//! cell group, one metric, over its pairs (`p_holm`).
//!
//! **Memory.** A first scan of `trials.csv` notes where each cell's rows begin (one number
//! per cell); then each group's cells are read (a seek to each), `members × trials per cell`
//! rows of 40 bytes, and freed before the next group. One pair's test holds its
//! differences, their ranks and copies, about 64 bytes a pair, and the Hodges–Lehmann
//! estimate stores at most 2²⁰ Walsh averages (8 MiB), selecting beyond. So the second pass
//! needs about `40·members·trials per cell + 64·trials per cell + 8 MiB`, whatever the
//! number of groups (measured: 19.6 MB peak for the whole run of 2 × 50 000 trials, 15.1 MB
//! for 100 000 trials of one estimator, which have nothing to compare).

use super::{Sweep, SweepGrid};
use crate::stats::{
    hodges_lehmann, holm_adjusted, mcnemar_exact, signed_rank_test, Alternative, McNemar, SignedRank, ZeroMethod,
};
use serde::Serialize;
use std::io::{BufRead, Seek, SeekFrom};

/// The comparisons of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparisons {
    /// How to read them (the conventions above, in a sentence).
    pub conventions: &'static str,
    /// Estimator against estimator, per group of the same law, noise and outliers.
    pub estimators: Vec<GroupComparison>,
    /// Law against law, per group of the same estimator, noise and outliers.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub laws: Vec<GroupComparison>,
}

/// What [`Comparisons::conventions`] says.
pub const CONVENTIONS: &str = "pairs share their start and random draws; differences are first − second; a trial that never got there ranks worst (+inf), two that never did tie; McNemar: b = first only succeeded, c = second only; Wilcoxon signed-rank, zeros dropped; Hodges-Lehmann over the pairs where both got there; p_holm: Holm within one group and one metric";

/// The comparisons within one cell group.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupComparison {
    /// The compared factor: `estimator` or `law`.
    pub factor: &'static str,
    /// The law the group shares (estimator comparisons of a closed-loop sweep).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub law: Option<String>,
    /// The estimator the group shares (law comparisons).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimator: Option<String>,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Fraction of outliers.
    pub outlier_fraction: f64,
    /// Distance (m; pose sweeps).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
    /// Off-axis angle (degrees; pose sweeps).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub off_axis_deg: Option<f64>,
    /// Pairs per comparison (trials per cell).
    pub pairs: u64,
    /// One table per metric.
    pub tables: Vec<MetricTable>,
}

/// One metric's table: every pair of the group.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricTable {
    /// The metric (a `trials.csv` column).
    pub metric: &'static str,
    /// `mcnemar` or `wilcoxon`.
    pub test: &'static str,
    /// One row per pair.
    pub rows: Vec<PairRow>,
}

/// One pair's test.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum PairRow {
    /// A rate.
    McNemar(McNemarRow),
    /// A quantity.
    Wilcoxon(WilcoxonRow),
}

impl PairRow {
    /// The p-value before the correction.
    pub fn p(&self) -> f64 {
        match self {
            PairRow::McNemar(r) => r.test.p,
            PairRow::Wilcoxon(r) => r.test.as_ref().map_or(1.0, |t| t.p),
        }
    }

    /// Holm's adjusted p-value.
    pub fn p_holm(&self) -> f64 {
        match self {
            PairRow::McNemar(r) => r.p_holm,
            PairRow::Wilcoxon(r) => r.p_holm,
        }
    }

    fn set_p_holm(&mut self, p: f64) {
        match self {
            PairRow::McNemar(r) => r.p_holm = p,
            PairRow::Wilcoxon(r) => r.p_holm = p,
        }
    }

    /// The pair's names.
    pub fn pair(&self) -> &[String; 2] {
        match self {
            PairRow::McNemar(r) => &r.pair,
            PairRow::Wilcoxon(r) => &r.pair,
        }
    }
}

/// McNemar's test of one pair.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct McNemarRow {
    /// First, second.
    pub pair: [String; 2],
    /// b, c and the exact p.
    #[serde(flatten)]
    pub test: McNemar,
    /// Holm's adjusted p within the table.
    pub p_holm: f64,
}

/// The signed-rank test of one pair and the median difference.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WilcoxonRow {
    /// First, second.
    pub pair: [String; 2],
    /// Pairs where only the first never got there.
    pub first_only_failed: u64,
    /// Pairs where only the second never got there.
    pub second_only_failed: u64,
    /// Pairs where neither got there (ties).
    pub both_failed: u64,
    /// The test of the differences first − second (`null` without pairs).
    #[serde(flatten)]
    pub test: Option<SignedRank>,
    /// Holm's adjusted p within the table.
    pub p_holm: f64,
    /// The Hodges–Lehmann median of first − second over the pairs where both got there.
    pub median_difference: Option<f64>,
    /// Its 95 % distribution-free interval.
    pub median_difference_ci95: Option<[f64; 2]>,
    /// The pairs it is over.
    pub median_difference_pairs: u64,
}

/// One trial's values that the comparisons use; `f64::INFINITY` for "never got there".
#[derive(Debug, Clone, Copy, PartialEq)]
struct Row {
    rates: [bool; 2],
    values: [f64; 4],
}

/// The metrics of each kind of sweep: the rates (McNemar), the quantities (Wilcoxon).
fn metrics(closed_loop: bool) -> (&'static [&'static str], &'static [&'static str]) {
    if closed_loop {
        (
            &["converged", "success"],
            &[
                "final_true_error_mm",
                "final_true_error_deg",
                "steps",
                "time_to_true_tolerance_s",
            ],
        )
    } else {
        (&["ok"], &["translation_error_mm", "rotation_error_deg"])
    }
}

/// Split one CSV line into its fields (RFC 4180 quotes).
fn fields(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.trim_end_matches(['\n', '\r']).chars().peekable();
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            (true, '"') => quoted = false,
            (false, '"') => quoted = true,
            (false, ',') => out.push(std::mem::take(&mut cur)),
            (_, c) => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// Where the columns a comparison reads are.
struct Columns {
    estimator: usize,
    law: Option<usize>,
    replicate: usize,
    stop: Option<usize>,
    rates: Vec<usize>,
    values: Vec<usize>,
}

fn columns(header: &[String], closed_loop: bool) -> Result<Columns, String> {
    let find = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or(format!("trials.csv has no column `{name}`"))
    };
    let (rates, values) = metrics(closed_loop);
    Ok(Columns {
        estimator: find("estimator")?,
        law: if closed_loop { Some(find("law")?) } else { None },
        replicate: find(if closed_loop { "start" } else { "pose" })?,
        stop: if closed_loop { Some(find("stop")?) } else { None },
        rates: rates.iter().map(|m| find(m)).collect::<Result<_, _>>()?,
        values: values.iter().map(|m| find(m)).collect::<Result<_, _>>()?,
    })
}

/// Stops after which the final error is no result of servoing.
fn failed_stop(stop: &str) -> bool {
    matches!(
        stop,
        "features-lost" | "estimation-failed" | "robot-failed" | super::closed_loop::DESIRED_IMAGE_FAILED
    )
}

fn parse_row(f: &[String], c: &Columns, closed_loop: bool, line: u64) -> Result<Row, String> {
    let err = |what: &str| format!("trials.csv line {line}: {what}");
    let get = |i: usize| f.get(i).map(String::as_str).ok_or_else(|| err("too few columns"));
    let flag = |i: usize| match get(i)? {
        "true" => Ok(true),
        "false" => Ok(false),
        other => Err(err(&format!("expected true or false, got `{other}`"))),
    };
    let number = |i: usize| -> Result<Option<f64>, String> {
        let s = get(i)?;
        if s.is_empty() {
            return Ok(None);
        }
        s.parse::<f64>()
            .map(Some)
            .map_err(|_| err(&format!("expected a number, got `{s}`")))
    };
    let rates = [
        flag(c.rates[0])?,
        if c.rates.len() > 1 { flag(c.rates[1])? } else { false },
    ];
    let mut values = [f64::INFINITY; 4];
    if closed_loop {
        let stop = get(c.stop.unwrap_or(0))?;
        let (converged, failed) = (rates[0], failed_stop(stop));
        let final_mm = number(c.values[0])?.filter(|_| !failed);
        let final_deg = number(c.values[1])?.filter(|_| !failed);
        let steps = number(c.values[2])?.filter(|_| converged);
        let time = number(c.values[3])?;
        for (slot, v) in values.iter_mut().zip([final_mm, final_deg, steps, time]) {
            *slot = v.unwrap_or(f64::INFINITY);
        }
    } else {
        let ok = rates[0];
        for (slot, &i) in values.iter_mut().zip(&c.values) {
            *slot = number(i)?.filter(|_| ok).unwrap_or(f64::INFINITY);
        }
    }
    Ok(Row { rates, values })
}

/// A line reader that counts bytes, for the cells' offsets.
fn read_line(reader: &mut impl BufRead, buf: &mut String) -> Result<usize, String> {
    buf.clear();
    reader.read_line(buf).map_err(|e| format!("trials.csv: {e}"))
}

/// The comparisons of `sweep` from its `trials.csv` (the whole file, header first).
pub fn compare<R: BufRead + Seek>(sweep: &Sweep, csv: &mut R) -> Result<Comparisons, String> {
    let closed_loop = matches!(sweep.grid, SweepGrid::ClosedLoop(_));
    let replicates = sweep.replicates() as u64;
    csv.seek(SeekFrom::Start(0)).map_err(|e| format!("trials.csv: {e}"))?;
    let mut line = String::new();
    let mut offset = read_line(csv, &mut line)? as u64;
    let header = fields(&line);
    if header.join(",") != sweep.csv_header().join(",") {
        return Err("trials.csv: its header is not this sweep's".into());
    }
    let cols = columns(&header, closed_loop)?;
    // the first pass: where each cell's rows begin
    let mut starts = Vec::with_capacity(sweep.cells.len());
    let mut rows = 0u64;
    loop {
        if rows.is_multiple_of(replicates) && (rows / replicates) < sweep.cells.len() as u64 {
            starts.push(offset);
        }
        let n = read_line(csv, &mut line)?;
        if n == 0 {
            break;
        }
        if !line.ends_with('\n') {
            return Err(format!(
                "trials.csv ends inside row {}: the file is incomplete",
                rows + 1
            ));
        }
        offset += n as u64;
        rows += 1;
    }
    if rows != sweep.trials() {
        return Err(format!(
            "trials.csv holds {rows} trials, the sweep {}: it is incomplete or not this sweep's",
            sweep.trials()
        ));
    }
    let read_cell = |csv: &mut R, cell: usize| -> Result<Vec<Row>, String> {
        csv.seek(SeekFrom::Start(starts[cell]))
            .map_err(|e| format!("trials.csv: {e}"))?;
        let key = &sweep.cells[cell];
        let mut out = Vec::with_capacity(replicates as usize);
        let mut line = String::new();
        for r in 0..replicates {
            read_line(csv, &mut line)?;
            let number = cell as u64 * replicates + r + 2;
            let f = fields(&line);
            let same_cell = f.get(cols.estimator).map(String::as_str) == Some(key.source.name())
                && cols
                    .law
                    .is_none_or(|i| f.get(i).map(String::as_str) == key.law.as_deref())
                && f.get(cols.replicate).map(String::as_str) == Some(r.to_string().as_str());
            if !same_cell {
                return Err(format!(
                    "trials.csv line {number} is not trial {r} of its cell: not this sweep's file"
                ));
            }
            out.push(parse_row(&f, &cols, closed_loop, number)?);
        }
        Ok(out)
    };
    let (rate_names, value_names) = metrics(closed_loop);
    let mut by_factor = Vec::new();
    for factor in ["estimator", "law"] {
        let mut groups: Vec<Vec<usize>> = Vec::new();
        for (i, k) in sweep.cells.iter().enumerate() {
            let shares = |j: &usize| {
                let o = &sweep.cells[*j];
                let other_factor = if factor == "estimator" {
                    o.law == k.law
                } else {
                    o.source == k.source
                };
                other_factor
                    && o.noise_px == k.noise_px
                    && o.outlier_fraction == k.outlier_fraction
                    && o.distance_m == k.distance_m
                    && o.off_axis_deg == k.off_axis_deg
            };
            match groups.iter_mut().find(|g| shares(&g[0])) {
                Some(g) => g.push(i),
                None => groups.push(vec![i]),
            }
        }
        let mut out = Vec::new();
        for members in groups.iter().filter(|g| g.len() > 1) {
            let data: Vec<Vec<Row>> = members.iter().map(|&c| read_cell(csv, c)).collect::<Result<_, _>>()?;
            let name = |c: usize| match factor {
                "estimator" => sweep.cells[c].source.name().to_string(),
                _ => sweep.cells[c].law.clone().unwrap_or_default(),
            };
            let pairs: Vec<(usize, usize)> = (0..members.len())
                .flat_map(|a| (a + 1..members.len()).map(move |b| (a, b)))
                .collect();
            let mut tables = Vec::new();
            for (m, &metric) in rate_names.iter().enumerate() {
                let rows = pairs
                    .iter()
                    .map(|&(a, b)| {
                        let (x, y) = crate::stats::mcnemar::discordant(
                            data[a].iter().zip(&data[b]).map(|(p, q)| (p.rates[m], q.rates[m])),
                        );
                        PairRow::McNemar(McNemarRow {
                            pair: [name(members[a]), name(members[b])],
                            test: mcnemar_exact(x, y),
                            p_holm: 1.0,
                        })
                    })
                    .collect();
                tables.push(holm_table(metric, "mcnemar", rows));
            }
            for (m, &metric) in value_names.iter().enumerate() {
                let rows = pairs
                    .iter()
                    .map(|&(a, b)| {
                        PairRow::Wilcoxon(wilcoxon_row(
                            [name(members[a]), name(members[b])],
                            data[a].iter().map(|r| r.values[m]),
                            data[b].iter().map(|r| r.values[m]),
                        ))
                    })
                    .collect();
                tables.push(holm_table(metric, "wilcoxon", rows));
            }
            let k = &sweep.cells[members[0]];
            out.push(GroupComparison {
                factor: if factor == "estimator" { "estimator" } else { "law" },
                law: if factor == "estimator" { k.law.clone() } else { None },
                estimator: (factor == "law").then(|| k.source.name().to_string()),
                noise_px: k.noise_px,
                outlier_fraction: k.outlier_fraction,
                distance_m: k.distance_m,
                off_axis_deg: k.off_axis_deg,
                pairs: replicates,
                tables,
            });
        }
        by_factor.push(out);
    }
    let laws = by_factor.pop().unwrap_or_default();
    let estimators = by_factor.pop().unwrap_or_default();
    Ok(Comparisons {
        conventions: CONVENTIONS,
        estimators,
        laws,
    })
}

fn holm_table(metric: &'static str, test: &'static str, mut rows: Vec<PairRow>) -> MetricTable {
    let adjusted = holm_adjusted(&rows.iter().map(PairRow::p).collect::<Vec<_>>());
    for (r, p) in rows.iter_mut().zip(adjusted) {
        r.set_p_holm(p);
    }
    MetricTable { metric, test, rows }
}

/// The signed-rank row of paired values (+∞: never got there).
pub fn wilcoxon_row(
    pair: [String; 2],
    first: impl Iterator<Item = f64>,
    second: impl Iterator<Item = f64>,
) -> WilcoxonRow {
    let (mut first_only, mut second_only, mut both) = (0, 0, 0);
    let mut differences = Vec::new();
    let mut finite = Vec::new();
    for (x, y) in first.zip(second) {
        match (x.is_finite(), y.is_finite()) {
            (true, true) => {
                differences.push(x - y);
                finite.push(x - y);
            }
            (false, true) => {
                first_only += 1;
                differences.push(f64::INFINITY);
            }
            (true, false) => {
                second_only += 1;
                differences.push(f64::NEG_INFINITY);
            }
            (false, false) => {
                both += 1;
                differences.push(0.0);
            }
        }
    }
    let test = signed_rank_test(&differences, ZeroMethod::Wilcox, Alternative::TwoSided);
    let hl = hodges_lehmann(&finite);
    WilcoxonRow {
        pair,
        first_only_failed: first_only,
        second_only_failed: second_only,
        both_failed: both,
        p_holm: test.as_ref().map_or(1.0, |t| t.p),
        test,
        median_difference: hl.map(|h| h.estimate),
        median_difference_ci95: hl.and_then(|h| h.ci95),
        median_difference_pairs: finite.len() as u64,
    }
}

impl Comparisons {
    /// A compact table for the terminal: for every pair, converged and success as
    /// `b/c p` (Holm), the final true error and the time to true tolerance as the median
    /// difference `[interval] p` (Holm); `*` where p_holm ≤ 0.05.
    pub fn table(&self) -> String {
        let mut out = String::new();
        for (title, groups) in [("estimators", &self.estimators), ("laws", &self.laws)] {
            if groups.is_empty() {
                continue;
            }
            out.push_str(&format!(
                "\npaired comparisons of {title} (first − second; McNemar b/c, Holm p; Wilcoxon median difference [95 % interval], Holm p; * p ≤ 0.05)\n"
            ));
            for g in groups {
                let shared = match (&g.law, &g.estimator) {
                    (Some(l), _) => format!("law {l}"),
                    (_, Some(e)) => format!("estimator {e}"),
                    _ => String::new(),
                };
                let pose = match (g.distance_m, g.off_axis_deg) {
                    (Some(d), Some(a)) => format!(", {d} m, {a}°"),
                    _ => String::new(),
                };
                out.push_str(&format!(
                    "{shared}{}σ {} px, {} outliers{pose}, {} pairs\n",
                    if shared.is_empty() { "" } else { ", " },
                    g.noise_px,
                    g.outlier_fraction,
                    g.pairs
                ));
                let n = g.tables.first().map_or(0, |t| t.rows.len());
                for i in 0..n {
                    let pair = g.tables[0].rows[i].pair();
                    let mut line = format!("  {:>24}", format!("{} vs {}", pair[0], pair[1]));
                    for t in &g.tables {
                        let r = &t.rows[i];
                        let star = if r.p_holm() <= 0.05 { "*" } else { " " };
                        let cell = match r {
                            PairRow::McNemar(m) => {
                                format!("{} {}/{} p {:.3}{star}", t.metric, m.test.b, m.test.c, m.p_holm)
                            }
                            PairRow::Wilcoxon(w) => {
                                let d = w.median_difference.map_or("—".into(), |d| format!("{d:+.3}"));
                                let ci = w
                                    .median_difference_ci95
                                    .map_or(String::new(), |[a, b]| format!(" [{a:+.3}, {b:+.3}]"));
                                let fails = if w.first_only_failed + w.second_only_failed > 0 {
                                    format!(" ({}/{} failed)", w.first_only_failed, w.second_only_failed)
                                } else {
                                    String::new()
                                };
                                format!("{} {d}{ci}{fails} p {:.3}{star}", short(t.metric), w.p_holm)
                            }
                        };
                        line.push_str(&format!(" | {cell}"));
                    }
                    out.push_str(&line);
                    out.push('\n');
                }
            }
        }
        out
    }
}

/// A short label for a metric in the terminal table.
fn short(metric: &str) -> &str {
    match metric {
        "final_true_error_mm" => "true mm",
        "final_true_error_deg" => "true °",
        "time_to_true_tolerance_s" => "time s",
        "translation_error_mm" => "mm",
        "rotation_error_deg" => "°",
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_fields_honour_quotes() {
        assert_eq!(
            fields("a,\"b, c\",,\"say \"\"x\"\"\"\n"),
            vec!["a", "b, c", "", "say \"x\""]
        );
    }

    /// Failures rank worst: the first fails where the second gets there, so the
    /// differences are +∞ and the test finds the first worse; two failures tie.
    #[test]
    fn failures_take_the_worst_rank() {
        let inf = f64::INFINITY;
        let first = [1.0, 2.0, inf, inf, inf, inf, inf, inf, inf, inf, inf];
        let second = [1.5, 2.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, inf];
        let r = wilcoxon_row(["a".into(), "b".into()], first.into_iter(), second.into_iter());
        assert_eq!((r.first_only_failed, r.second_only_failed, r.both_failed), (8, 0, 1));
        let t = r.test.unwrap();
        // 10 non-zero: the two finite −0.5 (ranks 1.5) and eight +∞ (ranks 3…10, 6.5 each)
        assert_eq!((t.n, t.r_minus, t.r_plus), (10, 3.0, 52.0));
        assert!(t.p < 0.05, "{t:?}");
        assert_eq!(r.median_difference, Some(-0.5));
        assert_eq!(r.median_difference_pairs, 2);
        // the same with the roles swapped: −∞, the sign flips
        let s = wilcoxon_row(["b".into(), "a".into()], second.into_iter(), first.into_iter());
        assert_eq!(s.test.unwrap().r_minus, 52.0);
        assert_eq!(s.test.unwrap().p, t.p);
    }
}
