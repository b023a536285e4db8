//! The verdict on the paper's claims (`vservo verdict`, `docs/verdict.md`): the grids
//! cover what the issue asks, the studies are deterministic whatever the threads, their
//! measures behave on known cases, and `--check` fails on an edited table.
//!
//! The core tests run without Rerun (`cargo test --no-default-features --test verdict`)
//! on the smoke configuration (the grids' corners, a few trials each); the command-line
//! tests need the binary.

use std::path::PathBuf;
use vservo::study::report::{self, CHECK_TOLERANCE};
use vservo::study::{self, Verdict, VerdictConfig};

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn smoke() -> Verdict {
    study::run(&VerdictConfig::smoke(), &repo("scenarios"), &mut |_| {}).unwrap()
}

fn covers(values: &[f64], lo: f64, hi: f64) -> bool {
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (min - lo).abs() < 1e-12 * lo.abs().max(1.0) && (max - hi).abs() < 1e-12 * hi.abs().max(1.0)
}

#[test]
fn the_standard_grids_cover_the_ranges_the_issue_asks() {
    let c = VerdictConfig::standard();
    // claim 1: distance 0.3–2 m, off-axis 0–25°, noise-free and 1 px
    assert!(covers(&c.estimators.distance_m, 0.3, 2.0));
    assert!(covers(&c.estimators.off_axis_deg, 0.0, 25.0));
    assert_eq!(c.estimators.noise_px, vec![0.0, 1.0]);
    let names: Vec<&str> = study::estimators::SINGLE_FRAME.iter().map(|e| e.name).collect();
    for name in ["posit", "posit-centroid", "epnp", "epnp-gn", "sqpnp"] {
        assert!(names.contains(&name), "{name} missing from {names:?}");
    }
    // claim 2: r 1…1e5 px², q 1e-4…1, by decades; 0.5, 1, 2 px; two speeds
    assert!(covers(&c.ekf.r, 1.0, 1e5) && covers(&c.ekf.q, 1e-4, 1.0));
    for grid in [&c.ekf.r, &c.ekf.q] {
        for w in grid.windows(2) {
            // no gap wider than a decade
            assert!(w[1] / w[0] <= 10.0 * (1.0 + 1e-12), "{grid:?}");
        }
    }
    assert_eq!(c.ekf.noise_px, vec![0.5, 1.0, 2.0]);
    assert_eq!(c.ekf.speeds.len(), 2);
    // claim 3: 0, 0.5, 1, 2 px; every estimator, the EKF with and without the control
    // input, and the truth
    assert_eq!(c.servo.noise_px, vec![0.0, 0.5, 1.0, 2.0]);
    let loops: Vec<&str> = study::servo_response::VARIANTS.iter().map(|v| v.name).collect();
    for name in [
        "truth",
        "posit",
        "posit-centroid",
        "epnp",
        "epnp-gn",
        "sqpnp",
        "ekf",
        "ekf-u",
    ] {
        assert!(loops.contains(&name), "{name} missing from {loops:?}");
    }
    assert!(study::servo_response::VARIANTS
        .iter()
        .any(|v| v.name == "ekf-u" && v.control_input));
}

#[test]
fn every_cell_of_the_grids_is_measured_and_the_measures_behave() {
    let v = smoke();
    let c = &v.config;
    // claim 2: one cell per r × q × noise × speed, each with its errors
    let k = &c.ekf;
    assert_eq!(
        v.ekf.cells.len(),
        k.r.len() * k.q.len() * k.noise_px.len() * k.speeds.len()
    );
    for &r in &k.r {
        for &q in &k.q {
            for &n in &k.noise_px {
                for &s in &k.speeds {
                    let cell = v
                        .ekf
                        .cell(r, q, n, s)
                        .unwrap_or_else(|| panic!("no cell {r} {q} {n} {s}"));
                    assert!(cell.errors.estimates > 0 && cell.errors.rms_translation_mm.is_finite());
                    assert!(cell.errors.lag_translation.is_some() && cell.errors.lag_rotation.is_some());
                }
            }
        }
    }
    // the lag: single-frame estimators follow the path without delay (measured within
    // ±1.1 ms over the standard grid; 3 ms here, one run), a heavily smoothing EKF late
    for r in &v.ekf.references {
        let lag = r.errors.lag_rotation.unwrap();
        assert!(lag.lag_s.abs() < 3e-3, "{}: {lag:?}", r.estimator);
    }
    let slow = v.ekf.cell(1e5, 1e-4, 0.5, 1.0).unwrap().errors.lag_rotation.unwrap();
    let quick = v.ekf.cell(1.0, 1.0, 0.5, 1.0).unwrap().errors.lag_rotation.unwrap();
    assert!(slow.lag_s > 0.3 && quick.lag_s.abs() < 3e-3, "{slow:?} {quick:?}");
    // only q/r matters: (r, q) and (100 r, 100 q) agree after the warm-up
    let a = v.ekf.cell(1e3, 1e-2, 2.0, 1.0).unwrap();
    let b = v.ekf.cell(1e5, 1.0, 2.0, 1.0).unwrap();
    let rel = |x: f64, y: f64| (x - y).abs() / x.max(y);
    assert!(
        rel(a.errors.rms_translation_mm, b.errors.rms_translation_mm) < 0.02,
        "{a:?} {b:?}"
    );
    // claim 1: iterated POSIT is exact noise-free, POS (its first iteration) is not, and
    // the centroid reading errs in X and Y only
    let path = &v.estimators.path;
    let posit = path.row("posit", 0.0).unwrap();
    let pos = path.row("pos", 0.0).unwrap();
    let centroid = path.row("posit-centroid", 0.0).unwrap();
    assert!(posit.rms.iter().all(|&e| e < 1e-6), "{:?}", posit.rms);
    assert!(pos.rms_translation_mm > 1.0 && pos.rms_rotation_deg > 0.5, "{pos:?}");
    assert!(
        centroid.rms[0] > 0.01 && centroid.rms[2..].iter().all(|&e| e < 1e-6),
        "{:?}",
        centroid.rms
    );
    // the bound per component over the sweep is positive and grows with distance
    let near = v.estimators.sweep.bound(0.3, 0.0).unwrap();
    let far = v.estimators.sweep.bound(2.0, 0.0).unwrap();
    assert!(near.rms_1px.iter().all(|&b| b > 0.0) && far.rms_1px[2] > near.rms_1px[2]);
    // claim 3: one stop cell per loop and noise level, the truth always converging
    let s = &c.servo;
    assert_eq!(
        v.servo.stop.len(),
        study::servo_response::VARIANTS.len() * s.noise_px.len()
    );
    for &n in &s.noise_px {
        assert_eq!(v.servo.stop_cell("truth", n).unwrap().success_rate, 1.0);
    }
    assert_eq!(
        v.servo.settle.len(),
        study::servo_response::VARIANTS.len() * s.settle.noise_px.len() * s.settle.desired_frames.len()
    );
    // settled, the truth in the loop ends on the goal and its joint rates are still
    // (measured after the smoke run's 150 steps: 0.011 mm, 0.0005 °/s — the 5-joint arm's
    // least-squares solve makes the decay slower than exponential near the end)
    let t = v.servo.settle_cell("truth", 1.0, 1).unwrap();
    assert!(
        t.error_mm_median.unwrap() < 0.05 && t.jitter_deg_s_median.unwrap() < 0.005,
        "{t:?}"
    );
    // an estimator's loop jitters with the noise
    let e = v.servo.settle_cell("epnp", 1.0, 1).unwrap();
    assert!(e.jitter_deg_s_median.unwrap() > 0.1, "{e:?}");
}

#[test]
fn the_studies_give_the_same_numbers_on_one_thread_and_on_all() {
    let all = smoke();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let one = pool.install(smoke);
    assert_eq!(one, all);
}

/// `docs/verdict.md` with its blocks regenerated from `v`.
fn document(v: &Verdict) -> (String, Vec<(&'static str, String)>) {
    let doc = std::fs::read_to_string(repo("docs/verdict.md")).unwrap();
    let blocks = report::render(v).unwrap();
    (report::rewrite(&doc, &blocks).unwrap(), blocks)
}

#[test]
fn check_fails_on_an_edited_table_and_passes_on_the_regenerated_one() {
    let v = smoke();
    let (doc, blocks) = document(&v);
    assert!(report::check(&doc, &blocks).unwrap().is_empty());
    // rewriting is idempotent
    assert_eq!(report::rewrite(&doc, &blocks).unwrap(), doc);
    let claim = vservo::doc_tables::block(&doc, "claim1-path").unwrap();
    // change one number by 3 % (six times the tolerance): one difference, named
    let line = claim.lines().nth(2).unwrap();
    let first = line.split('|').nth(2).unwrap().trim().to_string();
    let value: f64 = first.parse().unwrap();
    let edited_value = format!("{:.2}", value * 1.03 + 0.02);
    let edited = doc.replacen(line, &line.replacen(&first, &edited_value, 1), 1);
    let diffs = report::check(&edited, &blocks).unwrap();
    assert_eq!(diffs.len(), 1, "{diffs:?}");
    assert_eq!(diffs[0].block, "claim1-path");
    assert_eq!(diffs[0].line, 3);
    assert!(diffs[0].found.contains(&edited_value) && diffs[0].expected.contains(&first));
    // one unit of the last digit passes (a value on a rounding boundary)
    let nudged = format!("{:.2}", value + 0.01);
    let within = doc.replacen(line, &line.replacen(&first, &nudged, 1), 1);
    assert!(report::check(&within, &blocks).unwrap().is_empty());
    // an edited verdict (text) fails
    let verdict = vservo::doc_tables::block(&doc, "verdicts").unwrap();
    let row = verdict.lines().find(|l| l.starts_with("| 1 |")).unwrap();
    let word = v_word(verdict);
    let other = if word == "holds" { "does not hold" } else { "holds" };
    let swapped = doc.replacen(
        row,
        &row.replacen(&format!("**{word}**"), &format!("**{other}**"), 1),
        1,
    );
    assert_ne!(swapped, doc);
    assert!(!report::check(&swapped, &blocks).unwrap().is_empty());
    // a line removed from a table fails
    let shorter = doc.replacen(&format!("{line}\n"), "", 1);
    assert!(!report::check(&shorter, &blocks).unwrap().is_empty());
    // a missing block is an error, not a pass
    let missing = doc.replace("<!-- generated:claim2-grid -->", "");
    assert!(report::check_markers(&missing).is_err());
    assert!(report::check(&missing, &blocks).is_err());
    // the 3 % edit above is beyond the tolerance
    const { assert!(CHECK_TOLERANCE > 0.0 && CHECK_TOLERANCE < 0.03) };
}

/// The verdict word of claim 1 in the `verdicts` block.
fn v_word(block: &str) -> String {
    let row = block.lines().find(|l| l.starts_with("| 1 |")).unwrap();
    row.split("**").nth(1).unwrap().to_string()
}

#[test]
fn the_committed_document_has_every_block() {
    let doc = std::fs::read_to_string(repo("docs/verdict.md")).unwrap();
    report::check_markers(&doc).unwrap();
    for name in report::BLOCKS {
        assert!(
            !vservo::doc_tables::block(&doc, name).unwrap().trim().is_empty(),
            "block {name} is empty: run `vservo verdict`"
        );
    }
    // the figures it shows are committed
    for png in ["verdict_estimators.png", "verdict_ekf.png", "verdict_servo.png"] {
        assert!(doc.contains(png), "{png}");
        assert!(repo("docs").join(png).is_file(), "docs/{png}");
    }
}

#[cfg(feature = "record")]
mod command_line {
    use super::*;
    use std::process::Command;

    fn vservo() -> Command {
        Command::new(env!("CARGO_BIN_EXE_vservo"))
    }

    fn one_line_error(out: &std::process::Output) -> String {
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.starts_with("error: "), "{stderr}");
        stderr
    }

    #[test]
    fn a_missing_document_or_block_is_one_line_and_exit_code_2_before_any_study() {
        let dir = tempfile::tempdir().unwrap();
        let run = |doc: &std::path::Path| {
            vservo()
                .args(["verdict", "--check", "--quiet", "--out-dir"])
                .arg(dir.path().join("out"))
                .arg("--doc")
                .arg(doc)
                .arg("--scenarios")
                .arg(repo("scenarios"))
                .output()
                .unwrap()
        };
        let missing = dir.path().join("none.md");
        let out = run(&missing);
        assert_eq!(out.status.code(), Some(2));
        assert!(one_line_error(&out).contains("none.md: cannot read"));
        let doc = std::fs::read_to_string(repo("docs/verdict.md")).unwrap();
        let broken = dir.path().join("broken.md");
        std::fs::write(&broken, doc.replace("<!-- /generated:claim3-settled -->", "")).unwrap();
        let clock = std::time::Instant::now();
        let out = run(&broken);
        assert_eq!(out.status.code(), Some(2));
        let e = one_line_error(&out);
        assert!(e.contains("broken.md") && e.contains("claim3-settled"), "{e}");
        // refused before the studies (they take ten seconds and more)
        assert!(clock.elapsed().as_secs_f64() < 5.0);
        assert!(!dir.path().join("out").join("verdict.json").exists());
        // a scenarios folder without the studies' scenarios
        let out = vservo()
            .args(["verdict", "--check", "--quiet", "--doc"])
            .arg(repo("docs/verdict.md"))
            .arg("--scenarios")
            .arg(dir.path())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2));
        assert!(one_line_error(&out).contains("paper_pose_estimation.json"));
    }

    /// The whole command on an edited copy of the committed document: it runs the
    /// studies at their standard size (about ten seconds on two cores), writes the
    /// recordings, and fails with exit code 1 naming the edited line.
    #[test]
    fn check_fails_on_an_edited_table_of_the_committed_document() {
        let dir = tempfile::tempdir().unwrap();
        let doc = std::fs::read_to_string(repo("docs/verdict.md")).unwrap();
        let block = vservo::doc_tables::block(&doc, "claim2-summary").unwrap();
        let line = block.lines().nth(2).unwrap();
        // the bound's translation in the first condition, times two
        let cell = line.split('|').nth(3).unwrap().trim();
        let t: f64 = cell.split(' ').next().unwrap().parse().unwrap();
        let edited_cell = cell.replacen(&format!("{t:.2}"), &format!("{:.2}", 2.0 * t), 1);
        let edited = doc.replacen(line, &line.replacen(cell, &edited_cell, 1), 1);
        assert_ne!(edited, doc);
        let path = dir.path().join("verdict.md");
        std::fs::write(&path, &edited).unwrap();
        let out = vservo()
            .args(["verdict", "--check", "--quiet", "--out-dir"])
            .arg(dir.path().join("out"))
            .arg("--doc")
            .arg(&path)
            .arg("--scenarios")
            .arg(repo("scenarios"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
        let e = one_line_error(&out);
        assert!(
            e.contains("1 line(s)") && e.contains("block `claim2-summary`, line 3"),
            "{e}"
        );
        // the document is left as it was; the recordings were written
        assert_eq!(std::fs::read_to_string(&path).unwrap(), edited);
        for f in vservo::record::verdict::FILES {
            assert!(dir.path().join("out").join(f).is_file(), "{f}");
        }
    }
}
