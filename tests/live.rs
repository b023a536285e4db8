//! Interactive use, end to end with the built binary and no viewer: `vservo watch`
//! re-runs on each save, `--realtime` paces a run at wall-clock speed, `--spawn`
//! without a viewer fails at once with the install hint.

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use vservo::record::readback::read_recording;

const BIN: &str = env!("CARGO_BIN_EXE_vservo");

fn scenario_json(file: &str) -> Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios").join(file);
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The paper's EPnP PBVS scenario, shortened.
fn pbvs_scenario(gain: f64) -> Value {
    let mut s = scenario_json("paper_pbvs_epnp.json");
    s["pbvs"]["max_steps"] = 120.into();
    s["pbvs"]["gain"]["constant"] = gain.into();
    s
}

/// A small pose-estimation scenario of `duration` simulated seconds.
fn pose_scenario(duration: f64) -> Value {
    let mut s = scenario_json("paper_pose_estimation.json");
    s["name"] = "small_pose_estimation".into();
    s["estimators"] = serde_json::json!(["posit", "epnp"]);
    s["pose_estimation"]["duration"] = duration.into();
    s
}

fn write_json(path: &Path, value: &Value) {
    std::fs::write(path, serde_json::to_string_pretty(value).unwrap()).unwrap();
}

/// An editor's save: write a file beside it, then rename it onto the file.
fn save_by_rename(path: &Path, text: &str) {
    let tmp = path.with_extension("json.swp");
    std::fs::write(&tmp, text).unwrap();
    std::fs::rename(&tmp, path).unwrap();
}

/// A running `vservo`, its output lines gathered as they come.
struct Running {
    child: Child,
    lines: mpsc::Receiver<(bool, String)>,
    stdout: Vec<String>,
    stderr: Vec<String>,
}

impl Running {
    fn start(args: &[&str]) -> Running {
        let mut child = Command::new(BIN)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, lines) = mpsc::channel();
        let out = BufReader::new(child.stdout.take().unwrap());
        let err = BufReader::new(child.stderr.take().unwrap());
        let tx2 = tx.clone();
        std::thread::spawn(move || {
            out.lines()
                .map_while(Result::ok)
                .for_each(|l| drop(tx.send((false, l))))
        });
        std::thread::spawn(move || {
            err.lines()
                .map_while(Result::ok)
                .for_each(|l| drop(tx2.send((true, l))))
        });
        Running {
            child,
            lines,
            stdout: Vec::new(),
            stderr: Vec::new(),
        }
    }

    fn pump(&mut self, wait: Duration) {
        if let Ok((is_err, line)) = self.lines.recv_timeout(wait) {
            if is_err { &mut self.stderr } else { &mut self.stdout }.push(line);
        }
        while let Ok((is_err, line)) = self.lines.try_recv() {
            if is_err { &mut self.stderr } else { &mut self.stdout }.push(line);
        }
    }

    fn count(&self, stderr: bool, prefix: &str) -> usize {
        let lines = if stderr { &self.stderr } else { &self.stdout };
        lines.iter().filter(|l| l.starts_with(prefix)).count()
    }

    /// Wait until `done` holds, failing the test (and ending the process) after `limit`.
    fn wait_for(&mut self, what: &str, limit: Duration, done: impl Fn(&Running) -> bool) {
        let start = Instant::now();
        while !done(self) {
            if start.elapsed() > limit {
                let _ = self.child.kill();
                panic!(
                    "timed out waiting for {what}\nstdout:\n{}\nstderr:\n{}",
                    self.stdout.join("\n"),
                    self.stderr.join("\n")
                );
            }
            self.pump(Duration::from_millis(50));
        }
    }

    /// Wait for the process to end; its exit code.
    fn exit_code(&mut self, limit: Duration) -> i32 {
        let start = Instant::now();
        loop {
            self.pump(Duration::from_millis(20));
            if let Some(status) = self.child.try_wait().unwrap() {
                self.pump(Duration::from_millis(100));
                return status.code().unwrap_or(-1);
            }
            if start.elapsed() > limit {
                let _ = self.child.kill();
                panic!(
                    "still running after {limit:?}\nstdout:\n{}\nstderr:\n{}",
                    self.stdout.join("\n"),
                    self.stderr.join("\n")
                );
            }
        }
    }

    fn interrupt(&self) {
        let status = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

const LONG: Duration = Duration::from_secs(120);
const WAITING: &str = "waiting for changes";

#[test]
fn watch_runs_again_on_each_save_and_survives_an_invalid_edit() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("servo.json");
    let out = dir.path().join("runs");
    write_json(&scenario, &pbvs_scenario(2.0));
    let mut watch = Running::start(&[
        "watch",
        scenario.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
        "--max-runs",
        "3",
    ]);

    // the first run, before any edit
    watch.wait_for("the first run", LONG, |r| r.count(false, WAITING) == 1);
    assert_eq!(files_in(&out), ["servo-001.rrd"]);

    // an edit of the gain: a second recording. Every edit below is saved in one step
    // (write beside, rename onto the file): a plain write truncates first, and a loaded
    // machine may let the watcher read the empty file in between, which is a real (and
    // correctly reported) invalid edit but would make the counts below racy.
    save_by_rename(&scenario, &serde_json::to_string_pretty(&pbvs_scenario(1.5)).unwrap());
    watch.wait_for("the run after the first edit", LONG, |r| r.count(false, WAITING) == 2);
    assert_eq!(files_in(&out), ["servo-001.rrd", "servo-002.rrd"]);

    // an invalid edit: one error line, no recording, still watching
    save_by_rename(&scenario, "{ \"name\": \"servo\", \"pbvs\": ");
    // stdout and stderr arrive through separate pipes: wait for both lines
    watch.wait_for("the invalid edit's error", LONG, |r| {
        r.count(false, WAITING) == 3 && r.count(true, "error: ") >= 1
    });
    assert_eq!(watch.count(true, "error: "), 1, "{:?}", watch.stderr);
    assert_eq!(watch.stderr.len(), 1, "{:?}", watch.stderr);
    assert!(watch.stderr[0].contains("servo.json"), "{:?}", watch.stderr);
    assert_eq!(files_in(&out), ["servo-001.rrd", "servo-002.rrd"]);

    // a valid edit saved the way editors do (rename onto the file): the third recording
    save_by_rename(&scenario, &serde_json::to_string_pretty(&pbvs_scenario(3.0)).unwrap());
    assert_eq!(watch.exit_code(LONG), 0, "{:?}", watch.stderr);
    assert_eq!(
        files_in(&out),
        ["servo-001.rrd", "servo-002.rrd", "servo-003.rrd"],
        "one recording per valid save, no partial file"
    );
    assert_eq!(watch.count(false, "wrote "), 3, "{:?}", watch.stdout);
    // the metrics table after each run
    let tables = watch.stdout.iter().filter(|l| l.contains("closed-loop PBVS")).count();
    assert_eq!(tables, 3, "{:?}", watch.stdout);
    let mut sizes = Vec::new();
    for name in files_in(&out) {
        let summary = read_recording(&out.join(&name)).unwrap();
        assert!(summary.blueprints >= 1, "{name}: the blueprint");
        sizes.push(summary.scalars.values().map(|v| v.len()).sum::<usize>());
    }
    assert!(sizes.iter().all(|&n| n > 0), "{sizes:?}");
}

#[test]
fn watch_numbers_on_from_earlier_recordings_and_ends_cleanly_on_ctrl_c() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("pe.json");
    write_json(&scenario, &pose_scenario(0.4));
    std::fs::write(dir.path().join("pe-007.rrd"), b"an earlier run").unwrap();
    let mut watch = Running::start(&[
        "watch",
        scenario.to_str().unwrap(),
        "--out-dir",
        dir.path().to_str().unwrap(),
    ]);
    watch.wait_for("the first run", LONG, |r| r.count(false, WAITING) == 1);
    assert!(dir.path().join("pe-008.rrd").is_file(), "{:?}", files_in(dir.path()));
    watch.interrupt();
    assert_eq!(watch.exit_code(Duration::from_secs(10)), 0, "{:?}", watch.stderr);
    assert_eq!(watch.count(false, "stopped watching"), 1, "{:?}", watch.stdout);
    assert!(watch.stderr.is_empty(), "{:?}", watch.stderr);
}

#[test]
fn a_save_during_a_paced_run_starts_the_new_run_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("long.json");
    let out = dir.path().join("runs");
    // 60 s at wall-clock speed: only a restart can end it in time
    write_json(&scenario, &pose_scenario(60.0));
    let mut watch = Running::start(&[
        "watch",
        scenario.to_str().unwrap(),
        "--out-dir",
        out.to_str().unwrap(),
        "--realtime",
        "1",
        "--max-runs",
        "1",
    ]);
    watch.wait_for("the watch to start", LONG, |r| r.count(false, "watching ") == 1);
    std::thread::sleep(Duration::from_millis(500));
    let saved = Instant::now();
    // saved in one step (see the first test) so a single change is seen
    save_by_rename(&scenario, &serde_json::to_string_pretty(&pose_scenario(0.2)).unwrap());
    assert_eq!(watch.exit_code(Duration::from_secs(20)), 0, "{:?}", watch.stderr);
    let took = saved.elapsed().as_secs_f64();
    assert!(took < 5.0, "the new run ended {took} s after the save");
    let restarts = watch
        .stdout
        .iter()
        .filter(|l| l.ends_with("long.json changed: running it again"));
    assert_eq!(restarts.count(), 1, "{:?}", watch.stdout);
    // the cancelled run left no file, partial or whole
    assert_eq!(files_in(&out), ["long-001.rrd"]);
    let summary = read_recording(&out.join("long-001.rrd")).unwrap();
    let steps = summary.step_rows.values().copied().max().unwrap_or(0);
    assert!(steps <= 6, "the new, short run was recorded: {steps} steps");
}

#[test]
fn ctrl_c_stops_a_paced_run_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("long.json");
    write_json(&scenario, &pose_scenario(60.0));
    let mut watch = Running::start(&[
        "watch",
        scenario.to_str().unwrap(),
        "--out-dir",
        dir.path().to_str().unwrap(),
        "--realtime",
    ]);
    watch.wait_for("the watch to start", LONG, |r| r.count(false, "watching ") == 1);
    std::thread::sleep(Duration::from_millis(500));
    let asked = Instant::now();
    watch.interrupt();
    assert_eq!(watch.exit_code(Duration::from_secs(10)), 0, "{:?}", watch.stderr);
    assert!(asked.elapsed() < Duration::from_secs(3));
    assert_eq!(files_in(dir.path()), ["long.json"], "no recording of the stopped run");
}

/// Metrics JSON without the wall-time fields.
fn deterministic_metrics(path: &Path) -> Value {
    fn strip(v: &mut Value) {
        match v {
            Value::Object(m) => {
                m.retain(|k, _| !k.ends_with("time_us"));
                m.values_mut().for_each(strip);
            }
            Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    strip(&mut v);
    v
}

#[test]
fn realtime_paces_a_one_second_run_at_wall_clock_speed() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("one_second.json");
    write_json(&scenario, &pose_scenario(1.0));
    let run = |extra: &[&str], name: &str| {
        let out = dir.path().join(format!("{name}.rrd"));
        let metrics = dir.path().join(format!("{name}.json"));
        let mut args = vec![
            "run",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--metrics",
            metrics.to_str().unwrap(),
            "-q",
        ];
        args.extend_from_slice(extra);
        let start = Instant::now();
        let status = Command::new(BIN).args(&args).status().unwrap();
        let wall = start.elapsed().as_secs_f64();
        assert!(status.success());
        (wall, deterministic_metrics(&metrics))
    };
    // A smoke test of the wall clock only: the pacer's deadlines, catching up, factors
    // and cancellation are tested against a test clock in `src/live.rs`. Sleeps never end
    // early, so the paced run takes at least its simulated time (the steps run from 0 to
    // at least 0.96 s); the upper bound only says the run was paced about once, not ten
    // times over (a shared 2-core machine makes anything tighter flaky).
    let (paced, paced_metrics) = run(&["--realtime", "1"], "paced");
    let (fast, fast_metrics) = run(&[], "fast");
    eprintln!("a 1 s run at --realtime 1 took {paced:.3} s of wall time, unpaced {fast:.3} s");
    assert!(paced >= 0.96, "{paced} s");
    assert!(paced < fast + 5.0, "paced {paced} s, unpaced {fast} s");
    assert_eq!(paced_metrics, fast_metrics, "pacing changes no result");
}

#[test]
fn realtime_rejects_a_bad_factor() {
    let out = Command::new(BIN)
        .args(["run", "scenarios/paper_pose_estimation.json", "--realtime=-2"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--realtime") && err.contains("factor"), "{err}");
}

/// Run `vservo` with an empty PATH; its exit code and stderr, failing after 20 s.
fn without_viewer(args: &[&str]) -> (i32, String) {
    let mut child = Command::new(BIN)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("PATH", "")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("`vservo {}` hangs without a viewer", args.join(" "));
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    (status.code().unwrap_or(-1), err)
}

#[test]
fn spawn_without_a_viewer_fails_at_once_with_the_install_hint() {
    for args in [
        &["run", "scenarios/paper_pbvs_epnp.json", "--spawn"][..],
        &["watch", "scenarios/paper_pbvs_epnp.json", "--spawn"][..],
    ] {
        let start = Instant::now();
        let (code, err) = without_viewer(args);
        assert_eq!(code, 1, "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: one line: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
        assert!(err.contains("pip install rerun-sdk==0.36.3"), "{args:?}: {err}");
        assert!(start.elapsed() < Duration::from_secs(10), "{args:?}: fails fast");
    }
}
