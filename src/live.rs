//! Interactive use: pace a run at wall-clock speed ([`Pacer`]), re-run a scenario
//! each time its file is saved ([`watch`]), and serve recordings to a browser
//! ([`view`], [`serve_run`]; Rerun's web viewer, `record::view`).
//!
//! Nothing here touches the simulation core: the pacer is called from the per-step
//! plumbing in [`crate::app`], after a step is simulated and before it is recorded, so
//! the viewer receives the step of simulated time `t` at wall time `t / factor` after
//! the run's first step. Pacing only sleeps; it never changes a result.

use crate::app::{self, AppError, RunOptions};
use crate::record::{self, RecordError, Sink};
use crate::scenario::Scenario;
use notify::{EventKind, RecursiveMode};
use notify_debouncer_full::{new_debouncer, DebounceEventResult};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The error message of a run that was cancelled (by Ctrl-C or a new save) mid-way.
pub const CANCELLED: &str = "cancelled";

/// How long the watcher waits for a file's events to settle before running again.
pub const DEBOUNCE: Duration = Duration::from_millis(150);

/// The longest a cancellable pacer sleeps before it looks at its [`Cancel`] flag again.
const CANCEL_CHECK: Duration = Duration::from_millis(50);

/// A flag that asks a running scenario to stop at its next step; clones share it.
#[derive(Debug, Clone, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A new flag, not set.
    pub fn new() -> Cancel {
        Cancel::default()
    }
    /// Ask the run to stop.
    pub fn set(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    /// Clear the flag before the next run.
    pub fn reset(&self) {
        self.0.store(false, Ordering::SeqCst);
    }
    /// True when a stop was asked for.
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

impl PartialEq for Cancel {
    /// Two flags are equal when they are the same flag.
    fn eq(&self, other: &Cancel) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

/// Paces a run so that simulated time advances at wall-clock speed × `factor`, and
/// stops it when its [`Cancel`] flag is set. Without a factor it only checks the flag.
///
/// Deadlines are absolute (the run's first step, plus simulated time / factor), so a
/// slow step is caught up by the next ones and a 10 s run takes 10 s, not 10 s plus
/// the time spent simulating and recording.
#[derive(Debug, Clone)]
pub struct Pacer<C: Clock = WallClock> {
    factor: Option<f64>,
    cancel: Option<Cancel>,
    origin: Option<(Instant, f64)>,
    clock: C,
}

/// What a [`Pacer`] reads the time from and sleeps on: the wall clock ([`WallClock`]),
/// or a test's clock.
pub trait Clock {
    /// The current instant.
    fn now(&self) -> Instant;
    /// Block for `duration`.
    fn sleep(&self, duration: Duration);
}

/// The system's monotonic clock and `std::thread::sleep`.
#[derive(Debug, Clone, Copy, Default)]
pub struct WallClock;

impl Clock for WallClock {
    fn now(&self) -> Instant {
        Instant::now()
    }
    fn sleep(&self, duration: Duration) {
        std::thread::sleep(duration)
    }
}

impl Pacer {
    /// A pacer at `factor` × wall-clock speed (`None`: as fast as possible), stopping
    /// the run when `cancel` is set.
    pub fn new(factor: Option<f64>, cancel: Option<Cancel>) -> Pacer {
        Pacer::with_clock(factor, cancel, WallClock)
    }
}

impl<C: Clock> Pacer<C> {
    /// [`Pacer::new`] on another clock.
    pub fn with_clock(factor: Option<f64>, cancel: Option<Cancel>, clock: C) -> Pacer<C> {
        Pacer {
            factor: factor.filter(|f| f.is_finite() && *f > 0.0),
            cancel,
            origin: None,
            clock,
        }
    }

    /// The pacing factor, when the run is paced.
    pub fn factor(&self) -> Option<f64> {
        self.factor
    }

    /// A new run begins: its first step sets the clock again.
    pub fn restart(&mut self) {
        self.origin = None;
    }

    /// The wall-clock instant at which the step of simulated time `time` is due
    /// (`None` when the run is not paced, or when that instant is too far away to
    /// represent). The first call after [`Pacer::new`] or [`Pacer::restart`] makes
    /// its step due now.
    pub fn deadline(&mut self, time: f64) -> Option<Instant> {
        let factor = self.factor?;
        let clock = &self.clock;
        let (start, t0) = *self.origin.get_or_insert_with(|| (clock.now(), time));
        let ahead = ((time - t0) / factor).max(0.0);
        // absurd factors (1e-300) give deadlines past what an Instant holds: no wait
        Duration::try_from_secs_f64(ahead)
            .ok()
            .and_then(|d| start.checked_add(d))
    }

    /// Wait (sleeping, never spinning) until the step of simulated time `time` is due;
    /// fails with [`CANCELLED`] when the run was asked to stop.
    pub fn pace(&mut self, time: f64) -> Result<(), String> {
        self.check()?;
        let Some(deadline) = self.deadline(time) else {
            return Ok(());
        };
        loop {
            let now = self.clock.now();
            if now >= deadline {
                return Ok(());
            }
            let left = deadline - now;
            match &self.cancel {
                Some(_) => self.clock.sleep(left.min(CANCEL_CHECK)),
                None => self.clock.sleep(left),
            }
            self.check()?;
        }
    }

    fn check(&self) -> Result<(), String> {
        match &self.cancel {
            Some(c) if c.is_set() => Err(CANCELLED.to_string()),
            _ => Ok(()),
        }
    }
}

/// The pacing factor of a run: the one asked for with `--realtime` (0 turns pacing
/// off), else 1 when streaming to a viewer and none when only saving a file.
pub fn realtime_factor(asked: Option<f64>, streaming: bool) -> Option<f64> {
    match asked {
        Some(f) if f > 0.0 => Some(f),
        Some(_) => None,
        None if streaming => Some(1.0),
        None => None,
    }
}

/// Parse a `--realtime` factor: a finite number ≥ 0 (0: as fast as possible).
pub fn parse_factor(text: &str) -> Result<f64, String> {
    let f: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("`{text}` is not a number (expected a factor such as 1, 0.5 or 4)"))?;
    if !f.is_finite() || f < 0.0 {
        return Err(format!("`{text}`: expected a finite factor ≥ 0 (0 turns pacing off)"));
    }
    Ok(f)
}

/// Where `vservo watch` sends each run.
#[derive(Debug, Clone, PartialEq)]
pub enum WatchOutput {
    /// Stream every run to a viewer ([`Sink::Spawn`] or [`Sink::Connect`]), each as a
    /// new recording with the same blueprint.
    Stream(Sink),
    /// Save every run to `DIR/<scenario file name>-NNN.rrd`, numbered from 001 (or on
    /// from the highest number already in the folder).
    OutDir(PathBuf),
}

/// The options of `vservo watch`.
#[derive(Debug, Clone, PartialEq)]
pub struct WatchOptions {
    /// The scenario file to run and watch.
    pub scenario: PathBuf,
    /// Where the recordings go.
    pub output: WatchOutput,
    /// The pacing factor (see [`realtime_factor`]).
    pub realtime: Option<f64>,
    /// Override the scenario's seed.
    pub seed: Option<u64>,
    /// Stop after this many completed runs (for tests and scripts).
    pub max_runs: Option<usize>,
    /// Do not print the metrics tables.
    pub quiet: bool,
}

/// What the watcher and the Ctrl-C handler tell the watch loop.
enum Event {
    /// The scenario file changed.
    Changed,
    /// Ctrl-C.
    Interrupted,
    /// The watcher failed.
    Failed(String),
}

/// The Ctrl-C handler, installed once per process; later watches share its flags.
struct Interrupt {
    interrupted: Arc<AtomicBool>,
    cancel: Cancel,
    events: std::sync::Mutex<Option<mpsc::Sender<Event>>>,
}

static INTERRUPT: std::sync::OnceLock<Result<Arc<Interrupt>, String>> = std::sync::OnceLock::new();

fn interrupt_handler() -> Result<Arc<Interrupt>, AppError> {
    INTERRUPT
        .get_or_init(|| {
            let state = Arc::new(Interrupt {
                interrupted: Arc::new(AtomicBool::new(false)),
                cancel: Cancel::new(),
                events: std::sync::Mutex::new(None),
            });
            let handler = state.clone();
            ctrlc::set_handler(move || {
                if handler.interrupted.swap(true, Ordering::SeqCst) {
                    // a second Ctrl-C: the run did not stop, leave at once
                    std::process::exit(130);
                }
                handler.cancel.set();
                if let Ok(events) = handler.events.lock() {
                    if let Some(tx) = events.as_ref() {
                        let _ = tx.send(Event::Interrupted);
                    }
                }
            })
            .map_err(|e| format!("cannot handle Ctrl-C: {e}"))?;
            Ok(state)
        })
        .clone()
        .map_err(AppError::Run)
}

/// The flag Ctrl-C sets (it also stops a paced run at its next step): installs the
/// handler and clears the flag.
pub fn interrupt_flag() -> Result<Cancel, AppError> {
    let interrupt = interrupt_handler()?;
    interrupt.interrupted.store(false, Ordering::SeqCst);
    interrupt.cancel.reset();
    Ok(interrupt.cancel.clone())
}

/// Block until Ctrl-C; at once if it was pressed since [`interrupt_flag`].
pub fn wait_for_interrupt() -> Result<(), AppError> {
    let interrupt = interrupt_handler()?;
    let (tx, rx) = mpsc::channel::<Event>();
    *interrupt
        .events
        .lock()
        .map_err(|_| AppError::Run("Ctrl-C handler poisoned".into()))? = Some(tx);
    if !interrupt.interrupted.load(Ordering::SeqCst) {
        // only the handler sends; it keeps its sender, so this waits for Ctrl-C
        let _ = rx.recv();
    }
    if let Ok(mut events) = interrupt.events.lock() {
        *events = None;
    }
    Ok(())
}

/// `vservo view`: serve Rerun's web viewer with these recordings (it opens on the
/// first), print its URL, and serve until Ctrl-C. Every file is read before anything starts: an unreadable one
/// is bad input (exit code 2), as is a port in use.
#[cfg(feature = "web")]
pub fn view(files: &[PathBuf], config: &record::view::ServeConfig) -> Result<(), AppError> {
    if files.is_empty() {
        return Err(AppError::Input("no recordings to show".into()));
    }
    let mut recordings = Vec::with_capacity(files.len());
    for file in files {
        recordings.push(record::view::read_messages(file).map_err(AppError::Input)?);
    }
    let stop = interrupt_flag()?;
    let server = record::view::shared(config).map_err(|e| AppError::Input(e.to_string()))?;
    // the viewer shows the recording it received last: the first named, sent last
    for messages in recordings.into_iter().rev() {
        server.send(messages);
    }
    drop(server);
    println!(
        "serving {} recording{} in Rerun's web viewer: {}",
        files.len(),
        if files.len() == 1 { "" } else { "s" },
        config.viewer_url()
    );
    println!("(Ctrl-C to stop)");
    if !stop.is_set() {
        wait_for_interrupt()?;
    }
    record::view::stop_shared();
    println!("stopped serving");
    Ok(())
}

/// `vservo view` without feature `web`.
#[cfg(not(feature = "web"))]
pub fn view(_: &[PathBuf], _: &record::view::ServeConfig) -> Result<(), AppError> {
    Err(AppError::Input(
        "this vservo was built without feature `web` (no embedded web viewer); rebuild with default features".into(),
    ))
}

/// Start the web viewer of `--serve` (a port in use is bad input) and say where it is.
#[cfg(feature = "web")]
pub fn start_serving(config: &record::view::ServeConfig) -> Result<(), AppError> {
    record::view::shared(config).map_err(|e| AppError::Input(e.to_string()))?;
    println!("serving Rerun's web viewer: {}", config.viewer_url());
    Ok(())
}

/// `--serve` without feature `web`.
#[cfg(not(feature = "web"))]
pub fn start_serving(_: &record::view::ServeConfig) -> Result<(), AppError> {
    view(&[], &record::view::ServeConfig::default()).map(|_| ())
}

/// `vservo run … --serve`: stream the run to the web viewer (started here), then keep
/// serving it until Ctrl-C; Ctrl-C during the run stops the run and the server.
pub fn serve_run(scenario: &Scenario, options: &RunOptions) -> Result<Option<app::RunMetrics>, AppError> {
    let Sink::Serve(config) = &options.sink else {
        return app::run_scenario_with(scenario, options).map(|(m, _)| Some(m));
    };
    start_serving(config)?;
    let stop = interrupt_flag()?;
    let mut options = options.clone();
    options.cancel = Some(stop.clone());
    let result = app::run_scenario_with(scenario, &options);
    let metrics = match result {
        Ok((metrics, _)) => Some(metrics),
        Err(_) if stop.is_set() => None,
        Err(e) => {
            record::view::stop_shared();
            return Err(e);
        }
    };
    if metrics.is_some() {
        println!("the run is in the browser; Ctrl-C to stop serving");
        wait_for_interrupt()?;
    }
    record::view::stop_shared();
    println!("stopped serving");
    Ok(metrics)
}

/// The number after which the next recording of `stem` in `dir` is numbered.
fn highest_index(dir: &Path, stem: &str) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let number = name.strip_prefix(stem)?.strip_prefix('-')?.strip_suffix(".rrd")?;
            number.parse::<usize>().ok()
        })
        .max()
        .unwrap_or(0)
}

/// The recording file of run `index` (from 1) of `stem` in `dir`.
pub fn numbered_recording(dir: &Path, stem: &str, index: usize) -> PathBuf {
    dir.join(format!("{stem}-{index:03}.rrd"))
}

/// Run a scenario, then run it again each time its file is saved, until Ctrl-C (or
/// `max_runs` completed runs). Each run is a new recording; an invalid edit prints its
/// one-line error and the watch goes on; a save during a run stops it and starts the
/// new one. Prints the metrics table after each run.
pub fn watch(options: &WatchOptions) -> Result<(), AppError> {
    let path = &options.scenario;
    if !path.is_file() {
        return Err(AppError::Input(format!("{}: no such file", path.display())));
    }
    if options.output == WatchOutput::Stream(Sink::Spawn) && !record::viewer_on_path() {
        return Err(AppError::Run(
            RecordError::NoViewer("no `rerun` executable on PATH".into()).to_string(),
        ));
    }
    if let WatchOutput::OutDir(dir) = &options.output {
        std::fs::create_dir_all(dir).map_err(|e| AppError::Input(format!("{}: {e}", dir.display())))?;
    }
    let file_name = path
        .file_name()
        .ok_or_else(|| AppError::Input(format!("{}: not a file name", path.display())))?
        .to_os_string();
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    let parent = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let parent = parent
        .canonicalize()
        .map_err(|e| AppError::Input(format!("{}: {e}", parent.display())))?;

    let interrupt = interrupt_handler()?;
    interrupt.interrupted.store(false, Ordering::SeqCst);
    let cancel = interrupt.cancel.clone();
    let (tx, rx) = mpsc::channel::<Event>();
    *interrupt
        .events
        .lock()
        .map_err(|_| AppError::Run("Ctrl-C handler poisoned".into()))? = Some(tx.clone());

    // watch the folder, not the file: editors save by writing another file and renaming it
    let watcher_tx = tx.clone();
    let watcher_cancel = cancel.clone();
    let wanted = file_name.clone();
    // the file's content when the latest run started: an event that leaves it unchanged
    // (a second notification of one save, an editor touching the file) runs nothing
    let last_run: Arc<Mutex<Option<Vec<u8>>>> = Arc::new(Mutex::new(None));
    let watcher_last_run = last_run.clone();
    let watched_file = options.scenario.clone();
    let mut debouncer = new_debouncer(DEBOUNCE, None, move |result: DebounceEventResult| match result {
        Ok(events) => {
            // a write, a rename onto the file, a new file; not a read (our own loading)
            let saved = events.iter().any(|e| {
                matches!(e.kind, EventKind::Create(_) | EventKind::Modify(_))
                    && e.paths.iter().any(|p| p.file_name() == Some(wanted.as_os_str()))
            });
            let unchanged = saved
                && watcher_last_run
                    .lock()
                    .map(|last| last.is_some() && *last == std::fs::read(&watched_file).ok())
                    .unwrap_or(false);
            if saved && !unchanged {
                watcher_cancel.set();
                let _ = watcher_tx.send(Event::Changed);
            }
        }
        Err(errors) => {
            let message = errors.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("; ");
            let _ = watcher_tx.send(Event::Failed(message));
        }
    })
    .map_err(|e| AppError::Run(format!("cannot watch {}: {e}", parent.display())))?;
    debouncer
        .watch(&parent, RecursiveMode::NonRecursive)
        .map_err(|e| AppError::Run(format!("cannot watch {}: {e}", parent.display())))?;
    drop(tx);

    println!(
        "watching {}: it runs again each time you save it (Ctrl-C to stop)",
        path.display()
    );
    let mut next_index = match &options.output {
        WatchOutput::OutDir(dir) => highest_index(dir, &stem) + 1,
        WatchOutput::Stream(_) => 1,
    };
    let mut completed = 0usize;
    let result = 'watch: loop {
        // the saves already seen are in this run: forget their events (Ctrl-C ends it)
        for ev in rx.try_iter() {
            match ev {
                Event::Changed => {}
                Event::Interrupted => break 'watch Ok(()),
                Event::Failed(e) => break 'watch Err(AppError::Run(format!("watching {}: {e}", path.display()))),
            }
        }
        cancel.reset();
        if interrupt.interrupted.load(Ordering::SeqCst) {
            break Ok(());
        }
        if let Ok(mut last) = last_run.lock() {
            *last = std::fs::read(&options.scenario).ok();
        }
        match run_once(options, &stem, next_index, &cancel) {
            Ok(()) => {
                completed += 1;
                next_index += 1;
                if options.max_runs.is_some_and(|n| completed >= n) {
                    break Ok(());
                }
            }
            Err(_) if interrupt.interrupted.load(Ordering::SeqCst) => break Ok(()),
            Err(_) if cancel.is_set() => {
                println!("{} changed: running it again", path.display());
                continue;
            }
            Err(e) => eprintln!("error: {e}"),
        }
        println!("waiting for changes to {} (Ctrl-C to stop)", path.display());
        // block until a save or Ctrl-C; the loop's top takes the events queued behind it
        match rx.recv() {
            Ok(Event::Changed) => {}
            Ok(Event::Interrupted) => break Ok(()),
            Ok(Event::Failed(e)) => break Err(AppError::Run(format!("watching {}: {e}", path.display()))),
            Err(_) => break Err(AppError::Run("the file watcher stopped".into())),
        }
    };
    if let Ok(mut events) = interrupt.events.lock() {
        *events = None;
    }
    drop(debouncer);
    if result.is_ok() && interrupt.interrupted.load(Ordering::SeqCst) {
        println!("stopped watching {}", path.display());
    }
    result
}

/// One run of a watch: load the file, run it into its recording, print the metrics.
fn run_once(options: &WatchOptions, stem: &str, index: usize, cancel: &Cancel) -> Result<(), AppError> {
    let mut scenario = Scenario::load(&options.scenario).map_err(|e| AppError::Input(e.to_string()))?;
    if let Some(seed) = options.seed {
        scenario.seed = seed;
    }
    let (sink, file) = match &options.output {
        WatchOutput::Stream(sink) => (sink.clone(), None),
        WatchOutput::OutDir(dir) => {
            let file = numbered_recording(dir, stem, index);
            (Sink::Save(file.clone()), Some(file))
        }
    };
    let run_options = RunOptions {
        sink,
        trace: None,
        realtime: options.realtime,
        cancel: Some(cancel.clone()),
    };
    match app::run_scenario_with(&scenario, &run_options) {
        Ok((metrics, written)) => {
            if !options.quiet {
                print!("{}", metrics.table());
            }
            match written {
                Some(p) => println!("wrote {}", p.display()),
                None => println!("streamed run {index} of {}", scenario.name),
            }
            Ok(())
        }
        Err(e) => {
            // a run stopped mid-way leaves no partial file
            if let Some(file) = file {
                let _ = std::fs::remove_file(record::temporary_path(&file));
            }
            Err(e)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A clock that moves only when the pacer sleeps on it or the test advances it (the
    /// time a step takes to simulate), and keeps the sleeps asked of it. After
    /// `cancel_after` sleeps it sets the flag (as Ctrl-C would, from another thread).
    struct TestClock {
        origin: Instant,
        now: std::cell::Cell<Duration>,
        sleeps: std::cell::RefCell<Vec<Duration>>,
        cancel_after: Option<(usize, Cancel)>,
    }

    impl TestClock {
        fn new() -> TestClock {
            TestClock {
                origin: Instant::now(),
                now: std::cell::Cell::new(Duration::ZERO),
                sleeps: std::cell::RefCell::new(Vec::new()),
                cancel_after: None,
            }
        }
        fn advance(&self, d: Duration) {
            self.now.set(self.now.get() + d);
        }
        fn elapsed(&self) -> Duration {
            self.now.get()
        }
        fn slept(&self) -> Duration {
            self.sleeps.borrow().iter().sum()
        }
    }

    impl Clock for &TestClock {
        fn now(&self) -> Instant {
            self.origin + self.now.get()
        }
        fn sleep(&self, d: Duration) {
            self.advance(d);
            let mut sleeps = self.sleeps.borrow_mut();
            sleeps.push(d);
            if let Some((n, cancel)) = &self.cancel_after {
                if sleeps.len() >= *n {
                    cancel.set();
                }
            }
        }
    }

    /// Durations from f64 seconds round to the nanosecond.
    fn close(a: Duration, b: f64) -> bool {
        (a.as_secs_f64() - b).abs() < 2e-9
    }

    /// 1 s of simulated time at 10×, each step taking 1 ms to simulate: every step is
    /// released exactly at its deadline (first step + t / 10), the pacer sleeping what the
    /// simulation did not take; the first step is due at once.
    #[test]
    fn the_pacer_releases_each_step_at_its_deadline() {
        let clock = TestClock::new();
        let mut pacer = Pacer::with_clock(Some(10.0), None, &clock);
        let mut start = None;
        for step in 0..=25 {
            clock.advance(Duration::from_millis(1));
            let t = step as f64 * 0.04;
            pacer.pace(t).unwrap();
            let origin = *start.get_or_insert(clock.elapsed());
            assert!(
                close(clock.elapsed() - origin, t / 10.0),
                "step {step}: {:?}",
                clock.elapsed() - origin
            );
        }
        assert_eq!(clock.sleeps.borrow().len(), 25, "no sleep before the first step");
        assert!(close(clock.slept(), 0.1 - 0.025), "{:?}", clock.slept());
    }

    /// Deadlines are absolute: a slow step (0.3 s at 1×, where steps are 0.04 s apart) is
    /// caught up by the next ones, which do not sleep until the run is on time again.
    #[test]
    fn a_slow_step_is_caught_up() {
        let clock = TestClock::new();
        let mut pacer = Pacer::with_clock(Some(1.0), None, &clock);
        let mut sleeps = Vec::new();
        for step in 0..=20 {
            if step == 6 {
                clock.advance(Duration::from_millis(300));
            }
            let before = clock.slept();
            pacer.pace(step as f64 * 0.04).unwrap();
            sleeps.push((clock.slept() - before).as_secs_f64());
        }
        // steps 1–5 wait 40 ms each; step 6 arrives at 0.5 s, due at 0.24 s: steps 6–12
        // (due at up to 0.48 s) do not wait, step 13 (due at 0.52 s) waits 20 ms
        for (step, &s) in sleeps.iter().enumerate() {
            let expected = match step {
                1..=5 => 0.04,
                6..=12 | 0 => 0.0,
                13 => 0.02,
                _ => 0.04,
            };
            assert!(
                (s - expected).abs() < 2e-9,
                "step {step}: slept {s} s, expected {expected}"
            );
        }
        assert!(close(clock.elapsed(), 0.8), "{:?}", clock.elapsed());
    }

    /// A run at 4× takes a quarter of the time at 1×; without a factor, or with one so
    /// small that its deadlines do not fit an `Instant`, the pacer never sleeps.
    #[test]
    fn the_factor_scales_the_run_and_no_factor_never_sleeps() {
        let run = |factor: Option<f64>| {
            let clock = TestClock::new();
            let mut pacer = Pacer::with_clock(factor, None, &clock);
            for step in 0..=25 {
                pacer.pace(step as f64 * 0.04).unwrap();
            }
            let n = clock.sleeps.borrow().len();
            (clock.elapsed().as_secs_f64(), n)
        };
        let (one, _) = run(Some(1.0));
        let (four, _) = run(Some(4.0));
        assert!(
            (one - 1.0).abs() < 2e-9 && (four - 0.25).abs() < 2e-9,
            "{one} s at 1×, {four} s at 4×"
        );
        assert_eq!(run(None), (0.0, 0));
        assert_eq!(run(Some(1e-300)), (0.0, 0));
        assert_eq!(Pacer::new(Some(0.0), None).factor(), None);
        assert_eq!(Pacer::new(Some(f64::NAN), None).factor(), None);
    }

    /// `restart` makes the next step due at once and the clock start again from it.
    #[test]
    fn restart_sets_the_clock_again() {
        let clock = TestClock::new();
        let mut pacer = Pacer::with_clock(Some(1.0), None, &clock);
        pacer.pace(0.0).unwrap();
        pacer.pace(5.0).unwrap();
        assert!(close(clock.elapsed(), 5.0));
        pacer.restart();
        pacer.pace(0.0).unwrap();
        assert!(
            close(clock.elapsed(), 5.0),
            "the first step after a restart is due at once"
        );
        pacer.pace(1.0).unwrap();
        assert!(close(clock.elapsed(), 6.0), "{:?}", clock.elapsed());
    }

    /// With a cancel flag the pacer sleeps at most `CANCEL_CHECK` at a time and stops at
    /// the first check after the flag is set: here after the third sleep, 150 ms into a
    /// 10 s wait. A flag set before a step stops it without a sleep.
    #[test]
    fn a_set_cancel_flag_stops_the_run_at_the_next_check() {
        let cancel = Cancel::new();
        let clock = TestClock {
            cancel_after: Some((3, cancel.clone())),
            ..TestClock::new()
        };
        let mut pacer = Pacer::with_clock(Some(1.0), Some(cancel.clone()), &clock);
        pacer.pace(0.0).unwrap();
        assert_eq!(pacer.pace(10.0), Err(CANCELLED.to_string()));
        assert_eq!(*clock.sleeps.borrow(), vec![CANCEL_CHECK; 3]);
        assert_eq!(pacer.pace(20.0), Err(CANCELLED.to_string()));
        assert_eq!(clock.sleeps.borrow().len(), 3, "no sleep once cancelled");
        cancel.reset();
        assert!(!cancel.is_set());
        let mut unpaced = Pacer::with_clock(None, Some(cancel.clone()), &clock);
        assert_eq!(unpaced.pace(1.0), Ok(()));
        cancel.set();
        assert_eq!(unpaced.pace(2.0), Err(CANCELLED.to_string()));
    }

    #[test]
    fn factors() {
        assert_eq!(realtime_factor(None, true), Some(1.0));
        assert_eq!(realtime_factor(None, false), None);
        assert_eq!(realtime_factor(Some(2.0), false), Some(2.0));
        assert_eq!(realtime_factor(Some(0.0), true), None);
        assert_eq!(parse_factor("0.5"), Ok(0.5));
        assert!(parse_factor("-1").is_err());
        assert!(parse_factor("inf").is_err());
        assert!(parse_factor("fast").is_err());
    }

    #[test]
    fn recordings_are_numbered_on_from_the_highest() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(highest_index(dir.path(), "s"), 0);
        std::fs::write(numbered_recording(dir.path(), "s", 2), b"").unwrap();
        std::fs::write(dir.path().join("s-x.rrd"), b"").unwrap();
        std::fs::write(dir.path().join("other-009.rrd"), b"").unwrap();
        assert_eq!(highest_index(dir.path(), "s"), 2);
        assert_eq!(numbered_recording(dir.path(), "s", 3), dir.path().join("s-003.rrd"));
    }
}
