//! The `vservo` command line: parses options, loads a scenario, calls the library,
//! reports errors as one line and a non-zero exit code (2 bad input, 1 failed run).

use clap::{ArgGroup, Args, Parser, Subcommand};
use std::io::{IsTerminal, Read};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vservo::app::{self, AppError};
use vservo::estimate::{Method, Refine};
use vservo::live;
use vservo::record::view::{ServeConfig, DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT};
use vservo::record::{Sink, DEFAULT_CONNECT_URL};
use vservo::scenario::Scenario;

#[derive(Parser)]
#[command(
    name = "vservo",
    version,
    about = "Visual-servoing simulator: pose estimators and PBVS on the CRS Catalyst-5T, recorded to Rerun"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Where to serve Rerun's web viewer (`view`, `--serve`).
#[derive(Args, Clone)]
struct WebArgs {
    /// The web viewer's HTTP port on 127.0.0.1.
    #[arg(long, value_name = "PORT", default_value_t = DEFAULT_WEB_PORT)]
    web_port: u16,
    /// The port of the gRPC proxy the viewer reads the recordings from.
    #[arg(long, value_name = "PORT", default_value_t = DEFAULT_GRPC_PORT)]
    grpc_port: u16,
    /// Do not open a browser; only print the URL.
    #[arg(long)]
    no_open: bool,
}

impl WebArgs {
    fn config(&self) -> ServeConfig {
        ServeConfig {
            web_port: self.web_port,
            grpc_port: self.grpc_port,
            open_browser: !self.no_open,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario and write its Rerun recording and metrics.
    #[command(after_help = "Example:\n  vservo run scenarios/paper_pose_estimation.json\n  \
        (writes recordings/paper_pose_estimation.rrd; open it with `rerun recordings/paper_pose_estimation.rrd`)")]
    Run {
        /// The scenario file (JSON).
        scenario: PathBuf,
        /// The recording to write (default: recordings/<scenario file name>.rrd).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Also write the metrics as JSON to this file.
        #[arg(long, value_name = "FILE")]
        metrics: Option<PathBuf>,
        /// Start a Rerun viewer and stream to it instead of saving a file.
        #[arg(long, conflicts_with_all = ["out", "connect"])]
        spawn: bool,
        /// Stream to a running Rerun viewer instead of saving a file.
        #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = DEFAULT_CONNECT_URL, conflicts_with = "out")]
        connect: Option<String>,
        /// Stream to Rerun's web viewer, served by vservo (open the printed URL), instead
        /// of saving a file; serves until Ctrl-C.
        #[arg(long, conflicts_with_all = ["out", "spawn", "connect"])]
        serve: bool,
        #[command(flatten)]
        web: WebArgs,
        /// Pace the run at wall-clock speed × FACTOR [default: 1 with --spawn, --connect
        /// or --serve, off when saving a file; 0 turns it off].
        #[arg(long, value_name = "FACTOR", num_args = 0..=1, default_missing_value = "1", value_parser = live::parse_factor)]
        realtime: Option<f64>,
        /// Write a CSV trace, one row per step (columns in docs/commands.md).
        #[arg(long, value_name = "FILE.csv")]
        trace: Option<PathBuf>,
        /// Override the scenario's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Do not print the metrics table.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Run a scenario, then again each time its file is saved, each run a new recording.
    #[command(
        after_help = "Example:\n  vservo watch scenarios/paper_pbvs_epnp.json --spawn\n  \
        (edit the gain in the file and save it: the new run plays in the viewer beside the earlier ones)\n  \
        vservo watch my_scenario.json --out-dir /tmp/runs\n  \
        (writes /tmp/runs/my_scenario-001.rrd, then -002.rrd, … one per save)",
        group(ArgGroup::new("output").required(true).args(["spawn", "connect", "serve", "out_dir"]))
    )]
    Watch {
        /// The scenario file (JSON).
        scenario: PathBuf,
        /// Start a Rerun viewer (or use the one running) and stream every run to it.
        #[arg(long)]
        spawn: bool,
        /// Stream every run to Rerun's web viewer, served by vservo (open the printed URL).
        #[arg(long)]
        serve: bool,
        #[command(flatten)]
        web: WebArgs,
        /// Stream every run to a running Rerun viewer.
        #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = DEFAULT_CONNECT_URL)]
        connect: Option<String>,
        /// Save every run to DIR/<scenario file name>-001.rrd, -002.rrd, …
        #[arg(long, value_name = "DIR")]
        out_dir: Option<PathBuf>,
        /// Pace each run at wall-clock speed × FACTOR [default: 1 with --spawn,
        /// --connect or --serve, off with --out-dir; 0 turns it off].
        #[arg(long, value_name = "FACTOR", num_args = 0..=1, default_missing_value = "1", value_parser = live::parse_factor)]
        realtime: Option<f64>,
        /// Override the scenario's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Stop after N completed runs (for scripts and tests).
        #[arg(long, value_name = "N")]
        max_runs: Option<usize>,
        /// Do not print the metrics tables.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Run one scenario once per estimator into one recording (curves overlaid) and
    /// print how the estimators differ.
    #[command(
        after_help = "Example:\n  vservo compare scenarios/paper_pbvs_epnp.json --estimators posit,epnp,ekf\n  \
        (writes recordings/paper_pbvs_epnp_compare.rrd)"
    )]
    Compare {
        /// The scenario file (JSON).
        scenario: PathBuf,
        /// Comma-separated estimators: posit, posit-centroid, epnp, epnp-gn, ekf.
        #[arg(long, value_delimiter = ',', default_value = "posit,epnp,ekf")]
        estimators: Vec<String>,
        /// The recording to write (default: recordings/<scenario file name>_compare.rrd).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Override the scenario's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Print only the differences table.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Run the paper's scenarios (Figures 5–16) and write their recordings and report.json.
    #[command(
        after_help = "Example:\n  vservo report            (writes recordings/*.rrd and recordings/report.json)\n  vservo report --out-dir /tmp/report\n  vservo report --docs docs   (also rewrites the guide's tables of results)"
    )]
    Report {
        /// Where to write the recordings and report.json.
        #[arg(long, value_name = "DIR", default_value = "recordings")]
        out_dir: PathBuf,
        /// Where the paper's scenario files are.
        #[arg(long, value_name = "DIR", default_value = "scenarios")]
        scenarios: PathBuf,
        /// Print nothing but errors.
        #[arg(long, short)]
        quiet: bool,
        /// Read every recording back and check each figure's series (one value per step).
        #[arg(long)]
        verify: bool,
        /// Fail when the metrics differ from this committed report.json.
        #[arg(long, value_name = "REPORT_JSON")]
        compare: Option<PathBuf>,
        /// Rewrite the tables of measured results in the guide's pages in this folder
        /// (docs/paper.md, laws.md, estimators.md; between their `<!-- generated:… -->`
        /// markers) from the report.
        #[arg(long, value_name = "DIR")]
        docs: Option<PathBuf>,
    },
    /// Repeat the closed loop (or the estimators alone) over a grid of estimators, laws,
    /// pixel noise, outliers and random starts; write trials.csv, summary.json and a
    /// summary recording.
    #[command(after_help = "Example:\n  vservo sweep scenarios/sweep_paper.json\n  \
        (writes recordings/paper_sweep/trials.csv, summary.json and paper_sweep.rrd)\n  \
        vservo sweep scenarios/sweep_paper.json --trial 17 > trial.json && vservo run trial.json\n  \
        (trial 17, row 17 of trials.csv counting from 0, as a scenario to record and view)")]
    Sweep {
        /// The sweep file (JSON).
        sweep: PathBuf,
        /// Where to write trials.csv, summary.json and the recording [default: recordings/<name>].
        #[arg(long, value_name = "DIR")]
        out_dir: Option<PathBuf>,
        /// Worker threads [default: one per core]; the results do not depend on it.
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
        /// Print nothing but errors.
        #[arg(long, short)]
        quiet: bool,
        /// Print the scenario of closed-loop trial N (from 0) instead of running the sweep.
        #[arg(long, value_name = "N")]
        trial: Option<u64>,
    },
    /// Show recordings in a browser, with nothing to install: serves Rerun's web viewer
    /// (embedded in vservo) with the files loaded, until Ctrl-C.
    #[command(
        after_help = "Example:\n  vservo view                 (the report's recordings, recordings/*.rrd)\n  \
        vservo view recordings/paper_pbvs_posit_epnp.rrd --no-open\n  \
        (prints http://127.0.0.1:9090/?url=…; open it in any browser)"
    )]
    View {
        /// The recordings to show [default: those listed in RECORDINGS/report.json].
        files: Vec<PathBuf>,
        /// The report folder whose recordings are shown when no file is named.
        #[arg(long, value_name = "DIR", default_value = "recordings")]
        recordings: PathBuf,
        #[command(flatten)]
        web: WebArgs,
    },
    /// Test the paper's three claims (POSIT, the EKF's r and q, estimation in the PBVS loop)
    /// and rewrite the generated tables of docs/verdict.md with what they measure.
    #[command(
        after_help = "Example:\n  vservo verdict            (about half a minute on 2 cores: rewrites docs/verdict.md, \
        writes recordings/verdict/*.rrd and verdict.json)\n  \
        vservo verdict --check --out-dir /tmp/verdict\n  \
        (fails, exit code 1, when docs/verdict.md no longer says what the studies measure)"
    )]
    Verdict {
        /// Where to write the recordings and verdict.json.
        #[arg(long, value_name = "DIR", default_value = "recordings/verdict")]
        out_dir: PathBuf,
        /// Compare the document's tables with the regenerated ones instead of rewriting them.
        #[arg(long)]
        check: bool,
        /// Print nothing but errors.
        #[arg(long, short)]
        quiet: bool,
        /// The document whose generated tables are rewritten or checked.
        #[arg(long, value_name = "FILE", default_value = "docs/verdict.md")]
        doc: PathBuf,
        /// Where the scenarios the studies start from are.
        #[arg(long, value_name = "DIR", default_value = "scenarios")]
        scenarios: PathBuf,
    },
    /// Estimate a pose from your own 2-D–3-D correspondences; prints JSON.
    #[command(
        after_help = "Input: {\"camera\": {\"fx\": 600, \"fy\": 600, \"cx\": 640, \"cy\": 512}, \
        \"object_points\": [[x, y, z], ...], \"image_points\": [[u, v], ...]} and optionally \
        \"estimator_params\" as in a scenario (e.g. {\"ransac\": {\"threshold_px\": 3}}).\n\
        Examples:\n  vservo estimate --method sqpnp --input points.json\n  \
        vservo estimate --method epnp --refine lm --input points.json\n  \
        cat points.json | vservo estimate --method ransac --input -"
    )]
    Estimate {
        /// posit, posit-centroid, epnp, epnp-gn, sqpnp, ippe (planar targets; prints the
        /// second pose as "alternative") or ransac (outliers; prints "inliers").
        #[arg(long)]
        method: String,
        /// lm: refine the pose by Levenberg–Marquardt on the reprojection error (RANSAC:
        /// on its inliers, its default); none: the input's `estimator_params` decide.
        #[arg(long, value_name = "lm|none", default_value = "none")]
        refine: String,
        /// The input file, or `-` for standard input.
        #[arg(long, value_name = "FILE")]
        input: PathBuf,
    },
}

fn main() -> ExitCode {
    // Behave like other command-line tools when the reader of our output goes away
    // (`vservo estimate … | head`): end quietly instead of panicking on a broken pipe.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    match execute(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", vservo::scenario::one_line(&e.to_string()));
            ExitCode::from(e.exit_code() as u8)
        }
    }
}

fn default_out(scenario: &Path) -> PathBuf {
    let stem = scenario
        .file_stem()
        .map(|s| s.to_os_string())
        .unwrap_or_else(|| "run".into());
    let mut name = stem;
    name.push(".rrd");
    PathBuf::from("recordings").join(name)
}

fn execute(command: Command) -> Result<(), AppError> {
    match command {
        Command::Run {
            scenario: path,
            out,
            metrics,
            spawn,
            connect,
            serve,
            web,
            realtime,
            trace,
            seed,
            quiet,
        } => {
            let mut scenario = Scenario::load(&path).map_err(|e| AppError::Input(e.to_string()))?;
            for w in scenario.warnings() {
                eprintln!("warning: {}: {}", path.display(), vservo::scenario::one_line(&w));
            }
            if let Some(seed) = seed {
                scenario.seed = seed;
            }
            let sink = if spawn {
                Sink::Spawn
            } else if serve {
                Sink::Serve(web.config())
            } else if let Some(url) = connect {
                Sink::Connect(url)
            } else {
                Sink::Save(out.unwrap_or_else(|| default_out(&path)))
            };
            for p in metrics.iter().chain(trace.iter()) {
                check_writable(p)?;
            }
            let realtime = live::realtime_factor(realtime, !matches!(sink, Sink::Save(_)));
            let options = app::RunOptions {
                sink,
                trace,
                realtime,
                cancel: None,
            };
            if serve {
                // streams, then serves until Ctrl-C (which may end the run early)
                if let Some(run_metrics) = live::serve_run(&scenario, &options)? {
                    if !quiet {
                        print!("{}", run_metrics.table());
                    }
                }
                return Ok(());
            }
            let (run_metrics, written) = app::run_scenario_with(&scenario, &options)?;
            if !quiet {
                print!("{}", run_metrics.table());
            }
            if let Some(m) = &metrics {
                let json = serde_json::to_string_pretty(&run_metrics).map_err(|e| AppError::Run(e.to_string()))?;
                app::write_atomically(m, json.as_bytes())?;
            }
            if let Some(p) = written {
                if !quiet {
                    println!("wrote {}", p.display());
                }
            }
            Ok(())
        }
        Command::Watch {
            scenario,
            spawn,
            serve,
            web,
            connect,
            out_dir,
            realtime,
            seed,
            max_runs,
            quiet,
        } => {
            let output = match (spawn, connect, out_dir) {
                _ if serve => live::WatchOutput::Stream(Sink::Serve(web.config())),
                (true, _, _) => live::WatchOutput::Stream(Sink::Spawn),
                (_, Some(url), _) => live::WatchOutput::Stream(Sink::Connect(url)),
                (_, _, Some(dir)) => live::WatchOutput::OutDir(dir),
                _ => return Err(AppError::Input("give --spawn, --connect or --out-dir".into())),
            };
            let streaming = matches!(output, live::WatchOutput::Stream(_));
            if serve {
                if !scenario.is_file() {
                    return Err(AppError::Input(format!("{}: no such file", scenario.display())));
                }
                live::start_serving(&web.config())?;
            }
            let result = live::watch(&live::WatchOptions {
                scenario,
                output,
                realtime: live::realtime_factor(realtime, streaming),
                seed,
                max_runs,
                quiet,
            });
            vservo::record::view::stop_shared();
            result
        }
        Command::View { files, recordings, web } => {
            let files = if files.is_empty() {
                vservo::record::view::report_recordings(&recordings).map_err(AppError::Input)?
            } else {
                files
            };
            live::view(&files, &web.config())
        }
        Command::Compare {
            scenario: path,
            estimators,
            out,
            seed,
            quiet,
        } => {
            let mut scenario = Scenario::load(&path).map_err(|e| AppError::Input(e.to_string()))?;
            let methods = estimators
                .iter()
                .map(|e| e.trim().parse::<Method>())
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| AppError::Input(format!("--estimators: {e}")))?;
            if let Some(seed) = seed {
                scenario.seed = seed;
            }
            let out = out.unwrap_or_else(|| {
                let stem = path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                PathBuf::from("recordings").join(format!("{stem}_compare.rrd"))
            });
            let (metrics, written) = app::compare(&mut scenario, &methods, &Sink::Save(out))?;
            if !quiet {
                print!("{}", metrics.table());
            }
            print!("{}", app::differences_table(&metrics));
            if let (Some(p), false) = (written, quiet) {
                println!("wrote {}", p.display());
            }
            Ok(())
        }
        Command::Report {
            out_dir,
            scenarios,
            quiet,
            verify,
            compare,
            docs,
        } => {
            let committed = match &compare {
                Some(p) => {
                    let text = std::fs::read_to_string(p)
                        .map_err(|e| AppError::Input(format!("{}: cannot read: {e}", p.display())))?;
                    Some(
                        serde_json::from_str::<serde_json::Value>(&text)
                            .map_err(|e| AppError::Input(format!("{}: {e}", p.display())))?,
                    )
                }
                None => None,
            };
            // a progress bar on a terminal; plain lines otherwise; nothing with --quiet
            let bar = (!quiet && std::io::stdout().is_terminal()).then(|| {
                let bar = indicatif::ProgressBar::new((app::REPORT_SCENARIOS.len() + app::REPORT_SWEEPS.len()) as u64);
                if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}") {
                    bar.set_style(style);
                }
                bar
            });
            let report = app::report(&scenarios, &out_dir, &mut |i, n, name| match &bar {
                Some(bar) => {
                    bar.set_position(i as u64);
                    bar.set_message(name.to_string());
                }
                None if !quiet && i < n => println!("[{}/{n}] {name}", i + 1),
                None => {}
            })?;
            if let Some(bar) = bar {
                bar.finish_and_clear();
            }
            if !quiet {
                for run in &report.runs {
                    print!("{}", run.metrics.table());
                }
                println!(
                    "{} recordings in {} ({} unchanged: the run reproduced their content), {} and {} (timings)",
                    report.runs.len(),
                    out_dir.display(),
                    report.unchanged.len(),
                    out_dir.join("report.json").display(),
                    out_dir.join(app::TIMINGS_FILE).display()
                );
            }
            if verify {
                app::verify_report(&report, &out_dir)?;
                app::verify_report_sweeps(&report, &out_dir)?;
                if !quiet {
                    println!("verified: every figure's series reads back with one finite value per step");
                }
            }
            if let (Some(committed), Some(p)) = (&committed, &compare) {
                let diffs = app::compare_reports(&report, committed)?;
                if !diffs.is_empty() {
                    return Err(AppError::Run(format!(
                        "the metrics differ from {} beyond the tolerance {} ({} differences; first: {})",
                        p.display(),
                        app::METRICS_TOLERANCE,
                        diffs.len(),
                        diffs[0]
                    )));
                }
                if !quiet {
                    println!(
                        "the metrics match {} (tolerance {})",
                        p.display(),
                        app::METRICS_TOLERANCE
                    );
                }
            }
            if let Some(dir) = &docs {
                let value = serde_json::to_value(&report).map_err(|e| AppError::Run(e.to_string()))?;
                for (page, _) in app::result_tables::DOCUMENTS {
                    let p = dir.join(page);
                    let text = std::fs::read_to_string(&p)
                        .map_err(|e| AppError::Input(format!("{}: cannot read: {e}", p.display())))?;
                    let new = app::result_tables::rewrite(page, &text, &value)
                        .map_err(|e| AppError::Input(format!("{}: {e}", p.display())))?;
                    let changed = new != text;
                    app::write_if_changed(&p, new.as_bytes())?;
                    if !quiet {
                        let what = if changed { "rewrote" } else { "unchanged:" };
                        println!("{what} the tables of measured results in {}", p.display());
                    }
                }
            }
            Ok(())
        }
        Command::Sweep {
            sweep: path,
            out_dir,
            threads,
            quiet,
            trial,
        } => {
            let sweep = app::sweep::load(&path)?;
            if let Some(index) = trial {
                println!("{}", app::sweep::trial_scenario_json(&sweep, index)?);
                return Ok(());
            }
            let out_dir = out_dir.unwrap_or_else(|| app::sweep::default_out_dir(&sweep));
            // a progress bar on a terminal; nothing otherwise
            let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
                let bar = indicatif::ProgressBar::new(sweep.trials());
                if let Ok(style) =
                    indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} trials, {elapsed} (ETA {eta})")
                {
                    bar.set_style(style);
                }
                bar
            });
            let out = app::sweep::run_sweep(&sweep, &out_dir, threads, &mut |done, _| {
                if let Some(bar) = &bar {
                    bar.set_position(done);
                }
            })?;
            if let Some(bar) = bar {
                bar.finish_and_clear();
            }
            if !quiet {
                print!("{}", out.summary.table());
                let per_step = out
                    .info
                    .core_time_per_step_us
                    .map(|us| format!(", {us:.2} µs per step per core"))
                    .unwrap_or_default();
                println!(
                    "{} trials in {:.2} s on {} threads{per_step}; the comparisons from trials.csv in {:.2} s",
                    out.summary.trials, out.info.wall_time_s, out.info.threads, out.info.compare_time_s
                );
                for p in [&out.trials_csv, &out.summary_json, &out.recording] {
                    println!("wrote {}", p.display());
                }
            }
            Ok(())
        }
        Command::Verdict {
            out_dir,
            check,
            quiet,
            doc,
            scenarios,
        } => {
            let options = app::verdict::VerdictOptions {
                doc: doc.clone(),
                scenarios,
                out_dir,
                check,
                config: vservo::study::VerdictConfig::standard(),
            };
            let mut step = 0;
            let out = app::verdict::run(&options, &mut |name| {
                step += 1;
                if !quiet {
                    println!("[{step}/3] {name}");
                }
            })?;
            if !quiet {
                if let Some(words) = vservo::study::report::summary(&out.verdict) {
                    for (claim, word) in words {
                        println!("claim {claim}: {}", word.as_str());
                    }
                }
                println!("the studies took {:.1} s", out.studies_s);
                for p in out.recordings.iter().chain(std::iter::once(&out.json)) {
                    println!("wrote {}", p.display());
                }
            }
            if check {
                if !out.differences.is_empty() {
                    if !quiet {
                        for d in out.differences.iter().take(10) {
                            eprintln!("{d}");
                        }
                    }
                    return Err(app::verdict::check_failure(&doc, &out.differences));
                }
                if !quiet {
                    println!(
                        "{} says what the studies measure (tolerance {})",
                        doc.display(),
                        vservo::study::report::CHECK_TOLERANCE
                    );
                }
            } else if !quiet {
                if out.rewritten {
                    println!("rewrote the tables of {}", doc.display());
                } else {
                    println!("{} was up to date", doc.display());
                }
            }
            Ok(())
        }
        Command::Estimate { method, refine, input } => {
            let method: Method = method
                .parse()
                .map_err(|e: String| AppError::Input(format!("--method: {e}")))?;
            let refine: Refine = refine
                .parse()
                .map_err(|e: String| AppError::Input(format!("--refine: {e}")))?;
            let (text, source) = if input.as_os_str() == "-" {
                let mut s = String::new();
                if std::io::stdin().is_terminal() {
                    eprintln!("reading correspondences from standard input (end with Ctrl-D)");
                }
                std::io::stdin()
                    .read_to_string(&mut s)
                    .map_err(|e| AppError::Input(format!("<stdin>: {e}")))?;
                (s, "<stdin>".to_string())
            } else {
                let s = std::fs::read_to_string(&input)
                    .map_err(|e| AppError::Input(format!("{}: cannot read: {e}", input.display())))?;
                (s, input.display().to_string())
            };
            let parsed = app::parse_estimate_input(&text, &source)?;
            let out = app::estimate(method, refine, &parsed, &source)?;
            let json = serde_json::to_string_pretty(&out).map_err(|e| AppError::Run(e.to_string()))?;
            println!("{json}");
            Ok(())
        }
    }
}

/// Fail before the run when an output's folder cannot be written.
fn check_writable(path: &Path) -> Result<(), AppError> {
    vservo::files::check_writable(path, false).map_err(AppError::Input)
}
