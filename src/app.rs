//! What the command line does, as library functions: run a scenario into a recording
//! with its metrics, and estimate a pose from a user's correspondences. Ties the core
//! (`sim`) to the recorder (`record`).

use crate::estimate::{Method, Refine};
use crate::record::{self, Recording, Sink};
use crate::scenario::Scenario;
use crate::sim::metrics::{
    pose_estimation_metrics, ErrorAccumulator, PbvsAccumulator, PbvsMetrics, PoseEstimationMetrics,
};
use crate::sim::pbvs::{self, PbvsObserver, PbvsRunEnd, PbvsRunStart, PbvsSetup, PbvsStep};
use crate::sim::pose_estimation;
use crate::trace::Trace;
use serde::Serialize;
use std::path::PathBuf;

pub mod result_tables;
pub mod sweep;
pub mod verdict;

/// A failed command: bad input (exit code 2) or a failed run (exit code 1).
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The user's input is invalid (scenario, correspondences, options).
    #[error("{0}")]
    Input(String),
    /// The run failed (I/O, recording, simulation).
    #[error("{0}")]
    Run(String),
}

impl AppError {
    /// The process exit code: 2 for bad input, 1 for a failed run.
    pub fn exit_code(&self) -> i32 {
        match self {
            AppError::Input(_) => 2,
            AppError::Run(_) => 1,
        }
    }
}

/// The summary of a run: metrics and where the recording went.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum RunMetrics {
    /// The pose-estimation experiment's metrics.
    PoseEstimation(PoseEstimationMetrics),
    /// The PBVS experiment's metrics.
    Pbvs(PbvsMetrics),
}

impl RunMetrics {
    /// A plain-text table for the terminal.
    pub fn table(&self) -> String {
        self.table_with(true)
    }

    /// The table, with or without its wall-clock timing column.
    pub fn table_with(&self, timings: bool) -> String {
        match self {
            RunMetrics::PoseEstimation(m) => m.table_with(timings),
            RunMetrics::Pbvs(m) => m.table_with(timings),
        }
    }
}

/// How to run a scenario: where the recording goes, and an optional CSV trace.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// The recording's destination.
    pub sink: Sink,
    /// Write a CSV trace, one row per step, to this file.
    pub trace: Option<PathBuf>,
    /// Pace the run at wall-clock speed × this factor (`None`: as fast as possible);
    /// see [`crate::live::Pacer`]. Results are the same either way.
    pub realtime: Option<f64>,
    /// Stop the run at its next step when this flag is set (`vservo watch`).
    pub cancel: Option<crate::live::Cancel>,
}

impl RunOptions {
    /// Record to `sink`, with no trace, no pacing and no cancel flag.
    pub fn new(sink: Sink) -> RunOptions {
        RunOptions {
            sink,
            trace: None,
            realtime: None,
            cancel: None,
        }
    }
}

/// Run a scenario, record it to `sink`, and return its metrics and the file written.
pub fn run_scenario(scenario: &Scenario, sink: &Sink) -> Result<(RunMetrics, Option<PathBuf>), AppError> {
    run_scenario_with(scenario, &RunOptions::new(sink.clone()))
}

/// [`run_scenario`] with every option.
pub fn run_scenario_with(scenario: &Scenario, options: &RunOptions) -> Result<(RunMetrics, Option<PathBuf>), AppError> {
    run_scenario_with_status(scenario, options).map(|(m, written)| (m, written.map(|(path, _)| path)))
}

/// [`run_scenario_with`], also telling whether the file written was left as it was
/// because it already held the same content (see [`Recording::finish_with_status`]).
pub fn run_scenario_with_status(
    scenario: &Scenario,
    options: &RunOptions,
) -> Result<(RunMetrics, Option<(PathBuf, bool)>), AppError> {
    let sink = &options.sink;
    check_outputs(options)?;
    let pacer = crate::live::Pacer::new(options.realtime, options.cancel.clone());
    if scenario.pose_estimation.is_some() {
        let trace = match &options.trace {
            Some(p) => {
                Some(Trace::create(p, &Trace::pose_estimation_header(&scenario.estimators)).map_err(AppError::Input)?)
            }
            None => None,
        };
        let (m, path) = run_pose_estimation(scenario, sink, trace, pacer)?;
        return Ok((RunMetrics::PoseEstimation(m), path));
    }
    if let Some(spec) = &scenario.pbvs {
        let setup = pbvs::setup(scenario, spec, &scenario.name).map_err(|e| AppError::Input(e.to_string()))?;
        let trace = match &options.trace {
            Some(p) => Some(
                Trace::create(p, &Trace::pbvs_header(setup.start.joint_positions().len())).map_err(AppError::Input)?,
            ),
            None => None,
        };
        let (m, path) = run_pbvs(scenario, &setup, sink, trace, pacer)?;
        return Ok((RunMetrics::Pbvs(m), path));
    }
    Err(AppError::Input(format!(
        "scenario `{}` has no experiment section",
        scenario.name
    )))
}

fn run_pose_estimation(
    scenario: &Scenario,
    sink: &Sink,
    mut trace: Option<Trace>,
    mut pacer: crate::live::Pacer,
) -> Result<(PoseEstimationMetrics, Option<(PathBuf, bool)>), AppError> {
    use record::pose_estimation as rec_pe;
    let recording = Recording::open_identified(&scenario.name, &identity(scenario), sink, rec_pe::blueprint(scenario))
        .map_err(|e| AppError::Run(e.to_string()))?;
    let rec = &recording.rec;
    rec_pe::log_static(rec, scenario).map_err(|e| AppError::Run(e.to_string()))?;
    let target = scenario.target();
    let mut accumulators: Vec<(Method, ErrorAccumulator)> = scenario
        .estimators
        .iter()
        .map(|&m| (m, ErrorAccumulator::default()))
        .collect();
    let steps = pose_estimation::run(scenario, &mut |state| {
        pacer.pace(state.time)?;
        for (r, (_, acc)) in state.results.iter().zip(accumulators.iter_mut()) {
            match &r.outcome {
                Ok(est) => acc.add(
                    &est.camera_from_target,
                    &state.camera_from_target,
                    est.reprojection_rms_px,
                    r.elapsed_ns,
                ),
                Err(_) => acc.add_failure(),
            }
        }
        if let Some(t) = trace.as_mut() {
            t.pose_estimation_row(state)?;
        }
        rec_pe::log_step(rec, scenario, &target, state).map_err(String::from)
    })
    .map_err(|e| AppError::Run(e.to_string()))?;
    if let Some(t) = trace {
        t.finish().map_err(AppError::Run)?;
    }
    let metrics = pose_estimation_metrics(&scenario.name, steps, &accumulators);
    rec_pe::log_metrics(rec, &metrics).map_err(|e| AppError::Run(e.to_string()))?;
    let path = recording
        .finish_with_status()
        .map_err(|e| AppError::Run(e.to_string()))?;
    Ok((metrics, path))
}

/// What a recording is made from, for its fixed id: the scenario as JSON.
fn identity(scenario: &Scenario) -> String {
    serde_json::to_string(scenario).unwrap_or_else(|_| scenario.name.clone())
}

/// The recorder and the metrics, fed by the loop together.
struct PbvsSinks<'a> {
    recorder: record::pbvs::PbvsRecorder<'a>,
    metrics: PbvsAccumulator,
    trace: Option<Trace>,
    pacer: crate::live::Pacer,
}

impl PbvsObserver for PbvsSinks<'_> {
    fn run_start(&mut self, run: &PbvsRunStart) -> Result<(), String> {
        self.pacer.restart();
        self.metrics.run_start(run);
        self.recorder.run_start(run).map_err(String::from)
    }
    fn step(&mut self, run: &PbvsRunStart, step: &PbvsStep) -> Result<(), String> {
        self.pacer.pace(step.time)?;
        self.metrics.step(step);
        if let Some(t) = self.trace.as_mut() {
            t.pbvs_row(run, step)?;
        }
        self.recorder.step(run, step).map_err(String::from)
    }
    fn run_end(&mut self, run: &PbvsRunStart, end: &PbvsRunEnd) -> Result<(), String> {
        self.metrics.run_end(end);
        self.recorder.run_end(run, end).map_err(String::from)
    }
}

fn run_pbvs(
    scenario: &Scenario,
    setup: &PbvsSetup,
    sink: &Sink,
    trace: Option<Trace>,
    pacer: crate::live::Pacer,
) -> Result<(PbvsMetrics, Option<(PathBuf, bool)>), AppError> {
    let run_err = |e: String| AppError::Run(e);
    let recording = Recording::open_identified(
        &scenario.name,
        &identity(scenario),
        sink,
        record::pbvs::blueprint(scenario, setup),
    )
    .map_err(|e| run_err(e.to_string()))?;
    let (lower, upper) = match &setup.start {
        crate::robot::RobotModel::Arm(a) => (a.arm().limits().lower().to_vec(), a.arm().limits().upper().to_vec()),
        crate::robot::RobotModel::FreeFlyer(_) => (Vec::new(), Vec::new()),
    };
    let mut sinks = PbvsSinks {
        recorder: record::pbvs::PbvsRecorder::new(&recording.rec, scenario, setup)
            .map_err(|e| run_err(e.to_string()))?,
        metrics: PbvsAccumulator::new(lower, upper).with_image(scenario.camera.size()),
        trace,
        pacer,
    };
    pbvs::run(scenario, setup, &mut sinks).map_err(run_err)?;
    if let Some(t) = sinks.trace.take() {
        t.finish().map_err(AppError::Run)?;
    }
    let metrics = PbvsMetrics {
        scenario: scenario.name.clone(),
        runs: sinks.metrics.runs,
    };
    record::log_metrics_markdown(&recording.rec, &metrics.table_with(false), &metrics)
        .map_err(|e| run_err(e.to_string()))?;
    let path = recording.finish_with_status().map_err(|e| run_err(e.to_string()))?;
    Ok((metrics, path))
}

pub use crate::correspondences::{EstimateInput, EstimateOutput, EstimatedPose};

/// Parse `vservo estimate` input; `source` names it in errors.
pub fn parse_estimate_input(text: &str, source: &str) -> Result<EstimateInput, AppError> {
    crate::correspondences::parse_estimate_input(text, source).map_err(AppError::Input)
}

/// Run one estimator on a user's correspondences ([`crate::correspondences::estimate`]);
/// `source` names the input in errors.
pub fn estimate(
    method: Method,
    refine: Refine,
    input: &EstimateInput,
    source: &str,
) -> Result<EstimateOutput, AppError> {
    crate::correspondences::estimate(method, refine, input).map_err(|e| AppError::Input(format!("{source}: {e}")))
}

/// Run a scenario once per estimator in one recording: the scenario's own estimator
/// list is replaced (PBVS: one run each from the same start and seed, plus the truth).
pub fn compare(
    scenario: &mut Scenario,
    methods: &[Method],
    sink: &Sink,
) -> Result<(RunMetrics, Option<PathBuf>), AppError> {
    if methods.is_empty() {
        return Err(AppError::Input("--estimators: expected at least one estimator".into()));
    }
    if scenario.pbvs.as_ref().is_some_and(|p| !p.runs.is_empty()) {
        return Err(AppError::Input(format!(
            "{}: pbvs.runs: `compare` makes one run per estimator, and this scenario lists its own runs; edit their `estimator`s instead",
            scenario.name
        )));
    }
    scenario.estimators = methods.to_vec();
    scenario.name = format!("{}_compare", scenario.name);
    if let Some(p) = scenario.pbvs.as_mut() {
        p.include_truth = true;
    }
    scenario
        .validate(&scenario.name)
        .map_err(|e| AppError::Input(e.to_string()))?;
    run_scenario(scenario, sink)
}

/// How each estimator differs from the first one compared: errors (pose estimation) or
/// steps and final flange error (PBVS).
pub fn differences_table(metrics: &RunMetrics) -> String {
    let mut out = String::new();
    match metrics {
        RunMetrics::PoseEstimation(m) => {
            let mut names = m.estimators.keys();
            let Some(first) = names.next() else {
                return out;
            };
            let base = &m.estimators[first];
            out.push_str(&format!("RMS error minus {first}'s (mm, degrees; negative = better)\n"));
            out.push_str(&format!(
                "{:<15} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
                "estimator", "X", "Y", "Z", "roll", "pitch", "yaw"
            ));
            for name in names {
                let (a, b) = (m.estimators[name].rms_error.to_array(), base.rms_error.to_array());
                out.push_str(&format!("{name:<15}"));
                for i in 0..6 {
                    out.push_str(&format!(" {:>+9.3}", a[i] - b[i]));
                }
                out.push('\n');
            }
        }
        RunMetrics::Pbvs(m) => {
            let Some(base) = m.runs.first() else {
                return out;
            };
            out.push_str(&format!(
                "against the `{}` run (negative = fewer steps / smaller error)\n",
                base.run
            ));
            out.push_str(&format!(
                "{:<10} {:>8} {:>14} {:>14} {:>16}\n",
                "run", "Δsteps", "Δflange mm", "Δflange deg", "Δest. RMS mm"
            ));
            for r in &m.runs[1..] {
                out.push_str(&format!(
                    "{:<10} {:>+8} {:>+14.4} {:>+14.4} {:>+16.3}\n",
                    r.run,
                    r.steps as i64 - base.steps as i64,
                    r.final_flange_error_mm - base.final_flange_error_mm,
                    r.final_flange_error_deg - base.final_flange_error_deg,
                    r.rms_estimation_error_mm - base.rms_estimation_error_mm
                ));
            }
        }
    }
    out
}

/// The paper's report: the scenario files, in order, and what each shows.
pub const REPORT_SCENARIOS: [(&str, &str); 10] = [
    (
        "paper_pose_estimation.json",
        "Figures 5–10: the pose along a camera path, truth against POSIT, the EKF and EPnP",
    ),
    (
        "paper_pbvs_posit_epnp.json",
        "Figures 11–16 as the paper draws them: POSIT and EPnP servoed from the same start with the same noise, overlaid against the desired pose",
    ),
    (
        "paper_pbvs_posit.json",
        "Figures 11–16: the PBVS loop on the Catalyst-5T with POSIT",
    ),
    (
        "paper_pbvs_epnp.json",
        "Figures 11–16: the PBVS loop on the Catalyst-5T with EPnP",
    ),
    (
        "paper_pbvs_ekf.json",
        "The paper's future work: the PBVS loop with the EKF",
    ),
    (
        "compare_pbvs_estimators.json",
        "Every estimator and the truth in the loop from the same start, overlaid",
    ),
    (
        "compare_servo_laws.json",
        "The paper's PBVS, c*Mc, IBVS and 2½-D from the paper's start with the same noise, overlaid",
    ),
    (
        "compare_servo_laws_optical_axis.json",
        "The textbook case, a start turned 150° about the optical axis: IBVS's retreat, PBVS's feature excursion, 2½-D doing neither",
    ),
    (
        "ekf_control_input.json",
        "The EKF with the commanded camera motion as control input against the constant-velocity EKF and EPnP, with and without latency",
    ),
    (
        "noise_outliers.json",
        "The paper's path with 10 % outliers: RANSAC rejects them, the least-squares estimators are pulled by them",
    ),
];

/// The report's sweeps: the files, in order, and what each shows. Small, so CI
/// regenerates them within its time; `vservo sweep scenarios/sweep_paper.json` is the
/// full closed-loop sweep.
pub const REPORT_SWEEPS: [(&str, &str); 1] = [(
    "sweep_report.json",
    "A small Monte-Carlo sweep: every estimator and the truth in the loop from 20 random starts at 0–2 px",
)];

/// One sweep in `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReportSweep {
    /// The sweep file.
    pub sweep: String,
    /// What it shows.
    pub shows: String,
    /// Its summary recording, relative to the report folder.
    pub recording: String,
    /// Its `trials.csv`, relative to the report folder.
    pub trials_csv: String,
    /// Its summary (`summary.json` without the machine-dependent run figures).
    pub summary: crate::sim::sweep::SweepSummary,
}

/// The relative tolerance within which regenerated metrics must match the committed
/// ones (the one place it is stated). Runs are deterministic, so on the same platform
/// they match exactly; the margin covers other CPUs' floating-point libraries.
/// Wall-time metrics (`*time_us`) are never compared.
pub const METRICS_TOLERANCE: f64 = 1e-6;

/// One run in `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReportRun {
    /// The scenario file.
    pub scenario: String,
    /// What it shows.
    pub shows: String,
    /// The recording, relative to the report folder.
    pub recording: String,
    /// The run's summary metrics.
    pub metrics: RunMetrics,
}

/// `recordings/report.json`: an index a program can read.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// What wrote it.
    pub generator: String,
    /// Every figure of the paper: its recording, view origin and series entity paths
    /// (Figures 11–16 once per PBVS recording).
    pub figures: Vec<record::pose_estimation::FigureEntry>,
    /// Every run with its metrics.
    pub runs: Vec<ReportRun>,
    /// The sweeps ([`REPORT_SWEEPS`]) with their summaries.
    pub sweeps: Vec<ReportSweep>,
    /// The recordings left untouched because the run reproduced their content.
    #[serde(skip)]
    pub unchanged: Vec<String>,
}

/// The report's file of wall-clock timings, beside `report.json` and not tracked by
/// git: timings change from run to run, results do not.
pub const TIMINGS_FILE: &str = "timings.json";

/// Run the paper's scenarios from `scenario_dir` into `out_dir`, write `report.json`
/// (results only), `timings.json` (the same with the wall-clock timings, and how each
/// sweep ran) and
/// `README.md` there, and return the report. A recording, `report.json` or `README.md`
/// whose content the run reproduces is left untouched, so a clean checkout stays clean. `progress` is told each scenario as
/// it starts (index, count, file name).
pub fn report(
    scenario_dir: &std::path::Path,
    out_dir: &std::path::Path,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Report, AppError> {
    std::fs::create_dir_all(out_dir).map_err(|e| AppError::Input(format!("{}: {e}", out_dir.display())))?;
    let mut report = Report {
        generator: format!("vservo {}", env!("CARGO_PKG_VERSION")),
        figures: Vec::new(),
        runs: Vec::new(),
        sweeps: Vec::new(),
        unchanged: Vec::new(),
    };
    let n = REPORT_SCENARIOS.len() + REPORT_SWEEPS.len();
    let mut pose_figures_drawn = false;
    for (i, (file, shows)) in REPORT_SCENARIOS.iter().enumerate() {
        progress(i, n, file);
        let path = scenario_dir.join(file);
        let scenario = Scenario::load(&path).map_err(|e| AppError::Input(e.to_string()))?;
        let recording = format!("{}.rrd", scenario.name);
        let options = RunOptions::new(Sink::Save(out_dir.join(&recording)));
        let (metrics, written) = run_scenario_with_status(&scenario, &options)?;
        if written.is_some_and(|(_, unchanged)| unchanged) {
            report.unchanged.push(recording.clone());
        }
        // Figures 5–10 are the first pose-estimation run's (the paper's path without
        // outliers); later ones are in the report for their metrics
        if scenario.pose_estimation.is_some() && !pose_figures_drawn {
            pose_figures_drawn = true;
            report.figures.extend(record::pose_estimation::figure_entries(
                &scenario.estimators,
                &recording,
            ));
        }
        if let Some(spec) = &scenario.pbvs {
            let setup = pbvs::setup(&scenario, spec, file).map_err(|e| AppError::Input(e.to_string()))?;
            report.figures.extend(record::pbvs::figure_entries(&setup, &recording));
        }
        report.runs.push(ReportRun {
            scenario: format!("scenarios/{file}"),
            shows: shows.to_string(),
            recording,
            metrics,
        });
    }
    let mut sweep_runs = Vec::new();
    for (i, (file, shows)) in REPORT_SWEEPS.iter().enumerate() {
        progress(REPORT_SCENARIOS.len() + i, n, file);
        let sweep = sweep::load(&scenario_dir.join(file))?;
        let name = sweep.spec.name.clone();
        // summary.json without the run's wall times, which go to timings.json
        let out = sweep::run_sweep_with(&sweep, &out_dir.join(&name), None, &mut |_, _| {}, false)?;
        sweep_runs.push((format!("scenarios/{file}"), out.info));
        report.sweeps.push(ReportSweep {
            sweep: format!("scenarios/{file}"),
            shows: shows.to_string(),
            recording: format!("{name}/{name}.rrd"),
            trials_csv: format!("{name}/trials.csv"),
            summary: out.summary,
        });
    }
    progress(n, n, "report.json");
    let full = serde_json::to_string_pretty(&report)
        .map(|j| format!("{j}\n"))
        .map_err(|e| AppError::Run(e.to_string()))?;
    let results = without_timings(&full)?;
    let timings = serde_json::to_string_pretty(&serde_json::json!({
        "report": serde_json::to_value(&report).map_err(|e| AppError::Run(e.to_string()))?,
        "sweep_runs": sweep_runs
            .iter()
            .map(|(sweep, run)| serde_json::json!({ "sweep": sweep, "run": run }))
            .collect::<Vec<_>>(),
    }))
    .map(|j| format!("{j}\n"))
    .map_err(|e| AppError::Run(e.to_string()))?;
    write_if_changed(&out_dir.join("report.json"), results.as_bytes())?;
    write_atomically(&out_dir.join(TIMINGS_FILE), timings.as_bytes())?;
    write_if_changed(&out_dir.join("README.md"), report_readme(&report).as_bytes())?;
    Ok(report)
}

/// Pretty-printed JSON without its timing fields (`…time_us`), the other fields in
/// their order (a `serde_json::Value` would sort them).
fn without_timings(pretty: &str) -> Result<String, AppError> {
    let is_timing = |line: &str| {
        let t = line.trim_start();
        t.starts_with('"') && t.split_once("\":").is_some_and(|(key, _)| key.ends_with("time_us"))
    };
    let mut kept: Vec<String> = Vec::new();
    for line in pretty.lines() {
        if is_timing(line) {
            // the last field of its object: the one before loses its comma
            if !line.trim_end().ends_with(',') {
                if let Some(prev) = kept.last_mut() {
                    if let Some(stripped) = prev.strip_suffix(',') {
                        *prev = stripped.to_string();
                    }
                }
            }
            continue;
        }
        kept.push(line.to_string());
    }
    let out = kept.join("\n") + "\n";
    // the same content as removing the fields from the parsed JSON, or an error
    let parse = |text: &str| serde_json::from_str::<serde_json::Value>(text).map_err(|e| AppError::Run(e.to_string()));
    let mut expected = parse(pretty)?;
    record::strip_timings(&mut expected);
    if parse(&out)? != expected {
        return Err(AppError::Run("report.json: could not remove the timings".into()));
    }
    Ok(out)
}

/// Write a file unless it already holds exactly these bytes (atomically when it writes).
pub fn write_if_changed(path: &std::path::Path, bytes: &[u8]) -> Result<(), AppError> {
    if std::fs::read(path).is_ok_and(|old| old == bytes) {
        return Ok(());
    }
    write_atomically(path, bytes)
}

/// The report folder's README: a table of figure, what it shows, file, view, key metrics.
pub fn report_readme(report: &Report) -> String {
    let mut out = String::from(
        "# vservo report recordings\n\nRegenerate with `vservo report` (this folder). See them in a browser \
         with `vservo view` (all of them) or `vservo view FILE.rrd`, nothing to install; or with the native \
         viewer, `rerun FILE.rrd` (`pip install rerun-sdk==0.36.3`). `report.json` indexes the same \
         figures for programs; `timings.json` (not tracked) adds the wall-clock timings of the last run.\n\n| figure | what it shows | file | view (entity origin) | key metrics |\n|---|---|---|---|---|\n",
    );
    for f in &report.figures {
        let run = report.runs.iter().find(|r| r.recording == f.recording);
        let key = run.map(|r| key_metrics(&r.metrics)).unwrap_or_default();
        let shows = run.map(|r| r.shows.as_str()).unwrap_or("");
        out.push_str(&format!(
            "| {} | {} — {} | `{}` | `{}` | {} |\n",
            f.figure, f.title, shows, f.recording, f.view_origin, key
        ));
    }
    if !report.sweeps.is_empty() {
        out.push_str("\n| sweep | what it shows | recording | trials | trials per cell |\n|---|---|---|---|---|\n");
        for s in &report.sweeps {
            out.push_str(&format!(
                "| `{}` | {} | `{}` (and `{}`) | {} | {} |\n",
                s.sweep, s.shows, s.recording, s.trials_csv, s.summary.trials, s.summary.trials_per_cell
            ));
        }
    }
    out
}

fn key_metrics(m: &RunMetrics) -> String {
    match m {
        RunMetrics::PoseEstimation(p) => p
            .estimators
            .iter()
            .map(|(name, e)| {
                format!(
                    "{name}: RMS X/Z {:.2}/{:.2} mm, roll {:.2}°",
                    e.rms_error.x_mm, e.rms_error.z_mm, e.rms_error.roll_deg
                )
            })
            .collect::<Vec<_>>()
            .join("; "),
        RunMetrics::Pbvs(p) => p
            .runs
            .iter()
            .map(|r| {
                format!(
                    "{}: {} in {} steps, flange {:.2} mm / {:.3}°",
                    r.run, r.stop, r.steps, r.final_flange_error_mm, r.final_flange_error_deg
                )
            })
            .collect::<Vec<_>>()
            .join("; "),
    }
}

/// Check that every recording of a report reads back with every figure's series whole:
/// one finite value per step of its run.
pub fn verify_report(report: &Report, dir: &std::path::Path) -> Result<(), AppError> {
    for run in &report.runs {
        let path = dir.join(&run.recording);
        let summary = record::readback::read_recording(&path).map_err(AppError::Run)?;
        if summary.blueprints == 0 {
            return Err(AppError::Run(format!("{}: no blueprint", path.display())));
        }
        for fig in report.figures.iter().filter(|f| f.recording == run.recording) {
            for (series, entity) in &fig.series {
                let values = summary.scalars.get(entity).ok_or_else(|| {
                    AppError::Run(format!(
                        "{}: figure {} has no series `{series}` ({entity})",
                        path.display(),
                        fig.figure
                    ))
                })?;
                let expected = match &run.metrics {
                    RunMetrics::PoseEstimation(m) => m.steps,
                    RunMetrics::Pbvs(m) => {
                        let own = m.runs.iter().find(|r| r.run == *series).map(|r| r.steps);
                        own.unwrap_or_else(|| m.runs.iter().map(|r| r.steps).max().unwrap_or(0))
                    }
                };
                if values.len() != expected || values.iter().any(|(_, v)| !v.is_finite()) {
                    return Err(AppError::Run(format!(
                        "{}: figure {} series `{series}` has {} values (expected {expected}, all finite)",
                        path.display(),
                        fig.figure,
                        values.len()
                    )));
                }
            }
        }
    }
    Ok(())
}

/// Check that every sweep recording of a report reads back with a blueprint and one
/// finite value per noise level in each of its plotted series.
pub fn verify_report_sweeps(report: &Report, dir: &std::path::Path) -> Result<(), AppError> {
    for s in &report.sweeps {
        let path = dir.join(&s.recording);
        let summary = record::readback::read_recording(&path).map_err(AppError::Run)?;
        if summary.blueprints == 0 {
            return Err(AppError::Run(format!("{}: no blueprint", path.display())));
        }
        let noise_levels: std::collections::BTreeSet<i64> = s
            .summary
            .crlb
            .iter()
            .map(|b| record::sweep::noise_mpx(b.noise_px))
            .collect();
        let series = summary
            .other_timelines
            .get(record::sweep::NOISE_TIMELINE)
            .ok_or_else(|| AppError::Run(format!("{}: no plot against noise", path.display())))?;
        for (entity, values) in series {
            let at: std::collections::BTreeSet<i64> = values.iter().map(|(t, _)| *t).collect();
            if !at.is_subset(&noise_levels) || values.iter().any(|(_, v)| !v.is_finite()) {
                return Err(AppError::Run(format!(
                    "{}: series {entity} has values off the noise levels or not finite",
                    path.display()
                )));
            }
        }
        if !series
            .keys()
            .any(|e| e.contains("/success_rate/") || e.contains("/translation_mm/"))
        {
            return Err(AppError::Run(format!(
                "{}: no success-rate or error series",
                path.display()
            )));
        }
    }
    Ok(())
}

/// Compare a report's metrics with a committed `report.json`: every number must agree
/// within [`METRICS_TOLERANCE`] (relative), wall times excepted. Returns the differences.
pub fn compare_reports(report: &Report, committed: &serde_json::Value) -> Result<Vec<String>, AppError> {
    let fresh = serde_json::to_value(report).map_err(|e| AppError::Run(e.to_string()))?;
    let mut diffs = Vec::new();
    compare_values("", &fresh["runs"], &committed["runs"], &mut diffs);
    compare_values("", &fresh["figures"], &committed["figures"], &mut diffs);
    compare_values("", &fresh["sweeps"], &committed["sweeps"], &mut diffs);
    Ok(diffs)
}

fn compare_values(path: &str, a: &serde_json::Value, b: &serde_json::Value, diffs: &mut Vec<String>) {
    use serde_json::Value;
    if path.ends_with("time_us") {
        return;
    }
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap_or(f64::NAN), y.as_f64().unwrap_or(f64::NAN));
            if !((x - y).abs() <= METRICS_TOLERANCE * x.abs().max(y.abs()).max(1e-9)) {
                diffs.push(format!("{path}: {x} now, {y} committed"));
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            // wall times are not results (and `report.json` no longer holds them)
            let (x, y) = (without_timing_keys(x), without_timing_keys(y));
            for (k, v) in &x {
                match y.get(k) {
                    Some(w) => compare_values(&format!("{path}.{k}"), v, w, diffs),
                    None => diffs.push(format!("{path}.{k}: not in the committed report")),
                }
            }
            for k in y.keys().filter(|k| !x.contains_key(*k)) {
                diffs.push(format!("{path}.{k}: only in the committed report"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                diffs.push(format!("{path}: {} entries now, {} committed", x.len(), y.len()));
            }
            for (i, (v, w)) in x.iter().zip(y).enumerate() {
                compare_values(&format!("{path}[{i}]"), v, w, diffs);
            }
        }
        (x, y) if x == y => {}
        (x, y) => diffs.push(format!("{path}: {x} now, {y} committed")),
    }
}

fn without_timing_keys(map: &serde_json::Map<String, serde_json::Value>) -> serde_json::Map<String, serde_json::Value> {
    map.iter()
        .filter(|(k, _)| !k.ends_with("time_us"))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect()
}

/// Write a file under a temporary name beside it and rename it when complete, so a
/// failed run never leaves a truncated file under the final name.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> Result<(), AppError> {
    crate::files::write_atomically(path, bytes).map_err(AppError::Run)
}

/// Check, before anything is simulated, that the run's output files can be written:
/// the recording (its folder is created if missing) and the trace (its folder must
/// exist). An unwritable path is bad input (exit code 2), reported in one line.
pub fn check_outputs(options: &RunOptions) -> Result<(), AppError> {
    if let Sink::Save(p) = &options.sink {
        crate::files::check_writable(p, true).map_err(AppError::Input)?;
    }
    if let Some(p) = &options.trace {
        crate::files::check_writable(p, false).map_err(AppError::Input)?;
        if let Sink::Save(r) = &options.sink {
            if r == p {
                return Err(AppError::Input(format!(
                    "{}: the trace and the recording would be the same file",
                    p.display()
                )));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timings_leave_report_json_and_the_order_of_the_rest_stays() {
        let pretty = serde_json::to_string_pretty(&serde_json::json!({
            "b": {"steps": 3, "median_time_us": 1.5},
            "a": [{"median_step_time_us": 2, "x": 1}, {"y": [1, 2], "z_time_us": 0}]
        }))
        .unwrap();
        let out = without_timings(&pretty).unwrap();
        assert!(!out.contains("time_us"), "{out}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"b": {"steps": 3}, "a": [{"x": 1}, {"y": [1, 2]}]})
        );
        // the fields keep their order (json! sorts keys: "a" before "b")
        assert!(out.find("\"a\"").unwrap() < out.find("\"b\"").unwrap());
        let struct_order = "{\n  \"z\": 1,\n  \"t_time_us\": 2,\n  \"a\": 3\n}";
        assert_eq!(
            without_timings(struct_order).unwrap(),
            "{\n  \"z\": 1,\n  \"a\": 3\n}\n"
        );
    }

    #[test]
    fn comparing_reports_ignores_timings_present_on_one_side_only() {
        let mut diffs = Vec::new();
        let fresh = serde_json::json!({"runs": [{"steps": 51, "median_step_time_us": 7.0}]});
        let committed = serde_json::json!({"runs": [{"steps": 51}]});
        compare_values("", &fresh, &committed, &mut diffs);
        assert!(diffs.is_empty(), "{diffs:?}");
        let changed = serde_json::json!({"runs": [{"steps": 52}]});
        compare_values("", &fresh, &changed, &mut diffs);
        assert_eq!(diffs.len(), 1, "{diffs:?}");
    }
}
