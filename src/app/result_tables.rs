//! The guide's tables of measured results, written from the report (`report.json`), so
//! that they cannot drift from what the code measures.
//!
//! The tables live in the guide's pages ([`DOCUMENTS`]: `docs/paper.md`, `docs/laws.md`,
//! `docs/estimators.md`) between `<!-- generated:NAME -->` markers ([`crate::doc_tables`]).
//! `vservo report --docs docs` rewrites them; `tests/result_tables.rs` checks the committed
//! pages against the committed `recordings/report.json`, and CI checks that `report.json`
//! is what the code produces (`vservo report --compare`). The chain is: code →
//! `report.json` → the guide.
//!
//! The tables are built from the report as JSON (the value `report.json` holds), so the
//! test needs no simulation.

use crate::doc_tables::{self, BlockDifference};
use serde_json::Value;

/// The generated blocks, in document order.
pub const BLOCKS: [&str; 6] = [
    "results-pose-estimation",
    "results-pbvs",
    "results-servo-laws",
    "results-ekf-control-input",
    "results-outliers",
    "results-sweep",
];

/// The guide's pages that hold generated blocks (file names under `docs/`) and the blocks
/// each holds.
pub const DOCUMENTS: [(&str, &[&str]); 4] = [
    ("paper.md", &["results-pose-estimation", "results-pbvs"]),
    ("laws.md", &["results-servo-laws", "results-ekf-control-input"]),
    ("estimators.md", &["results-outliers"]),
    ("sweeps.md", &["results-sweep"]),
];

/// Why the tables could not be built: the report lacks a run or a field.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("report.json: {0}")]
pub struct TablesError(pub String);

fn missing(what: impl std::fmt::Display) -> TablesError {
    TablesError(format!("missing {what}"))
}

/// The display name of an estimator or a run.
fn display(name: &str) -> &str {
    match name {
        "truth" => "truth",
        "posit" => "POSIT",
        "posit-centroid" => "posit-centroid",
        "epnp" => "EPnP",
        "epnp-gn" => "EPnP+GN",
        "ekf" => "EKF",
        "sqpnp" => "SQPnP",
        "ippe" => "IPPE",
        "ransac" => "RANSAC",
        "paper" => "paper",
        "cdMc" => "c\\*Mc",
        "ibvs" => "IBVS (current)",
        "ibvs-mean" => "IBVS (mean)",
        "2.5d" => "2½-D",
        "ekf-u" => "EKF with the control input",
        "epnp-lag5" => "EPnP, 5 frames latency",
        "ekf-lag5" => "EKF, constant velocity, 5 frames",
        "ekf-u-lag5" => "EKF with the control input, 5 frames",
        other => other,
    }
}

/// A value with three significant figures for errors from 1 to 100, two decimals below.
fn sig3(v: f64) -> String {
    if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn run<'a>(report: &'a Value, scenario: &str) -> Result<&'a Value, TablesError> {
    report["runs"]
        .as_array()
        .and_then(|runs| runs.iter().find(|r| r["scenario"] == format!("scenarios/{scenario}")))
        .map(|r| &r["metrics"])
        .ok_or_else(|| missing(format!("the run of scenarios/{scenario}")))
}

fn number(v: &Value, field: &str, context: &str) -> Result<f64, TablesError> {
    v[field]
        .as_f64()
        .ok_or_else(|| missing(format!("{context}: `{field}`")))
}

const COMPONENTS: [&str; 6] = ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"];

/// A table of RMS errors per component, one row per estimator, the smallest printed
/// value of each column in bold.
fn rms_table(report: &Value, scenario: &str, order: &[(&str, &str)], header: &str) -> Result<String, TablesError> {
    let estimators = &run(report, scenario)?["estimators"];
    let mut rows: Vec<(String, Vec<String>)> = Vec::new();
    for (name, label) in order {
        let e = &estimators[*name];
        if e.is_null() {
            return Err(missing(format!("{scenario}: estimator `{name}`")));
        }
        let cells = COMPONENTS
            .iter()
            .map(|c| number(&e["rms_error"], c, &format!("{scenario}: {name}.rms_error")).map(sig3))
            .collect::<Result<Vec<_>, _>>()?;
        rows.push((label.to_string(), cells));
    }
    let best: Vec<f64> = (0..COMPONENTS.len())
        .map(|j| {
            rows.iter()
                .filter_map(|(_, c)| c[j].parse::<f64>().ok())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let mut out = format!("{header}\n|---|---|---|---|---|---|---|\n");
    for (label, cells) in &rows {
        out.push_str(&format!("| {label} |"));
        for (j, c) in cells.iter().enumerate() {
            if c.parse::<f64>().ok() == Some(best[j]) {
                out.push_str(&format!(" **{c}** |"));
            } else {
                out.push_str(&format!(" {c} |"));
            }
        }
        out.push('\n');
    }
    Ok(out)
}

fn pose_estimation(report: &Value) -> Result<String, TablesError> {
    rms_table(
        report,
        "paper_pose_estimation.json",
        &[
            ("posit", "POSIT"),
            ("posit-centroid", "posit-centroid"),
            ("ekf", "EKF (r = 1000, q = 0.01)"),
            ("epnp", "EPnP"),
            ("epnp-gn", "EPnP+GN"),
            ("sqpnp", "SQPnP"),
            ("ransac", "RANSAC (no outliers here)"),
        ],
        "| estimator | X mm | Y mm | Z mm | roll ° | pitch ° | yaw ° |",
    )
}

fn outliers(report: &Value) -> Result<String, TablesError> {
    rms_table(
        report,
        "noise_outliers.json",
        &[
            ("ransac", "RANSAC"),
            ("ekf", "EKF"),
            ("epnp-gn", "EPnP+GN"),
            ("sqpnp", "SQPnP"),
            ("posit", "POSIT"),
            ("epnp", "EPnP"),
        ],
        "| estimator | X | Y | Z | roll | pitch | yaw |",
    )
}

fn pbvs_runs<'a>(report: &'a Value, scenario: &str) -> Result<&'a Vec<Value>, TablesError> {
    run(report, scenario)?["runs"]
        .as_array()
        .ok_or_else(|| missing(format!("{scenario}: `runs`")))
}

/// `a / b / c`, or `a` when every value prints the same.
fn joined(values: &[String]) -> String {
    if values.windows(2).all(|w| w[0] == w[1]) {
        values.first().cloned().unwrap_or_default()
    } else {
        values.join(" / ")
    }
}

/// The steps of a run, with its stop reason when it did not converge.
fn steps(r: &Value, context: &str) -> Result<String, TablesError> {
    let n = number(r, "steps", context)?;
    match r["stop"].as_str() {
        Some("converged") => Ok(format!("{n}")),
        Some(stop) => Ok(format!("{n} ({stop})")),
        None => Err(missing(format!("{context}: `stop`"))),
    }
}

fn pbvs(report: &Value) -> Result<String, TablesError> {
    let recordings = [
        ("paper_pbvs_posit_epnp.json", "(Figs. 11–16, 0.5 px)"),
        ("paper_pbvs_posit.json", "(Figs. 11–16, 0.5 px)"),
        ("paper_pbvs_epnp.json", "(Figs. 11–16, 0.5 px)"),
        ("paper_pbvs_ekf.json", "(future work, 0.5 px)"),
        ("compare_pbvs_estimators.json", "(1 px)"),
    ];
    let mut out = String::from(
        "| recording | run | steps to converge | true flange error at the stop | desired-pose bias | RMS estimation error |\n|---|---|---|---|---|---|\n",
    );
    for (scenario, what) in recordings {
        let runs = pbvs_runs(report, scenario)?;
        let col = |field: &str, f: fn(f64) -> String| -> Result<String, TablesError> {
            let v = runs
                .iter()
                .map(|r| number(r, field, scenario).map(f))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(joined(&v))
        };
        let mm_deg = |a: &str, b: &str| -> Result<String, TablesError> {
            Ok(format!(
                "{} mm, {}°",
                col(a, |v| format!("{v:.2}"))?,
                col(b, |v| format!("{v:.2}"))?
            ))
        };
        let names: Vec<String> = runs
            .iter()
            .map(|r| r["run"].as_str().map(|s| display(s).to_string()))
            .collect::<Option<_>>()
            .ok_or_else(|| missing(format!("{scenario}: `run`")))?;
        let steps = runs.iter().map(|r| steps(r, scenario)).collect::<Result<Vec<_>, _>>()?;
        out.push_str(&format!(
            "| `{}.rrd` {what} | {} | {} | {} | {} | {} |\n",
            scenario.trim_end_matches(".json"),
            names.join(" / "),
            steps.join(" / "),
            mm_deg("final_flange_error_mm", "final_flange_error_deg")?,
            mm_deg("desired_pose_bias_mm", "desired_pose_bias_deg")?,
            mm_deg("rms_estimation_error_mm", "rms_estimation_error_deg")?,
        ));
    }
    Ok(out)
}

fn servo_laws(report: &Value) -> Result<String, TablesError> {
    let mut out = String::from(
        "| start | run | steps | camera's largest retreat | features' excursion towards the border | closest to the border | true error at the stop |\n|---|---|---|---|---|---|---|\n",
    );
    // the columns' values without their units: steps, retreat (mm), excursion (px),
    // border margin (px), true error (mm, °)
    let fields = |r: &Value, scenario: &str| -> Result<[String; 6], TablesError> {
        Ok([
            steps(r, scenario)?,
            format!("{:.1}", number(r, "max_retreat_mm", scenario)?),
            format!("{:.0}", number(r, "feature_excursion_px", scenario)?),
            format!("{:.0}", number(r, "min_border_margin_px", scenario)?),
            format!("{:.2}", number(r, "final_flange_error_mm", scenario)?),
            format!("{:.2}", number(r, "final_flange_error_deg", scenario)?),
        ])
    };
    let cells = |f: &[String; 6]| {
        [
            f[0].clone(),
            format!("{} mm", f[1]),
            format!("{} px", f[2]),
            format!("{} px", f[3]),
            format!("{} mm / {}°", f[4], f[5]),
        ]
    };
    // from the paper's start: one row, the laws' values side by side
    let scenario = "compare_servo_laws.json";
    let runs = pbvs_runs(report, scenario)?;
    let per_run = runs
        .iter()
        .map(|r| fields(r, scenario))
        .collect::<Result<Vec<_>, _>>()?;
    let column = |j: usize| joined(&per_run.iter().map(|f| f[j].clone()).collect::<Vec<_>>());
    let names: Vec<&str> = runs.iter().map(|r| display(r["run"].as_str().unwrap_or("?"))).collect();
    out.push_str(&format!(
        "| paper's start | {} | {} | {} mm | {} px | {} px | {} mm, {}° |\n",
        names.join(" / "),
        column(0),
        column(1),
        column(2),
        column(3),
        column(4),
        column(5)
    ));
    // turned about the optical axis: one row per law, the largest retreat and the smallest
    // excursion in bold
    let scenario = "compare_servo_laws_optical_axis.json";
    let runs = pbvs_runs(report, scenario)?;
    let retreat = |r: &Value| number(r, "max_retreat_mm", scenario);
    let excursion = |r: &Value| number(r, "feature_excursion_px", scenario);
    let most_retreat = runs.iter().filter_map(|r| retreat(r).ok()).fold(f64::MIN, f64::max);
    let least_excursion = runs.iter().filter_map(|r| excursion(r).ok()).fold(f64::MAX, f64::min);
    for (i, r) in runs.iter().enumerate() {
        let mut c = cells(&fields(r, scenario)?);
        if retreat(r)? == most_retreat {
            c[1] = format!("**{}**", c[1]);
        }
        if excursion(r)? == least_excursion {
            c[2] = format!("**{}**", c[2]);
        }
        let start = if i == 0 {
            "turned 150° about the optical axis"
        } else {
            ""
        };
        out.push_str(&format!(
            "| {start} | {} | {} |\n",
            display(r["run"].as_str().unwrap_or("?")),
            c.join(" | ")
        ));
    }
    Ok(out)
}

fn ekf_control_input(report: &Value) -> Result<String, TablesError> {
    let scenario = "ekf_control_input.json";
    let mut out = String::from("| run | steps | RMS estimation error | true error at the stop |\n|---|---|---|---|\n");
    for r in pbvs_runs(report, scenario)? {
        let name = match r["run"].as_str() {
            Some("ekf") => "EKF, constant velocity (the paper's)",
            Some(other) => display(other),
            None => return Err(missing(format!("{scenario}: `run`"))),
        };
        out.push_str(&format!(
            "| {name} | {} | {:.2} mm / {:.3}° | {:.2} mm / {:.2}° |\n",
            steps(r, scenario)?,
            number(r, "rms_estimation_error_mm", scenario)?,
            number(r, "rms_estimation_error_deg", scenario)?,
            number(r, "final_flange_error_mm", scenario)?,
            number(r, "final_flange_error_deg", scenario)?,
        ));
    }
    Ok(out)
}

/// A rate and its interval as percentages: `95 % [76–99]`.
fn rate_with_interval(cell: &Value, rate: &str, interval: &str, context: &str) -> Result<String, TablesError> {
    let p = number(cell, rate, context)?;
    let ci = cell[interval]
        .as_array()
        .filter(|a| a.len() == 2)
        .ok_or_else(|| missing(format!("{context}: `{interval}`")))?;
    let end = |i: usize| {
        ci[i]
            .as_f64()
            .ok_or_else(|| missing(format!("{context}: `{interval}[{i}]`")))
    };
    Ok(format!(
        "{:.0} % [{:.0}–{:.0}]",
        100.0 * p,
        100.0 * end(0)?,
        100.0 * end(1)?
    ))
}

/// The report's sweep: per estimator and noise level, converged and success with their
/// intervals, and the median final true error.
fn sweep(report: &Value) -> Result<String, TablesError> {
    let context = "the report's sweep";
    let summary = report["sweeps"]
        .as_array()
        .and_then(|s| s.first())
        .map(|s| &s["summary"])
        .ok_or_else(|| missing(context))?;
    let cells = summary["cells"]
        .as_array()
        .ok_or_else(|| missing(format!("{context}: `cells`")))?;
    let mut noise: Vec<f64> = Vec::new();
    let mut sources: Vec<&str> = Vec::new();
    for c in cells {
        let n = number(c, "noise_px", context)?;
        if !noise.contains(&n) {
            noise.push(n);
        }
        let s = c["estimator"]
            .as_str()
            .ok_or_else(|| missing(format!("{context}: `estimator`")))?;
        if !sources.contains(&s) {
            sources.push(s);
        }
    }
    let mut out = String::from("| in the loop |");
    for n in &noise {
        out.push_str(&format!(" σ = {n} px |"));
    }
    out.push_str(&format!("\n|---|{}\n", "---|".repeat(noise.len())));
    for s in &sources {
        out.push_str(&format!("| {} |", display(s)));
        for n in &noise {
            let c = cells
                .iter()
                .find(|c| c["estimator"].as_str() == Some(s) && c["noise_px"].as_f64() == Some(*n))
                .ok_or_else(|| missing(format!("{context}: the cell {s} at {n} px")))?;
            let error = match c["final_true_error_mm_median"].as_f64() {
                Some(e) => format!("{e:.2} mm"),
                None => "—".into(),
            };
            out.push_str(&format!(
                " {} / {} / {error} |",
                rate_with_interval(c, "converged_rate", "converged_ci95", context)?,
                rate_with_interval(c, "success_rate", "success_ci95", context)?,
            ));
        }
        out.push('\n');
    }
    Ok(out)
}

/// Every block of [`BLOCKS`], built from a report (`report.json` as JSON).
pub fn result_blocks(report: &Value) -> Result<Vec<(&'static str, String)>, TablesError> {
    Ok(vec![
        (BLOCKS[0], pose_estimation(report)?),
        (BLOCKS[1], pbvs(report)?),
        (BLOCKS[2], servo_laws(report)?),
        (BLOCKS[3], ekf_control_input(report)?),
        (BLOCKS[4], outliers(report)?),
        (BLOCKS[5], sweep(report)?),
    ])
}

/// The blocks of `document` (a file name of [`DOCUMENTS`]).
fn blocks_of(document: &str) -> Result<&'static [&'static str], String> {
    DOCUMENTS
        .iter()
        .find(|(name, _)| *name == document)
        .map(|(_, blocks)| *blocks)
        .ok_or_else(|| format!("{document}: not a page with generated tables of results"))
}

/// A page of the guide (`document`, a file name of [`DOCUMENTS`]) with its blocks
/// rewritten from the report.
pub fn rewrite(document: &str, text: &str, report: &Value) -> Result<String, String> {
    let names = blocks_of(document)?;
    let mut text = text.to_string();
    for (name, content) in result_blocks(report).map_err(|e| e.to_string())? {
        if names.contains(&name) {
            text = doc_tables::replace_block(&text, name, &content).map_err(|e| e.to_string())?;
        }
    }
    Ok(text)
}

/// The lines of a page of the guide that differ from the report's tables.
pub fn check(document: &str, text: &str, report: &Value) -> Result<Vec<BlockDifference>, String> {
    let names = blocks_of(document)?;
    let mut diffs = Vec::new();
    for (name, content) in result_blocks(report).map_err(|e| e.to_string())? {
        if names.contains(&name) {
            // the tables are text made from the committed report: they must match exactly
            diffs.extend(doc_tables::compare_block_exact(text, name, &content).map_err(|e| e.to_string())?);
        }
    }
    Ok(diffs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sig3_and_joined() {
        assert_eq!(sig3(4.314), "4.31");
        assert_eq!(sig3(21.34), "21.3");
        assert_eq!(joined(&["0 px".into(), "0 px".into()]), "0 px");
        assert_eq!(joined(&["1".into(), "2".into()]), "1 / 2");
    }

    #[test]
    fn a_missing_run_is_an_error_that_names_it() {
        let e = result_blocks(&serde_json::json!({"runs": []})).unwrap_err();
        assert!(e.to_string().contains("scenarios/paper_pose_estimation.json"), "{e}");
    }

    #[test]
    fn every_block_lives_in_exactly_one_page() {
        for b in BLOCKS {
            let pages = DOCUMENTS.iter().filter(|(_, blocks)| blocks.contains(&b)).count();
            assert_eq!(pages, 1, "{b}");
        }
        assert_eq!(DOCUMENTS.iter().map(|(_, b)| b.len()).sum::<usize>(), BLOCKS.len());
        assert!(blocks_of("README.md").is_err());
    }
}
