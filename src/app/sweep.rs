//! `vservo sweep`: run a sweep into its output folder — `trials.csv` (streamed, one row
//! per trial), `summary.json` and the summary recording `<name>.rrd` — each written under
//! a temporary name and renamed when complete. The paired comparisons of `summary.json`
//! are a second pass over the finished `trials.csv` ([`sweep::compare`]).

use super::AppError;
use crate::files::{check_writable, temporary_path, PartFile};
use crate::record::{self, Sink};
use crate::sim::sweep::{self, Sweep, SweepSummary, TrialOutcome};
use serde::Serialize;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How a sweep ran: not part of its results (they are the same whatever the threads).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepRunInfo {
    /// Worker threads.
    pub threads: usize,
    /// Wall time of the trials (s), writing the CSV included.
    pub wall_time_s: f64,
    /// Wall time of the second pass, the paired comparisons from `trials.csv` (s).
    pub compare_time_s: f64,
    /// Closed-loop steps simulated over all trials (0 for a pose-estimation sweep).
    pub steps_simulated: u64,
    /// Wall time per step times the threads (µs): what one step costs one core.
    pub core_time_per_step_us: Option<f64>,
}

/// `summary.json`: the summary and how it was made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SummaryFile<'a> {
    /// The results.
    #[serde(flatten)]
    pub summary: &'a SweepSummary,
    /// How the run went (machine-dependent).
    pub run: &'a SweepRunInfo,
}

/// What a sweep wrote.
#[derive(Debug, Clone)]
pub struct SweepOutput {
    /// The summary.
    pub summary: SweepSummary,
    /// How it ran.
    pub info: SweepRunInfo,
    /// `trials.csv`.
    pub trials_csv: PathBuf,
    /// `summary.json`.
    pub summary_json: PathBuf,
    /// The summary recording.
    pub recording: PathBuf,
}

/// The default output folder of a sweep: `recordings/<name>/`.
pub fn default_out_dir(sweep: &Sweep) -> PathBuf {
    PathBuf::from("recordings").join(&sweep.spec.name)
}

/// Run `sweep` on `threads` threads (`None`: one per core) into `out_dir`, telling
/// `progress` the trials done so far.
pub fn run_sweep(
    sweep: &Sweep,
    out_dir: &Path,
    threads: Option<usize>,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<SweepOutput, AppError> {
    run_sweep_with(sweep, out_dir, threads, progress, true)
}

/// [`run_sweep`]; with `run_info` false, `summary.json` holds the results only (not
/// how the run went: threads, wall times), and is left untouched when it already holds
/// them: what `vservo report` writes into a tracked folder.
pub fn run_sweep_with(
    sweep: &Sweep,
    out_dir: &Path,
    threads: Option<usize>,
    progress: &mut dyn FnMut(u64, u64),
    run_info: bool,
) -> Result<SweepOutput, AppError> {
    if threads == Some(0) {
        return Err(AppError::Input("--threads: expected at least 1".into()));
    }
    let trials_csv = out_dir.join("trials.csv");
    let summary_json = out_dir.join("summary.json");
    let recording = out_dir.join(format!("{}.rrd", sweep.spec.name));
    for p in [&trials_csv, &summary_json, &recording] {
        check_writable(p, true).map_err(AppError::Input)?;
    }
    let tmp = temporary_path(&trials_csv);
    let guard = PartFile::new(tmp.clone());
    let io = |e: std::io::Error| AppError::Run(format!("{}: {e}", trials_csv.display()));
    let mut csv = BufWriter::new(std::fs::File::create(&tmp).map_err(io)?);
    sweep.write_csv_header(&mut csv).map_err(io)?;
    let mut steps_simulated = 0u64;
    let clock = Instant::now();
    let summary = sweep::run(
        sweep,
        threads,
        &mut |row| {
            if let TrialOutcome::ClosedLoop(t) = &row.outcome {
                steps_simulated += t.steps as u64;
            }
            sweep
                .write_csv_row(&mut csv, row)
                .map_err(|e| format!("{}: {e}", trials_csv.display()))
        },
        progress,
    )
    .map_err(AppError::Run)?;
    let file = csv.into_inner().map_err(|e| io(e.into_error()))?;
    file.sync_all().map_err(io)?;
    drop(file);
    let wall_time_s = clock.elapsed().as_secs_f64();
    // the second pass: the paired comparisons, from the file just written
    let compare_clock = Instant::now();
    let mut summary = summary;
    let mut reader = std::io::BufReader::new(std::fs::File::open(&tmp).map_err(io)?);
    summary.comparisons = Some(sweep::compare::compare(sweep, &mut reader).map_err(AppError::Run)?);
    drop(reader);
    let compare_time_s = compare_clock.elapsed().as_secs_f64();
    std::fs::rename(&tmp, &trials_csv).map_err(io)?;
    guard.keep();
    let threads_used = threads.unwrap_or_else(rayon::current_num_threads);
    let info = SweepRunInfo {
        threads: threads_used,
        wall_time_s,
        compare_time_s,
        steps_simulated,
        core_time_per_step_us: (steps_simulated > 0)
            .then(|| wall_time_s * threads_used as f64 / steps_simulated as f64 * 1e6),
    };
    if run_info {
        let json = serde_json::to_string_pretty(&SummaryFile {
            summary: &summary,
            run: &info,
        })
        .map_err(|e| AppError::Run(e.to_string()))?;
        super::write_atomically(&summary_json, format!("{json}\n").as_bytes())?;
    } else {
        let json = serde_json::to_string_pretty(&summary).map_err(|e| AppError::Run(e.to_string()))?;
        super::write_if_changed(&summary_json, format!("{json}\n").as_bytes())?;
    }
    record::sweep::record(sweep, &summary, &summary.table(), &Sink::Save(recording.clone()))
        .map_err(|e| AppError::Run(e.to_string()))?;
    Ok(SweepOutput {
        summary,
        info,
        trials_csv,
        summary_json,
        recording,
    })
}

/// Load a sweep file; errors are bad input (exit code 2).
pub fn load(path: &Path) -> Result<Sweep, AppError> {
    Sweep::load(path).map_err(|e| AppError::Input(e.to_string()))
}

/// The scenario of closed-loop trial `index`, as pretty JSON: `vservo run` of it makes
/// the trial's run, to look at in the viewer.
pub fn trial_scenario_json(sweep: &Sweep, index: u64) -> Result<String, AppError> {
    if index >= sweep.trials() {
        return Err(AppError::Input(format!(
            "--trial: expected a trial index below {}, got {index}",
            sweep.trials()
        )));
    }
    let scenario = sweep.trial_scenario(index).map_err(AppError::Input)?;
    serde_json::to_string_pretty(&scenario).map_err(|e| AppError::Run(e.to_string()))
}
