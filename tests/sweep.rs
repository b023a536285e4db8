//! Monte-Carlo sweeps end to end: the Cramér–Rao bound against the empirical error of the
//! maximum-likelihood estimate, the noise-free closed loop converging in every trial,
//! results that do not depend on the number of threads, a trial equal to the run of its
//! own scenario, and (with the `record` feature) the files `vservo sweep` writes and its
//! one-line errors.

use serde_json::{json, Value};
use std::path::PathBuf;
use vservo::scenario::Scenario;
use vservo::sim::metrics::PbvsAccumulator;
use vservo::sim::pbvs::{self, PoseSource};
use vservo::sim::sweep::{self, CellSummary, Sweep, SweepSpec, TrialOutcome, TrialRow};

fn scenarios() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios")
}

/// A sweep from JSON, its `base` relative to `scenarios/`.
fn sweep(v: &Value) -> Sweep {
    let spec = SweepSpec::from_json(&v.to_string(), "<test>").unwrap_or_else(|e| panic!("{e}"));
    Sweep::from_spec(spec, "<test>", &scenarios()).unwrap_or_else(|e| panic!("{e}"))
}

fn sweep_err(v: &Value) -> vservo::scenario::ScenarioError {
    let spec = match SweepSpec::from_json(&v.to_string(), "bad.json") {
        Ok(s) => s,
        Err(e) => return e,
    };
    match Sweep::from_spec(spec, "bad.json", &scenarios()) {
        Ok(_) => panic!("expected an error for {v}"),
        Err(e) => e,
    }
}

/// Run a sweep, keeping every row.
fn run(s: &Sweep, threads: Option<usize>) -> (Vec<TrialRow>, sweep::SweepSummary) {
    let mut rows = Vec::new();
    let summary = sweep::run(
        s,
        threads,
        &mut |r| {
            rows.push(r.clone());
            Ok(())
        },
        &mut |_, _| {},
    )
    .unwrap();
    (rows, summary)
}

fn closed_loop(estimators: &[&str], noise: &[f64], outliers: &[f64], starts: usize) -> Value {
    json!({
        "name": "t", "base": "paper_pbvs_epnp.json",
        "estimators": estimators, "noise_px": noise, "outlier_fraction": outliers,
        "starts": {"random_spread_deg": 30, "count": starts}, "max_steps": 300, "seed": 4
    })
}

fn pose_sweep(estimators: &[&str], noise: &[f64], poses: Value) -> Value {
    json!({
        "name": "t", "base": "paper_pose_estimation.json", "experiment": "pose_estimation",
        "estimators": estimators, "noise_px": noise, "poses": poses, "seed": 9
    })
}

fn pose_cells(summary: &sweep::SweepSummary) -> Vec<&sweep::pose::PoseCell> {
    summary
        .cells
        .iter()
        .map(|c| match c {
            CellSummary::Pose(p) => p,
            CellSummary::ClosedLoop(_) => panic!("a closed-loop cell in a pose sweep"),
        })
        .collect()
}

// ---------------------------------------------------------------- the bound

#[test]
fn the_bound_is_reached_by_the_maximum_likelihood_estimate() {
    // epnp-gn minimises the reprojection error: the ML estimate under Gaussian noise.
    // 4000 trials at 1 px: the sampling error of an RMS is ≈ 1/√(2·4000) ≈ 1.1 %, so the
    // ratio must be 1 within 3 of those, 0.967–1.035 (measured 0.992–1.006 in these
    // three cells; EPnP alone 1.19–1.24 in translation and 1.08–1.12 in rotation, outside).
    let at_half_a_metre = json!({"count": 4000, "distance_m": [0.5], "rotation_spread_deg": 0});
    let random = json!({"count": 4000, "distance_m": [0.5, 1.0], "off_axis_deg": [15], "rotation_spread_deg": 40});
    for poses in [at_half_a_metre, random] {
        let s = sweep(&pose_sweep(&["epnp-gn", "epnp"], &[1.0], poses.clone()));
        let (_, summary) = run(&s, None);
        let cells = pose_cells(&summary);
        for c in &cells {
            assert_eq!(c.failures, 0, "{poses}");
            let (rt, rr) = (c.translation_ratio.unwrap(), c.rotation_ratio.unwrap());
            eprintln!(
                "{} at {:?} m, {:?}°: {:.3} mm ({rt:.3}× CRLB), {:.3}° ({rr:.3}×)",
                c.key.source.name(),
                c.key.distance_m,
                c.key.off_axis_deg,
                c.rms_translation_mm.unwrap(),
                c.rms_rotation_deg.unwrap()
            );
            match c.key.source.name() {
                "epnp-gn" => {
                    assert!((0.967..=1.035).contains(&rt), "epnp-gn translation {rt} × the bound");
                    assert!((0.967..=1.035).contains(&rr), "epnp-gn rotation {rr} × the bound");
                }
                _ => {
                    // EPnP alone is not the ML estimate: above epnp-gn, well above the bound
                    let gn = cells
                        .iter()
                        .find(|g| g.key.source.name() == "epnp-gn" && g.key.distance_m == c.key.distance_m)
                        .unwrap();
                    assert!(rt > gn.translation_ratio.unwrap() + 0.05, "epnp {rt}");
                }
            }
        }
    }
    // the list of bounds: at the nominal pose (facing the camera), linear in σ
    let s = sweep(&pose_sweep(
        &["epnp-gn"],
        &[0.0, 1.0, 2.0],
        json!({"count": 1, "distance_m": [0.5]}),
    ));
    let crlb = s.crlb();
    assert_eq!(crlb.len(), 3);
    assert_eq!(crlb[0].translation_mm, Some(0.0));
    let one = &crlb[1];
    assert!((one.translation_mm.unwrap() - 2.026).abs() < 0.001, "{one:?}");
    assert!(
        (one.rotation_deg.unwrap().to_radians() * 1e3 - 9.36).abs() < 0.01,
        "{one:?}"
    );
    assert!((crlb[2].translation_mm.unwrap() - 2.0 * one.translation_mm.unwrap()).abs() < 1e-12);
}

#[test]
fn noise_free_estimates_are_exact_in_a_pose_sweep() {
    let s = sweep(&pose_sweep(
        &["posit", "epnp", "epnp-gn"],
        &[0.0],
        json!({"count": 50, "distance_m": [0.3, 2.0], "off_axis_deg": [0, 25], "rotation_spread_deg": 60}),
    ));
    let (rows, summary) = run(&s, None);
    assert_eq!(rows.len() as u64, s.trials());
    for c in pose_cells(&summary) {
        assert_eq!(c.failures, 0);
        // measured: at most 3.3e-6 mm (POSIT at 2 m, its stopping tolerance 1e-9), 1.9e-7°:
        // 1e-8 of the distance and 1e-6° hold with a margin of 3 and 5
        let distance_mm = c.key.distance_m.unwrap() * 1e3;
        assert!(
            c.rms_translation_mm.unwrap() < 1e-8 * distance_mm,
            "{:?}: {:?}",
            c.key,
            c.rms_translation_mm
        );
        assert!(
            c.rms_rotation_deg.unwrap() < 1e-6,
            "{:?}: {:?}",
            c.key,
            c.rms_rotation_deg
        );
        assert_eq!(c.crlb_translation_mm, Some(0.0));
    }
}

/// Split one CSV line into its cells, RFC 4180 quotes understood.
fn csv_cells(line: &str) -> Vec<String> {
    let (mut cells, mut cell, mut quoted, mut chars) = (Vec::new(), String::new(), false, line.chars().peekable());
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cell.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => cells.push(std::mem::take(&mut cell)),
            (c, _) => cell.push(c),
        }
    }
    cells.push(cell);
    cells
}

#[test]
fn a_pose_sweep_counts_failures_and_writes_them_in_the_csv() {
    // 60° off axis the cube is outside the paper camera's field of view (±46.8° across):
    // no feature, a failure per trial, no bound; on the axis every trial succeeds
    let s = sweep(&pose_sweep(
        &["posit", "epnp"],
        &[1.0],
        json!({"count": 7, "distance_m": [0.5], "off_axis_deg": [0, 60]}),
    ));
    let (rows, summary) = run(&s, None);
    let cells = pose_cells(&summary);
    for c in &cells {
        match c.key.off_axis_deg {
            Some(60.0) => {
                assert_eq!(
                    (c.failures, c.rms_translation_mm, c.crlb_translation_mm),
                    (7, None, None)
                );
            }
            _ => assert_eq!(c.failures, 0),
        }
    }
    let mut out = Vec::new();
    s.write_csv_header(&mut out).unwrap();
    rows.iter().for_each(|r| s.write_csv_row(&mut out, r).unwrap());
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1 + rows.len());
    let header = csv_cells(lines[0]);
    assert_eq!(header.len(), 21);
    for line in &lines[1..] {
        let cells = csv_cells(line);
        assert_eq!(cells.len(), header.len(), "{line}");
        let ok = cells[8] == "true";
        assert_eq!(cells[9].is_empty(), !ok, "{line}");
        if !ok {
            assert_eq!(cells[7], "0", "no feature in view: {line}");
            assert!(cells[20].contains("correspondences"), "the failure is named: {line}");
        }
    }
}

// ---------------------------------------------------------------- the closed loop

#[test]
fn a_noise_free_sweep_with_the_truth_converges_in_every_trial() {
    let s = sweep(&closed_loop(&["truth", "epnp"], &[0.0], &[0.0], 20));
    let (rows, summary) = run(&s, None);
    assert_eq!(rows.len(), 40);
    for r in &rows {
        let TrialOutcome::ClosedLoop(t) = &r.outcome else {
            panic!("a pose trial in a closed-loop sweep")
        };
        assert!(t.converged, "trial {}: {}", r.index, t.stop);
        // the truth in the loop: the control error is the true error, within tolerance
        if s.cells[r.cell].source == PoseSource::Truth {
            assert!(t.final_flange_error.0 <= 1.0 && t.final_flange_error.1 <= 0.1, "{t:?}");
            assert_eq!(t.rms_estimation_error, Some((0.0, 0.0)));
        }
        // measured: 59–76 steps from ±30° starts (the notes' reference PBVS: median 68, max 76)
        assert!((40..=120).contains(&t.steps), "trial {}: {} steps", r.index, t.steps);
        assert!(t.min_joint_margin_deg.unwrap() >= 0.0);
    }
    for c in &summary.cells {
        let CellSummary::ClosedLoop(c) = c else { unreachable!() };
        assert_eq!(c.converged_rate, 1.0);
        // Wilson at 20 of 20
        let [lo, hi] = c.converged_ci95.unwrap();
        assert!((lo - 0.8388748419471808).abs() < 1e-15 && hi == 1.0, "{lo} {hi}");
        assert_eq!(c.stops.get("converged"), Some(&20));
        assert_eq!(c.final_error_histogram.counts.iter().sum::<u64>(), 20);
    }
}

/// Success and the time to true tolerance follow their definitions on every trial: success
/// is the final true error within the true tolerances, the time is there exactly when the
/// last step is within them, and no later than the last step; a loop cut off after 5 steps
/// never gets there.
#[test]
fn success_and_the_time_to_true_tolerance_follow_the_true_error() {
    let mut v = closed_loop(&["truth", "epnp"], &[0.0, 1.0], &[0.0], 10);
    let s = sweep(&v);
    let SweepGridRef::ClosedLoop(g) = grid(&s) else {
        unreachable!()
    };
    let t = g.laws[0].1.true_tolerances;
    // paper_pbvs_epnp.json sets no true tolerances: they are its pose tolerances
    assert_eq!(t.translation_m, g.laws[0].1.tolerances.translation_m);
    assert_eq!(t.rotation_rad, g.laws[0].1.tolerances.rotation_rad);
    let (rows, summary) = run(&s, None);
    let mut successes = 0;
    for r in &rows {
        let TrialOutcome::ClosedLoop(x) = &r.outcome else {
            unreachable!()
        };
        let within = x.final_true_error.0 <= t.translation_m * 1e3 + 1e-9
            && x.final_true_error.1 <= t.rotation_rad.to_degrees() + 1e-9;
        assert_eq!(x.success, within, "trial {}: {x:?}", r.index);
        assert_eq!(x.time_to_true_tolerance_s.is_some(), x.success, "trial {}", r.index);
        if let Some(time) = x.time_to_true_tolerance_s {
            assert!(
                time >= 0.0 && time <= 0.04 * (x.steps - 1) as f64 + 1e-12,
                "trial {}: {time}",
                r.index
            );
        }
        successes += usize::from(x.success);
    }
    let counted: u64 = summary
        .cells
        .iter()
        .map(|c| match c {
            CellSummary::ClosedLoop(c) => c.successes,
            _ => 0,
        })
        .sum();
    assert_eq!(counted as usize, successes);
    assert!(successes > 0, "no trial succeeded");
    v["max_steps"] = json!(5);
    let (rows, _) = run(&sweep(&v), None);
    for r in &rows {
        let TrialOutcome::ClosedLoop(x) = &r.outcome else {
            unreachable!()
        };
        assert!(
            !x.success && !x.converged && x.time_to_true_tolerance_s.is_none(),
            "{x:?}"
        );
    }
    // a base scenario's own true tolerances are the sweep's
    let mut base: Value =
        serde_json::from_str(&std::fs::read_to_string(scenarios().join("paper_pbvs_epnp.json")).unwrap()).unwrap();
    base["pbvs"]["true_tolerances"] = json!({"translation_m": 0.004});
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("base.json"), base.to_string()).unwrap();
    let mut w = closed_loop(&["truth"], &[0.0], &[0.0], 2);
    w["base"] = json!("base.json");
    let spec = SweepSpec::from_json(&w.to_string(), "<test>").unwrap();
    let s = Sweep::from_spec(spec, "<test>", dir.path()).unwrap();
    let SweepGridRef::ClosedLoop(g) = grid(&s) else {
        unreachable!()
    };
    assert_eq!(g.laws[0].1.true_tolerances.translation_m, 0.004);
    assert_eq!(
        g.laws[0].1.true_tolerances.rotation_rad, g.laws[0].1.tolerances.rotation_rad,
        "the rotation defaults to the pose tolerance"
    );
    // and bad ones are refused naming the field
    for (bad, field) in [
        (json!({"translation_m": 0}), "pbvs.true_tolerances.translation_m"),
        (json!({"rotation_deg": -1}), "pbvs.true_tolerances.rotation_deg"),
        (json!({"rotation": 1}), "pbvs.true_tolerances.rotation"),
    ] {
        base["pbvs"]["true_tolerances"] = bad;
        let e = Scenario::from_json(&base.to_string(), "b.json").unwrap_err();
        assert_eq!(e.field, field, "{e}");
    }
}

use vservo::sim::sweep::SweepGrid as SweepGridRef;
fn grid(s: &Sweep) -> &SweepGridRef {
    &s.grid
}

/// The first frame's image points — and the desired image — of trials that differ only in
/// estimator or law are the same, point for point (common random numbers); they differ
/// between starts and between noise levels.
#[test]
fn trials_that_differ_only_in_estimator_or_law_see_the_same_draws() {
    let mut v = closed_loop(&["truth", "posit", "epnp", "ekf"], &[0.5, 2.0], &[0.0, 0.25], 3);
    v["laws"] = json!(["paper", "c*Mc", "ibvs"]);
    let s = sweep(&v);
    // (noise, outliers, start) → the first frame and the desired image, from trial's run
    type Draws = (Vec<(f64, f64)>, Vec<(f64, f64)>, u64);
    let mut seen: Vec<((u64, u64, usize), Draws)> = Vec::new();
    for index in 0..s.trials() {
        let (cell, start) = s.locate(index);
        let key = &s.cells[cell];
        let scenario = s.trial_scenario(index).unwrap();
        let setup = pbvs::setup(&scenario, scenario.pbvs.as_ref().unwrap(), "<trial>").unwrap();
        let mut frames = FirstFrame::default();
        pbvs::run_one(&scenario, &setup, 0, key.source, &mut frames).unwrap();
        let draws = (frames.first.unwrap(), frames.desired.unwrap(), scenario.seed);
        let group = (key.noise_px.to_bits(), key.outlier_fraction.to_bits(), start);
        match seen.iter().find(|(g, _)| *g == group) {
            Some((_, d)) => assert_eq!(d, &draws, "trial {index} ({key:?}) saw other draws"),
            None => seen.push((group, draws)),
        }
    }
    // 2 noise levels × 2 outlier fractions × 3 starts, each with draws of its own
    assert_eq!(seen.len(), 12);
    for (i, (a, x)) in seen.iter().enumerate() {
        for (b, y) in &seen[i + 1..] {
            assert_ne!(x.0, y.0, "{a:?} and {b:?} saw the same first frame");
            assert_ne!(x.2, y.2);
        }
    }
}

/// Keeps the first frame's pixels and the desired image's.
#[derive(Default)]
struct FirstFrame {
    first: Option<Vec<(f64, f64)>>,
    desired: Option<Vec<(f64, f64)>>,
}

impl pbvs::PbvsObserver for FirstFrame {
    fn run_start(&mut self, run: &pbvs::PbvsRunStart) -> Result<(), String> {
        self.desired = Some(run.desired_observation.pixels.iter().map(|p| (p.x, p.y)).collect());
        Ok(())
    }
    fn step(&mut self, _run: &pbvs::PbvsRunStart, step: &pbvs::PbvsStep) -> Result<(), String> {
        if step.step == 0 {
            self.first = Some(step.observation.pixels.iter().map(|p| (p.x, p.y)).collect());
        }
        Ok(())
    }
    fn run_end(&mut self, _run: &pbvs::PbvsRunStart, _end: &pbvs::PbvsRunEnd) -> Result<(), String> {
        Ok(())
    }
}

/// The paired comparisons, read back from the CSV: one group per law, noise and outliers;
/// McNemar's b and c are the discordant pairs counted from the rows; a failure ranks worst;
/// Holm within each table; a truncated or foreign file is refused.
#[test]
fn paired_comparisons_count_the_pairs_from_trials_csv() {
    let mut v = closed_loop(&["truth", "epnp", "ekf"], &[2.0], &[0.0, 0.1], 8);
    v["max_steps"] = json!(120);
    let s = sweep(&v);
    let (rows, _) = run(&s, None);
    let mut csv = Vec::new();
    s.write_csv_header(&mut csv).unwrap();
    rows.iter().for_each(|r| s.write_csv_row(&mut csv, r).unwrap());
    let c = sweep::compare::compare(&s, &mut std::io::Cursor::new(&csv)).unwrap();
    assert!(c.laws.is_empty(), "one law: nothing to compare");
    assert_eq!(c.estimators.len(), 2);
    let trial = |cell: usize, k: usize| match &rows[cell * 8 + k].outcome {
        TrialOutcome::ClosedLoop(t) => t.clone(),
        _ => unreachable!(),
    };
    for (g, group) in c.estimators.iter().enumerate() {
        assert_eq!((group.pairs, group.outlier_fraction), (8, [0.0, 0.1][g]));
        let names: Vec<&str> = group.tables.iter().map(|t| t.metric).collect();
        assert_eq!(
            names,
            [
                "converged",
                "success",
                "final_true_error_mm",
                "final_true_error_deg",
                "steps",
                "time_to_true_tolerance_s"
            ]
        );
        for table in &group.tables {
            assert_eq!(table.rows.len(), 3);
            let p: Vec<f64> = table.rows.iter().map(|r| r.p()).collect();
            let holm = vservo::stats::holm_adjusted(&p);
            for (r, h) in table.rows.iter().zip(holm) {
                assert_eq!(r.p_holm(), h);
            }
        }
        // the cells of this group: estimator-major, so truth g, epnp 2 + g, ekf 4 + g
        let cells = [g, 2 + g, 4 + g];
        for (row, (a, b)) in group.tables[0].rows.iter().zip([(0, 1), (0, 2), (1, 2)]) {
            let sweep::compare::PairRow::McNemar(m) = row else {
                panic!("converged is McNemar's")
            };
            let (mut x, mut y) = (0, 0);
            for k in 0..8 {
                let (p, q) = (trial(cells[a], k).converged, trial(cells[b], k).converged);
                x += u64::from(p && !q);
                y += u64::from(!p && q);
            }
            assert_eq!((m.test.b, m.test.c), (x, y), "{:?}", m.pair);
            assert_eq!(m.test.p, vservo::stats::mcnemar_exact(x, y).p);
        }
        // steps: a trial that did not converge is a failure of that pair
        for (row, (a, b)) in group.tables[4].rows.iter().zip([(0, 1), (0, 2), (1, 2)]) {
            let sweep::compare::PairRow::Wilcoxon(w) = row else {
                panic!("steps are Wilcoxon's")
            };
            let (mut first, mut second, mut both) = (0, 0, 0);
            for k in 0..8 {
                match (trial(cells[a], k).converged, trial(cells[b], k).converged) {
                    (false, true) => first += 1,
                    (true, false) => second += 1,
                    (false, false) => both += 1,
                    _ => {}
                }
            }
            assert_eq!(
                (w.first_only_failed, w.second_only_failed, w.both_failed),
                (first, second, both)
            );
            assert_eq!(w.median_difference_pairs, 8 - first - second - both);
        }
    }
    // the truth converges at 2 px where the estimators often do not: measured here
    let table = c.table();
    assert!(table.contains("truth vs epnp"), "{table}");
    // a file cut short, or another sweep's, is refused
    let cut = &csv[..csv.len() - 30];
    let e = sweep::compare::compare(&s, &mut std::io::Cursor::new(cut)).unwrap_err();
    assert!(e.contains("incomplete"), "{e}");
    let short: Vec<u8> = csv[..csv.len() - 1]
        .iter()
        .rposition(|&b| b == b'\n')
        .map(|i| csv[..=i].to_vec())
        .unwrap();
    let e = sweep::compare::compare(&s, &mut std::io::Cursor::new(&short)).unwrap_err();
    assert!(e.contains("incomplete"), "{e}");
    let other = sweep(&closed_loop(&["truth", "posit", "ekf"], &[2.0], &[0.0, 0.1], 8));
    let e = sweep::compare::compare(&other, &mut std::io::Cursor::new(&csv)).unwrap_err();
    assert!(e.contains("not this sweep's"), "{e}");
}

#[test]
fn results_do_not_depend_on_the_number_of_threads() {
    let s = sweep(&closed_loop(
        &["truth", "posit", "epnp", "epnp-gn", "ekf"],
        &[0.5, 2.0],
        &[0.0, 0.1],
        6,
    ));
    let (one, summary_one) = run(&s, Some(1));
    let (three, summary_three) = run(&s, Some(3));
    assert_eq!(one, three);
    assert_eq!(summary_one, summary_three);
    let csv = |rows: &[TrialRow]| {
        let mut out = Vec::new();
        s.write_csv_header(&mut out).unwrap();
        rows.iter().for_each(|r| s.write_csv_row(&mut out, r).unwrap());
        out
    };
    assert_eq!(csv(&one), csv(&three));
    // a trial is a pure function of its index: run alone, it gives its row
    for i in [0u64, 17, 59, 119] {
        assert_eq!(s.run_trial(i).unwrap(), one[i as usize]);
    }
    // and the rows are in trial order, every cell over the same starts
    for (i, r) in one.iter().enumerate() {
        assert_eq!(r.index, i as u64);
        assert_eq!((r.cell, r.replicate), (i / 6, i % 6));
    }
    // the same with the pose-estimation experiment
    let p = sweep(&pose_sweep(
        &["posit", "epnp"],
        &[1.0],
        json!({"count": 300, "distance_m": [0.5], "rotation_spread_deg": 30}),
    ));
    assert_eq!(run(&p, Some(1)), run(&p, Some(2)));
}

#[test]
fn a_closed_loop_trial_is_the_run_of_its_own_scenario() {
    let s = sweep(&closed_loop(&["truth", "epnp", "ekf"], &[1.0], &[0.1], 4));
    let (rows, _) = run(&s, None);
    let mut estimated = 0;
    for r in &rows {
        let TrialOutcome::ClosedLoop(t) = &r.outcome else {
            unreachable!()
        };
        let scenario = s.trial_scenario(r.index).unwrap();
        // through JSON, as `vservo sweep --trial N` prints it and `vservo run` reads it
        let scenario = Scenario::from_json(&serde_json::to_string(&scenario).unwrap(), "<trial>").unwrap();
        let setup = pbvs::setup(&scenario, scenario.pbvs.as_ref().unwrap(), "<trial>").unwrap();
        let (lo, hi) = match &setup.start {
            vservo::robot::RobotModel::Arm(a) => (a.arm().limits().lower().to_vec(), a.arm().limits().upper().to_vec()),
            _ => unreachable!(),
        };
        let mut metrics = PbvsAccumulator::new(lo, hi).with_image(scenario.camera.size());
        let mut errors = Vec::new();
        pbvs::run(&scenario, &setup, &mut metrics_observer(&mut metrics, &mut errors)).unwrap();
        let m = &metrics.runs[0];
        assert_eq!(m.run, s.cells[r.cell].source.name());
        assert_eq!((m.steps, m.converged), (t.steps, t.converged), "trial {}", r.index);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + a.abs());
        assert!(
            close(m.final_flange_error_mm, t.final_flange_error.0),
            "trial {}",
            r.index
        );
        assert!(
            close(m.final_flange_error_deg, t.final_flange_error.1),
            "trial {}",
            r.index
        );
        // the RMS estimation error, from the steps' estimates and true poses directly
        let independent = match t.rms_estimation_error {
            Some(_) if m.run == "truth" => Some((0.0, 0.0)),
            _ if errors.is_empty() => None,
            _ => {
                let n = errors.len() as f64;
                let rms = |f: fn(&(f64, f64)) -> f64| (errors.iter().map(|e| f(e).powi(2)).sum::<f64>() / n).sqrt();
                Some((rms(|e| e.0), rms(|e| e.1)))
            }
        };
        match (t.rms_estimation_error, independent) {
            (Some((mm, deg)), Some((imm, ideg))) => {
                assert!(
                    close(imm, mm) && close(ideg, deg),
                    "trial {}: {mm} mm {deg}° against {imm} mm {ideg}°",
                    r.index
                );
                if m.run != "truth" {
                    // 1 px of noise: not zero, so a wrong formula would show
                    assert!(mm > 0.01 && deg > 0.001, "trial {}: {mm} mm {deg}°", r.index);
                    estimated += 1;
                }
            }
            (None, None) => {}
            (a, b) => panic!("trial {}: {a:?} against {b:?}", r.index),
        }
        assert!(
            close(m.feature_excursion_px, t.max_feature_excursion_px.unwrap()),
            "trial {}",
            r.index
        );
    }
    assert_eq!(estimated, 8, "the epnp and ekf trials of the 4 starts");
}

/// The library's own PBVS metrics as an observer, and beside them each step's
/// estimation error computed here, not by the library: the distance ‖t̂ − t‖ (mm)
/// between the estimated and true translations, and the angle (degrees) between the
/// rotations from their Frobenius distance, ‖R̂ − R‖_F = 2√2·sin(θ/2).
fn metrics_observer<'a>(m: &'a mut PbvsAccumulator, errors: &'a mut Vec<(f64, f64)>) -> impl pbvs::PbvsObserver + 'a {
    struct O<'a>(&'a mut PbvsAccumulator, &'a mut Vec<(f64, f64)>);
    impl pbvs::PbvsObserver for O<'_> {
        fn run_start(&mut self, run: &pbvs::PbvsRunStart) -> Result<(), String> {
            self.0.run_start(run);
            Ok(())
        }
        fn step(&mut self, _run: &pbvs::PbvsRunStart, step: &pbvs::PbvsStep) -> Result<(), String> {
            self.0.step(step);
            if let Some(e) = &step.estimate {
                let (est, truth) = (&e.camera_from_target, &step.camera_from_target);
                let dt = (est.translation.vector - truth.translation.vector).norm();
                let frobenius =
                    (est.rotation.to_rotation_matrix().matrix() - truth.rotation.to_rotation_matrix().matrix()).norm();
                let angle = 2.0 * (frobenius / (2.0 * 2f64.sqrt())).min(1.0).asin();
                self.1.push((dt * 1e3, angle.to_degrees()));
            }
            Ok(())
        }
        fn run_end(&mut self, _run: &pbvs::PbvsRunStart, end: &pbvs::PbvsRunEnd) -> Result<(), String> {
            self.0.run_end(end);
            Ok(())
        }
    }
    O(m, errors)
}

// ---------------------------------------------------------------- validation

#[test]
fn invalid_sweep_files_name_the_field() {
    let good = closed_loop(&["truth", "epnp"], &[0.0, 1.0], &[0.0], 3);
    let field_of = |edit: &dyn Fn(&mut Value)| {
        let mut v = good.clone();
        edit(&mut v);
        let e = sweep_err(&v);
        assert!(!e.to_string().contains('\n'), "{e}");
        assert!(
            e.to_string().starts_with("bad.json: ") || e.file.ends_with(".json"),
            "{e}"
        );
        e.field
    };
    assert_eq!(
        field_of(&|v| v["estimators"] = json!(["truth", "epnpp"])),
        "estimators[1]"
    );
    assert_eq!(field_of(&|v| v["estimators"] = json!([])), "estimators");
    assert_eq!(
        field_of(&|v| v["estimators"] = json!(["epnp", "epnp"])),
        "estimators[1]"
    );
    assert_eq!(field_of(&|v| v["noise_px"] = json!([0, -1])), "noise_px[1]");
    assert_eq!(
        field_of(&|v| v["outlier_fraction"] = json!([1.5])),
        "outlier_fraction[0]"
    );
    assert_eq!(field_of(&|v| v["laws"] = json!(["paper", "ibvss"])), "laws[1]");
    assert_eq!(field_of(&|v| v["starts"]["count"] = json!(0)), "starts.count");
    assert_eq!(
        field_of(&|v| v["starts"]["random_spread_deg"] = json!(0)),
        "starts.random_spread_deg"
    );
    assert_eq!(field_of(&|v| v["max_steps"] = json!(0)), "max_steps");
    assert_eq!(field_of(&|v| v["base"] = json!("nowhere.json")), "base");
    assert_eq!(field_of(&|v| v["base"] = json!("paper_pose_estimation.json")), "base");
    assert_eq!(field_of(&|v| v["name"] = json!("a/b")), "name");
    assert_eq!(field_of(&|v| v["seeed"] = json!(1)), "seeed");
    assert_eq!(field_of(&|v| v["starts"]["cuont"] = json!(1)), "starts.cuont");
    assert_eq!(
        field_of(&|v| v["poses"] = json!({"count": 1, "distance_m": [1]})),
        "poses"
    );
    let e = sweep_err(&{
        let mut v = good.clone();
        v["estimators"] = json!(["truth", "epnpgn"]);
        v
    });
    assert!(e.message.contains("did you mean `epnp-gn`?"), "{e}");
    // a law the scenario format does not know names the sweep's field, not the base's
    let e = sweep_err(&{
        let mut v = good.clone();
        v["laws"] = json!(["papr"]);
        v
    });
    assert_eq!((e.file.as_str(), e.field.as_str()), ("bad.json", "laws[0]"), "{e}");
    assert!(e.message.contains("paper"), "{e}");
    // pose-estimation sweeps
    let pose = pose_sweep(&["posit"], &[1.0], json!({"count": 10, "distance_m": [0.5]}));
    let pose_field = |edit: &dyn Fn(&mut Value)| {
        let mut v = pose.clone();
        edit(&mut v);
        sweep_err(&v).field
    };
    assert_eq!(
        pose_field(&|v| v["estimators"] = json!(["posit", "ekf"])),
        "estimators[1]"
    );
    assert_eq!(pose_field(&|v| v["estimators"] = json!(["truth"])), "estimators[0]");
    assert_eq!(
        pose_field(&|v| v["poses"]["distance_m"] = json!([0.01])),
        "poses.distance_m[0]"
    );
    assert_eq!(
        pose_field(&|v| v["poses"]["off_axis_deg"] = json!([90])),
        "poses.off_axis_deg[0]"
    );
    assert_eq!(
        pose_field(&|v| v["poses"]["rotation_spread_deg"] = json!(-1)),
        "poses.rotation_spread_deg"
    );
    assert_eq!(pose_field(&|v| v["starts"] = json!({"count": 3})), "starts");
    assert_eq!(pose_field(&|v| v["experiment"] = json!("pose")), "experiment");
    // the replicates' bounds, 1 to MAX_REPLICATES, both ends
    assert_eq!(pose_field(&|v| v["poses"]["count"] = json!(0)), "poses.count");
    assert_eq!(
        pose_field(&|v| v["poses"]["count"] = json!(sweep::spec::MAX_REPLICATES + 1)),
        "poses.count"
    );
    let mut v = pose.clone();
    v.as_object_mut().unwrap().remove("poses");
    assert_eq!(sweep_err(&v).field, "poses");
}

#[test]
fn shipped_sweeps_are_valid() {
    for name in ["sweep_paper.json", "sweep_estimators.json", "sweep_report.json"] {
        let s = Sweep::load(&scenarios().join(name)).unwrap_or_else(|e| panic!("{e}"));
        assert!(s.trials() > 0, "{name}");
    }
    let paper = Sweep::load(&scenarios().join("sweep_paper.json")).unwrap();
    assert_eq!(paper.trials(), 10_000, "the issue's target size");
}

// ---------------------------------------------------------------- the command

#[cfg(feature = "record")]
mod command {
    use super::*;
    use std::path::Path;
    use std::process::Command;

    fn vservo() -> Command {
        Command::new(env!("CARGO_BIN_EXE_vservo"))
    }

    fn write_sweep(dir: &Path, v: &Value) -> PathBuf {
        let mut v = v.clone();
        // the base relative to the sweep file: here, an absolute path
        let base = v["base"].as_str().unwrap().to_string();
        v["base"] = json!(scenarios().join(base).display().to_string());
        let p = dir.join("s.json");
        std::fs::write(&p, v.to_string()).unwrap();
        p
    }

    #[test]
    fn the_csv_has_a_header_and_one_row_per_trial_and_the_summary_and_recording_follow() {
        let dir = tempfile::tempdir().unwrap();
        let v = closed_loop(&["truth", "posit", "ekf"], &[0.0, 1.0], &[0.0, 0.1], 5);
        let file = write_sweep(dir.path(), &v);
        let out = dir.path().join("out");
        let status = vservo()
            .args([
                "sweep",
                file.to_str().unwrap(),
                "--out-dir",
                out.to_str().unwrap(),
                "--quiet",
            ])
            .status()
            .unwrap();
        assert!(status.success());
        let csv = std::fs::read_to_string(out.join("trials.csv")).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "estimator,law,noise_px,outlier_fraction,start,seed,converged,success,stop,steps,\
             final_true_error_mm,final_true_error_deg,time_to_true_tolerance_s,final_flange_error_mm,\
             final_flange_error_deg,rms_estimation_error_mm,rms_estimation_error_deg,max_feature_excursion_px,\
             min_joint_margin_deg"
        );
        assert_eq!(lines.len(), 1 + 3 * 2 * 2 * 5);
        for (i, l) in lines[1..].iter().enumerate() {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), 19, "row {i}: {l}");
            assert!(["true", "false"].contains(&cells[6]), "row {i}: {l}");
            assert!(["true", "false"].contains(&cells[7]), "row {i}: {l}");
            assert_eq!(cells[4], (i % 5).to_string());
            assert!(cells[10].parse::<f64>().unwrap().is_finite());
            assert!(cells[13].parse::<f64>().unwrap().is_finite());
        }
        // the same as the library's rows
        let s = Sweep::load(&file).unwrap();
        let (rows, summary) = run(&s, None);
        let mut expected = Vec::new();
        s.write_csv_header(&mut expected).unwrap();
        rows.iter().for_each(|r| s.write_csv_row(&mut expected, r).unwrap());
        assert_eq!(csv.as_bytes(), &expected[..]);
        let json: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        assert_eq!(json["trials"], 60);
        assert_eq!(json["cells"].as_array().unwrap().len(), 12);
        assert_eq!(json["crlb"].as_array().unwrap().len(), 2);
        assert!(json["crlb"][1]["translation_mm"].as_f64().unwrap() > 0.0);
        assert!(json["run"]["wall_time_s"].as_f64().unwrap() > 0.0);
        let cell = &json["cells"][0];
        for key in [
            "estimator",
            "law",
            "noise_px",
            "converged_rate",
            "converged_ci95",
            "success_rate",
            "success_ci95",
            "steps_median",
            "steps_median_ci95",
            "steps_p95",
            "final_true_error_mm_median",
            "final_true_error_mm_median_ci95",
            "time_to_true_tolerance_s_median",
            "final_flange_error_mm_median",
            "final_flange_error_mm_p95",
            "rms_estimation_error_mm_median",
        ] {
            assert!(cell.get(key).is_some(), "summary cell lacks {key}: {cell}");
        }
        // the summary in the file is the library's, number for number (both read through
        // serde_json's parser, which may round the last bit of a number)
        let ours: Value = serde_json::from_str(&serde_json::to_string(&summary).unwrap()).unwrap();
        let mut theirs = json.clone();
        theirs.as_object_mut().unwrap().remove("run");
        // the comparisons are the second pass's, over the file written
        let comparisons = theirs.as_object_mut().unwrap().remove("comparisons").unwrap();
        assert_eq!(ours, theirs);
        let again = sweep::compare::compare(&s, &mut std::io::Cursor::new(csv.as_bytes())).unwrap();
        let again: Value = serde_json::from_str(&serde_json::to_string(&again).unwrap()).unwrap();
        assert_eq!(comparisons, again);
        assert_eq!(comparisons["estimators"].as_array().unwrap().len(), 2 * 2);
        // the recording: a blueprint, a plot per series and noise level, the bound
        let rec = vservo::record::readback::read_recording(&out.join("t.rrd")).unwrap();
        assert!(rec.blueprints >= 1);
        let success = &rec.other_timelines["noise_mpx"]["/plots/o0/success_rate/posit"];
        assert_eq!(success.iter().map(|(t, _)| *t).collect::<Vec<_>>(), vec![0, 1000]);
        // the interval's ends around each rate
        let low = &rec.other_timelines["noise_mpx"]["/plots/o0/converged_rate/posit/ci95_low"];
        let high = &rec.other_timelines["noise_mpx"]["/plots/o0/converged_rate/posit/ci95_high"];
        let rate = &rec.other_timelines["noise_mpx"]["/plots/o0/converged_rate/posit"];
        assert_eq!((low.len(), high.len()), (2, 2));
        for i in 0..2 {
            assert!(
                low[i].1 <= rate[i].1 && rate[i].1 <= high[i].1,
                "{low:?} {rate:?} {high:?}"
            );
        }
        let bound = &rec.other_timelines["noise_mpx"]["/plots/o0/estimation_error_mm/crlb"];
        assert_eq!(bound.len(), 2);
        assert!(
            rec.static_entities.iter().any(|e| e.starts_with("/hist/o1/ekf/")),
            "{:?}",
            rec.static_entities
        );
        // nothing left under a temporary name
        let names: Vec<String> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.ends_with(".part")), "{names:?}");
    }

    #[test]
    fn an_invalid_sweep_file_is_one_line_naming_the_field_and_exit_code_2() {
        let dir = tempfile::tempdir().unwrap();
        for (edit, field) in [
            (json!({"estimators": ["truth", "sqpnpp"]}), "estimators[1]"),
            (json!({"noise_px": [0, "one"]}), "noise_px[1]"),
            (
                json!({"starts": {"count": 3, "random_spread_deg": 500}}),
                "starts.random_spread_deg",
            ),
        ] {
            let mut v = closed_loop(&["truth"], &[0.0], &[0.0], 3);
            for (k, x) in edit.as_object().unwrap() {
                v[k] = x.clone();
            }
            let file = write_sweep(dir.path(), &v);
            let out = vservo().args(["sweep", file.to_str().unwrap()]).output().unwrap();
            assert_eq!(out.status.code(), Some(2), "{field}");
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(stderr.lines().count(), 1, "{stderr}");
            assert!(
                stderr.starts_with(&format!("error: {}: {field}: ", file.display())),
                "{stderr}"
            );
        }
        // --threads 0 and a trial beyond the grid are bad input too
        let file = write_sweep(dir.path(), &closed_loop(&["truth"], &[0.0], &[0.0], 3));
        let out = vservo()
            .args(["sweep", file.to_str().unwrap(), "--trial", "3"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2));
        let out = vservo()
            .args(["sweep", file.to_str().unwrap(), "--threads", "0", "--out-dir"])
            .arg(dir.path().join("o"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2));
        // and --trial prints a scenario that `vservo run` accepts
        let out = vservo()
            .args(["sweep", file.to_str().unwrap(), "--trial", "2"])
            .output()
            .unwrap();
        assert!(out.status.success());
        Scenario::from_json(&String::from_utf8_lossy(&out.stdout), "<trial>").unwrap();
    }
}

#[test]
fn a_pose_sweep_reports_bias_and_rms_per_component() {
    let s = sweep(&pose_sweep(
        &["posit-centroid", "epnp-gn"],
        &[0.0, 1.0],
        json!({"count": 40, "distance_m": [0.3], "off_axis_deg": [25], "rotation_spread_deg": 30}),
    ));
    let (_, summary) = run(&s, None);
    for c in pose_cells(&summary) {
        let (bias, rms) = (c.bias.expect("bias with estimates"), c.rms.expect("rms with estimates"));
        // the translation's RMS is the root of the components' mean squares
        let t = c.rms_translation_mm.unwrap();
        let from_components = (rms.x_mm.powi(2) + rms.y_mm.powi(2) + rms.z_mm.powi(2)).sqrt();
        assert!(
            (from_components - t).abs() <= 1e-9 * t + 1e-9,
            "{:?}: {from_components} vs {t}",
            c.key
        );
        for (b, r) in [
            (bias.x_mm, rms.x_mm),
            (bias.y_mm, rms.y_mm),
            (bias.z_mm, rms.z_mm),
            (bias.roll_deg, rms.roll_deg),
        ] {
            assert!(
                b.abs() <= r * (1.0 + 1e-12) + 1e-15,
                "{:?}: bias {b} above rms {r}",
                c.key
            );
        }
        if c.key.source.name() == "posit-centroid" && c.key.noise_px == 0.0 {
            // noise-free, the centroid reading's error is its bias, along X off axis
            // (4.5 mm at 0.3 m and 25°, the README's figure)
            assert!(
                bias.x_mm.abs() > 1.0 && (bias.x_mm.abs() - rms.x_mm).abs() < 0.05 * rms.x_mm,
                "{bias:?} {rms:?}"
            );
        }
    }
}
