//! The generated blocks of `docs/verdict.md`: every measured number of the document,
//! written from a [`Verdict`] between `<!-- generated:NAME -->` markers
//! ([`crate::doc_tables`]), and the check that the document still says what the studies
//! measure.

use super::ekf_tuning::EkfStudy;
use super::estimators::EstimatorStudy;
use super::findings::{findings, Claim1, Claim2, Claim3, Findings, VerdictWord, POORER, STRONG_CORRELATION};
use super::servo_response::ServoStudy;
use super::Verdict;
use crate::doc_tables::{compare_block, replace_block, BlockDifference, BlockError};

/// The relative tolerance of `vservo verdict --check` (or one unit of a number's last
/// printed digit, whichever is larger): the studies are deterministic, and a number
/// moves only when a different floating-point library flips a Monte-Carlo trial (one of
/// 200 loops is 0.5 % of a success rate, one step of a median), so 0.5 % lets that pass
/// and catches an edited table.
pub const CHECK_TOLERANCE: f64 = 0.005;

/// The blocks of the document, in order.
pub const BLOCKS: [&str; 15] = [
    "verdicts",
    "setup",
    "claim1-path",
    "claim1-noise-free",
    "claim1-sweep",
    "claim1-centroid",
    "claim1-findings",
    "claim2-grid",
    "claim2-summary",
    "claim2-findings",
    "claim3-stop",
    "claim3-settled",
    "claim3-correlation",
    "claim3-findings",
    "criteria",
];

/// A number with `d` decimals, `—` when missing or not finite.
fn num(x: Option<f64>, d: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.d$}"),
        _ => "—".into(),
    }
}

fn f(x: f64, d: usize) -> String {
    num(Some(x), d)
}

/// A delay (s) in whole milliseconds, `0` for less than half of one (no `-0`).
fn ms(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() && (1e3 * v).abs() < 0.5 => "0".into(),
        Some(v) => num(Some(1e3 * v), 0),
        None => "—".into(),
    }
}

/// A ratio as `1.47×`.
fn times(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.2}×")
    } else {
        "—".into()
    }
}

/// A signed number (`+0.12`, `-0.50`).
fn signed(x: Option<f64>, d: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:+.d$}"),
        _ => "—".into(),
    }
}

/// A value as a list of numbers: `0, 0.5, 1`.
fn list(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(", ")
}

/// A power of ten as `1e-4`, other numbers as they are.
fn decade(x: f64) -> String {
    let l = x.log10();
    if (l - l.round()).abs() < 1e-9 && !(0.0..=3.0).contains(&l) {
        format!("1e{}", l.round() as i64)
    } else {
        format!("{x}")
    }
}

fn table(header: &[String], rows: &[Vec<String>]) -> String {
    let mut out = format!("| {} |\n", header.join(" | "));
    out.push_str(&format!("|{}\n", "---|".repeat(header.len())));
    for r in rows {
        out.push_str(&format!("| {} |\n", r.join(" | ")));
    }
    out
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

const COMPONENTS: [&str; 6] = ["X mm", "Y mm", "Z mm", "roll °", "pitch °", "yaw °"];

fn verdicts(fi: &Findings) -> String {
    let c1 = &fi.claim1;
    let c2 = &fi.claim2;
    let c3 = &fi.claim3;
    let paper_cond = c2.conditions.iter().find(|c| c.speed == 1.0 && c.noise_px == 1.0);
    let rows = vec![
        vec![
            "1".into(),
            "POSIT estimates orientation well and translation poorly, because of the SOP model".into(),
            format!("**{}**", c1.verdict.as_str()),
            format!(
                "iterated POSIT has no SOP error (noise-free it is exact; POS, the SOP model alone, is off by {} mm and {}°, in rotation as much as in translation); at {} px its angles are {}–{} the bound, its X and Y {} and {}, from the one image point it reads them from; the centroid reading biases X and Y only",
                f(c1.pos_noise_free.0, 1),
                f(c1.pos_noise_free.1, 1),
                c1.noise_px,
                times(c1.posit.components[3..].iter().copied().fold(f64::INFINITY, f64::min)),
                times(c1.posit.angles()),
                times(c1.posit.components[0]),
                times(c1.posit.components[1]),
            ),
        ],
        vec![
            "2".into(),
            "the EKF estimates better, its accuracy depending on r and q".into(),
            format!("**{}**", c2.verdict.as_str()),
            format!(
                "with the paper's r = {}, q = {} it beats POSIT in translation in {} of {} conditions and in rotation in {}; only q/r matters (cells of equal q/r agree within {} %); {}",
                c2.paper.0,
                c2.paper.1,
                c2.conditions.iter().filter(|c| c.paper_beats_posit_translation).count(),
                c2.conditions.len(),
                c2.conditions.iter().filter(|c| c.paper_beats_posit_rotation).count(),
                f(100.0 * c2.same_ratio_spread, 1),
                match paper_cond {
                    Some(c) => format!(
                        "at 1 px on the paper's path {} of the {} cells beat every single-frame estimator in both translation and rotation and {} go below the single-frame bound in both",
                        c.cells_beating_single_frame, c.cells, c.cells_below_bound
                    ),
                    None => String::new(),
                }
            ),
        ],
        vec![
            "3".into(),
            "the better pose estimate gives the better PBVS response".into(),
            format!("**{}**", c3.verdict.as_str()),
            format!(
                "success under noise and the joint-rate jitter follow the estimate's scatter; the final accuracy follows the tolerance and the desired image ({} desired images cut the settled error to {} of one's); noise-free every loop but {} behaves as the truth's",
                c3.desired_frames,
                c3.desired_image_share
                    .iter()
                    .map(|(n, s)| format!("{} % at {n} px", f(100.0 * s, 0)))
                    .collect::<Vec<_>>()
                    .join(", "),
                if c3.noise_free_unlike_truth.is_empty() {
                    "none".to_string()
                } else {
                    c3.noise_free_unlike_truth.join(", ")
                }
            ),
        ],
    ];
    table(&strings(&["claim", "the paper says", "verdict", "in short"]), &rows)
}

fn setup(v: &Verdict) -> String {
    let e = &v.config.estimators;
    let k = &v.config.ekf;
    let s = &v.config.servo;
    let frames = v.estimators.path.frames;
    format!(
        "- Seed {seed}; the numbers are the same whatever the number of threads.\n\
         - Claim 1: the paper's path (`paper_pose_estimation.json`, {frames} frames) {runs} times with fresh noise at σ = {noise} px; a pose-estimation sweep of {poses} random poses per cell, the cube's centre {dist} m away and {off}° off axis (towards image right), turned up to {spread}° from facing the camera, at σ = {noise} px.\n\
         - Claim 2: the EKF with r = {r} px² and q = {q}, at σ = {knoise} px, on the paper's path at speed × {speeds}; {kruns} runs of the path per noise level and speed, the first {warm} s of each left out; the lag searched within ±{lag} s.\n\
         - Claim 3: the loop of `compare_pbvs_estimators.json` (tolerances {tm} mm / {td}° on {cf} consecutive frames) from {starts} random starts within ±{sspread}° per joint of the desired configuration, at σ = {snoise} px, at most {steps} steps, the jitter over the last {jw} steps; settled: the first {sstarts} starts at σ = {setnoise} px run {ssteps} steps without the stop, measured over the last {sw} steps, with {frames_list} desired images.\n",
        seed = v.config.seed,
        runs = e.path_runs,
        noise = list(&e.noise_px),
        poses = e.poses,
        dist = list(&e.distance_m),
        off = list(&e.off_axis_deg),
        spread = e.rotation_spread_deg,
        r = k.r.iter().map(|x| decade(*x)).collect::<Vec<_>>().join(", "),
        q = k.q.iter().map(|x| decade(*x)).collect::<Vec<_>>().join(", "),
        knoise = list(&k.noise_px),
        speeds = list(&k.speeds),
        kruns = k.runs,
        warm = k.warm_up_s,
        lag = k.max_lag_s,
        tm = v.servo.tolerance_mm,
        td = v.servo.tolerance_deg,
        cf = v.servo.consecutive_frames,
        starts = s.starts,
        sspread = s.spread_deg,
        snoise = list(&s.noise_px),
        steps = s.max_steps,
        jw = s.jitter_window,
        sstarts = s.settle.starts,
        setnoise = list(&s.settle.noise_px),
        ssteps = s.settle.steps,
        sw = s.settle.window,
        frames_list = s
            .settle
            .desired_frames
            .iter()
            .map(|k| k.to_string())
            .collect::<Vec<_>>()
            .join(" and "),
    )
}

fn claim1_path(e: &EstimatorStudy, noise: f64) -> String {
    let mut header = vec!["estimator".to_string()];
    header.extend(COMPONENTS.iter().map(|s| s.to_string()));
    header.push("translation mm".into());
    header.push("rotation °".into());
    let mut rows = Vec::new();
    let Some(b) = e.path.bound(noise) else {
        return String::new();
    };
    let mut bound_row = vec!["Cramér–Rao bound".to_string()];
    bound_row.extend(b.rms.iter().map(|x| f(*x, 2)));
    bound_row.push(f(b.translation_mm, 2));
    bound_row.push(f(b.rotation_deg, 2));
    rows.push(bound_row);
    for est in &e.estimators {
        let Some(r) = e.path.row(est.name, noise) else {
            continue;
        };
        let mut row = vec![format!("`{}`", est.name)];
        for i in 0..6 {
            row.push(format!("{} ({})", f(r.rms[i], 2), times(r.rms[i] / b.rms[i])));
        }
        row.push(format!(
            "{} ({})",
            f(r.rms_translation_mm, 2),
            times(r.rms_translation_mm / b.translation_mm)
        ));
        row.push(format!(
            "{} ({})",
            f(r.rms_rotation_deg, 2),
            times(r.rms_rotation_deg / b.rotation_deg)
        ));
        rows.push(row);
    }
    table(&header, &rows)
}

fn claim1_noise_free(e: &EstimatorStudy, noise: f64) -> String {
    let mut header = vec!["estimator".to_string()];
    header.extend(COMPONENTS.iter().map(|s| s.to_string()));
    let mut rows = Vec::new();
    for est in &e.estimators {
        let (Some(r0), Some(r1)) = (e.path.row(est.name, 0.0), e.path.row(est.name, noise)) else {
            continue;
        };
        let mut row = vec![format!("`{}`", est.name)];
        for i in 0..6 {
            row.push(format!("{} ({})", f(r0.rms[i], 2), signed(Some(r1.bias[i]), 2)));
        }
        rows.push(row);
    }
    let n = e.path.row("posit", noise).map_or(0, |r| r.estimates);
    format!(
        "RMS error without noise (in brackets: the mean error, the bias, at {noise} px over {n} frames, known to ±RMS/{})\n\n{}",
        f((n as f64).sqrt(), 0),
        table(&header, &rows)
    )
}

fn claim1_sweep(e: &EstimatorStudy, noise: f64) -> String {
    let mut header = vec!["estimator".to_string()];
    header.extend(COMPONENTS.iter().map(|s| s.split(' ').next().unwrap_or(s).to_string()));
    header.push("translation".into());
    header.push("rotation".into());
    let mut rows = Vec::new();
    for est in &e.estimators {
        let cells: Vec<_> = e
            .sweep
            .rows
            .iter()
            .filter(|r| r.estimator == est.name && r.noise_px == noise)
            .collect();
        if cells.is_empty() {
            continue;
        }
        let summary = |values: Vec<f64>| -> String {
            let max = values.iter().copied().fold(f64::NAN, f64::max);
            match super::median(values) {
                Some(m) => format!("{} ({})", times(m), times(max)),
                None => "—".into(),
            }
        };
        let mut row = vec![format!("`{}`", est.name)];
        for i in 0..6 {
            row.push(summary(
                cells
                    .iter()
                    .filter_map(|c| {
                        let b = e.sweep.bound(c.distance_m, c.off_axis_deg)?;
                        Some(c.rms?[i] / (noise * b.rms_1px[i]))
                    })
                    .collect(),
            ));
        }
        row.push(summary(cells.iter().filter_map(|c| c.translation_ratio).collect()));
        row.push(summary(cells.iter().filter_map(|c| c.rotation_ratio).collect()));
        rows.push(row);
    }
    table(&header, &rows)
}

fn claim1_centroid(e: &EstimatorStudy) -> String {
    let mut distances: Vec<f64> = e.sweep.bounds.iter().map(|b| b.distance_m).collect();
    distances.dedup();
    let mut angles: Vec<f64> = e.sweep.bounds.iter().map(|b| b.off_axis_deg).collect();
    angles.sort_by(f64::total_cmp);
    angles.dedup();
    let mut header = vec!["distance".to_string()];
    header.extend(angles.iter().map(|a| format!("{a}° off axis")));
    let rows: Vec<Vec<String>> = distances
        .iter()
        .map(|&d| {
            let mut row = vec![format!("{d} m")];
            for &a in &angles {
                let cell = match (e.sweep.row("posit-centroid", 0.0, d, a), e.sweep.bound(d, a)) {
                    (Some(r), Some(b)) => match r.bias {
                        Some(bias) => {
                            let text =
                                format!("{} ({})", signed(Some(bias[0]), 2), times(bias[0].abs() / b.rms_1px[0]));
                            if bias[0].abs() > b.rms_1px[0] {
                                format!("**{text}**")
                            } else {
                                text
                            }
                        }
                        None => "—".into(),
                    },
                    _ => "—".into(),
                };
                row.push(cell);
            }
            row
        })
        .collect();
    table(&header, &rows)
}

fn claim1_findings(c: &Claim1, e: &EstimatorStudy) -> String {
    let bound = e.path.bound(c.noise_px);
    let (bx, bz) = bound.map_or((f64::NAN, f64::NAN), |b| (b.rms[0], b.rms[2]));
    let crossover: Vec<String> = c
        .centroid_crossover_deg
        .iter()
        .map(|(d, a)| match a {
            Some(a) => format!("{a}° at {d} m"),
            None => format!("nowhere at {d} m"),
        })
        .collect();
    let mut out = String::new();
    out.push_str(&format!("**Verdict: {}.**\n\n", c.verdict.as_str()));
    out.push_str(&format!(
        "- Noise-free, iterated POSIT is {}: once it has iterated, the scaled-orthographic model leaves nothing. Its first iteration alone, POS — the SOP model itself — is off by {} mm and {}° RMS on the path: {} ÷ the bound at {} px in translation and {} in rotation, as poor in orientation as in position.\n",
        if c.posit_noise_free.0 < super::findings::EXACT && c.posit_noise_free.1 < super::findings::EXACT {
            "exact (every error below 1e-6 mm and 1e-6°)"
        } else {
            "not exact"
        },
        f(c.pos_noise_free.0, 1),
        f(c.pos_noise_free.1, 2),
        times(c.pos.translation),
        c.noise_px,
        times(c.pos.rotation),
    ));
    out.push_str(&format!(
        "- At {} px POSIT's angles are {}–{} the bound (EPnP+GN {}–{}), its Z {}, but its X and Y {} and {} (EPnP+GN {} and {}). POSIT takes X and Y from the image of its one reference point (eq. 9), whose noise enters them undiluted. Its whole translation error — mostly Z, which the bound itself puts {} above X ({} against {} mm) — is {} the bound, its rotation {}.\n",
        c.noise_px,
        times(c.posit.components[3..].iter().copied().fold(f64::INFINITY, f64::min)),
        times(c.posit.angles()),
        times(c.epnp_gn.components[3..].iter().copied().fold(f64::INFINITY, f64::min)),
        times(c.epnp_gn.angles()),
        times(c.posit.components[2]),
        times(c.posit.components[0]),
        times(c.posit.components[1]),
        times(c.epnp_gn.components[0]),
        times(c.epnp_gn.components[1]),
        times(bz / bx),
        f(bz, 2),
        f(bx, 2),
        times(c.posit.translation),
        times(c.posit.rotation),
    ));
    out.push_str(&format!(
        "- `posit-centroid`, noise-free, errs in X and Y only ({} mm RMS on the path; Z {} mm, angles {}°): taking the image centroid for the image of the cube's centre moves the translation, not the rotation — the paper's pattern. At {} px its X and Y are {} and {} the bound.\n",
        f(c.centroid_noise_free.0, 2),
        f(c.centroid_noise_free.1, 2),
        f(c.centroid_noise_free.2, 2),
        c.noise_px,
        times(c.centroid.components[0]),
        times(c.centroid.components[1]),
    ));
    out.push_str(&format!(
        "- Over the sweep its noise-free X bias exceeds the bound on X at 1 px in {} of {} cells (bold in the table): from {}. On the optical axis it vanishes; farther away the bound grows faster than the bias.\n",
        c.centroid_cells_above_noise.0,
        c.centroid_cells_above_noise.1,
        crossover.join(", "),
    ));
    out
}

fn claim2_grid(k: &EkfStudy, noise: f64) -> String {
    let mut out = String::new();
    let mut rs: Vec<f64> = k.cells.iter().map(|c| c.r).collect();
    rs.sort_by(f64::total_cmp);
    rs.dedup();
    let mut qs: Vec<f64> = k.cells.iter().map(|c| c.q).collect();
    qs.sort_by(f64::total_cmp);
    qs.dedup();
    let mut speeds: Vec<f64> = k.cells.iter().map(|c| c.speed).collect();
    speeds.sort_by(f64::total_cmp);
    speeds.dedup();
    let lag_ms = |l: Option<super::measures::Lag>| match l {
        Some(l) if l.at_limit => format!("≥ {}", f(1e3 * l.lag_s.abs(), 0)),
        Some(l) => ms(Some(l.lag_s)),
        None => "—".into(),
    };
    for &s in &speeds {
        out.push_str(&format!(
            "σ = {noise} px, path speed × {s}: RMS translation mm / rotation ° (lag of the translation / rotation, ms)\n\n"
        ));
        let mut header = vec!["r px² \\ q".to_string()];
        header.extend(qs.iter().map(|q| decade(*q)));
        let rows: Vec<Vec<String>> = rs
            .iter()
            .map(|&r| {
                let mut row = vec![decade(r)];
                for &q in &qs {
                    let text = match k.cell(r, q, noise, s) {
                        Some(c) => format!(
                            "{} / {} ({} / {})",
                            f(c.errors.rms_translation_mm, 2),
                            f(c.errors.rms_rotation_deg, 2),
                            lag_ms(c.errors.lag_translation),
                            lag_ms(c.errors.lag_rotation)
                        ),
                        None => "—".into(),
                    };
                    row.push(if r == super::findings::PAPER_R && q == super::findings::PAPER_Q {
                        format!("**{text}**")
                    } else {
                        text
                    });
                }
                row
            })
            .collect();
        out.push_str(&table(&header, &rows));
        out.push('\n');
    }
    out.trim_end().to_string() + "\n"
}

fn claim2_summary(k: &EkfStudy, c2: &Claim2) -> String {
    let header = strings(&[
        "σ px",
        "speed",
        "bound mm / °",
        "EPnP+GN mm / °",
        "POSIT mm / °",
        &format!("EKF r = {}, q = {}: mm / ° (lag ms)", c2.paper.0, c2.paper.1),
        "best EKF translation: q/r, mm",
        "best EKF rotation: q/r, °",
        "cells better than every single-frame estimator in both",
        "cells below the bound in both",
    ]);
    let rows: Vec<Vec<String>> = c2
        .conditions
        .iter()
        .map(|c| {
            let (n, s) = (c.noise_px, c.speed);
            let pair = |t: Option<f64>, r: Option<f64>| format!("{} / {}", num(t, 2), num(r, 2));
            let b = k.bound(n, s);
            let gn = k.reference("epnp-gn", n, s);
            let posit = k.reference("posit", n, s);
            let paper = k.cell(c2.paper.0, c2.paper.1, n, s);
            vec![
                format!("{n}"),
                format!("× {s}"),
                pair(b.map(|b| b.translation_mm), b.map(|b| b.rotation_deg)),
                pair(
                    gn.map(|g| g.errors.rms_translation_mm),
                    gn.map(|g| g.errors.rms_rotation_deg),
                ),
                pair(
                    posit.map(|g| g.errors.rms_translation_mm),
                    posit.map(|g| g.errors.rms_rotation_deg),
                ),
                match paper {
                    Some(p) => format!(
                        "{} ({} / {})",
                        pair(Some(p.errors.rms_translation_mm), Some(p.errors.rms_rotation_deg)),
                        ms(p.errors.lag_translation.map(|l| l.lag_s)),
                        ms(p.errors.lag_rotation.map(|l| l.lag_s))
                    ),
                    None => "—".into(),
                },
                format!("{}, {}", decade(c.best_translation.0), f(c.best_translation.1, 2)),
                format!("{}, {}", decade(c.best_rotation.0), f(c.best_rotation.1, 2)),
                format!("{} of {}", c.cells_beating_single_frame, c.cells),
                format!("{} of {}", c.cells_below_bound, c.cells),
            ]
        })
        .collect();
    table(&header, &rows)
}

fn claim2_findings(c: &Claim2, k: &EkfStudy) -> String {
    let mut out = format!("**Verdict: {}.**\n\n", c.verdict.as_str());
    let names = |pick: &dyn Fn(&super::findings::Claim2Condition) -> bool| -> String {
        let v: Vec<String> = c
            .conditions
            .iter()
            .filter(|x| pick(x))
            .map(|x| format!("{} px × {}", x.noise_px, x.speed))
            .collect();
        if v.is_empty() {
            "no condition".into()
        } else if v.len() == c.conditions.len() {
            format!("every condition ({})", v.join(", "))
        } else {
            v.join(", ")
        }
    };
    out.push_str(&format!(
        "- Only q/r matters: the {} cells that share their q/r with another agree within {} % (what differs is the fixed initial covariance, which a small q/r forgets more slowly than the warm-up). The grid is one curve along q/r, and along it the translation error changes by up to {}× within a condition.\n",
        c.cells_sharing_a_ratio,
        f(100.0 * c.same_ratio_spread, 1),
        f(c.translation_span, 0),
    ));
    out.push_str(&format!(
        "- With the paper's r = {}, q = {} (q/r = {}), the EKF beats POSIT in translation in {} and in rotation in {}.\n",
        c.paper.0,
        c.paper.1,
        decade(c.paper.1 / c.paper.0),
        names(&|x| x.paper_beats_posit_translation),
        names(&|x| x.paper_beats_posit_rotation),
    ));
    out.push_str(&format!(
        "- Some tuning beats every single-frame estimator in both translation and rotation in {}; some goes below the single-frame Cramér–Rao bound in both in {} — it fuses frames, the bound is one frame's.\n",
        names(&|x| x.cells_beating_single_frame > 0),
        names(&|x| x.cells_below_bound > 0),
    ));
    let paper = |n: f64, s: f64| k.cell(c.paper.0, c.paper.1, n, s);
    if let (Some(a), Some(b)) = (paper(1.0, 1.0), paper(1.0, 2.0)) {
        out.push_str(&format!(
            "- What costs the EKF its rotation is lag: with the paper's tuning at 1 px it follows the path's angles {} ms late at speed × 1 and {} ms at × 2 (the single-frame estimators within ±{} ms), its translation {} and {} ms; the smaller q/r, the smoother and the later.\n",
            ms(a.errors.lag_rotation.map(|l| l.lag_s)),
            ms(b.errors.lag_rotation.map(|l| l.lag_s)),
            f(
                1e3 * k
                    .references
                    .iter()
                    .flat_map(|r| [r.errors.lag_translation, r.errors.lag_rotation])
                    .flatten()
                    .map(|l| l.lag_s.abs())
                    .fold(0.0, f64::max),
                1
            ),
            ms(a.errors.lag_translation.map(|l| l.lag_s)),
            ms(b.errors.lag_translation.map(|l| l.lag_s)),
        ));
    }
    out
}

/// An interval as `lo–hi`, `—` for none.
fn range(ci: Option<[f64; 2]>, digits: usize) -> String {
    ci.map_or("—".into(), |[a, b]| format!("{}–{}", f(a, digits), f(b, digits)))
}

fn stop_tables(s: &ServoStudy) -> String {
    let mut noise: Vec<f64> = s.stop.iter().map(|c| c.noise_px).collect();
    noise.sort_by(f64::total_cmp);
    noise.dedup();
    let mut header = vec!["loop".to_string()];
    header.extend(noise.iter().map(|n| format!("σ = {n} px")));
    let table_of = |title: &str, cell: &dyn Fn(&super::servo_response::StopCell) -> String| -> String {
        let rows: Vec<Vec<String>> = s
            .variants
            .iter()
            .map(|v| {
                let mut row = vec![format!("`{}`", v.name)];
                for &n in &noise {
                    row.push(s.stop_cell(v.name, n).map_or("—".into(), cell));
                }
                row
            })
            .collect();
        format!("{title}\n\n{}", table(&header, &rows))
    };
    [
        table_of(
            "Converged (the loop's stop test fired), % of the trials [95 % Wilson interval], and median steps to converge, of the converged [95 % interval from order statistics]",
            &|c| {
                format!(
                    "{} % [{}] · {} [{}]",
                    f(100.0 * c.success_rate, 1),
                    range(c.converged_ci95.map(|[a, b]| [100.0 * a, 100.0 * b]), 1),
                    num(c.steps_median, 0),
                    range(c.steps_median_ci95, 0)
                )
            },
        ),
        table_of(
            "True flange error at the stop, median (mm / °) [95 % intervals from order statistics]",
            &|c| {
                format!(
                    "{} [{}] / {} [{}]",
                    num(c.final_error_mm_median, 2),
                    range(c.final_error_mm_median_ci95, 2),
                    num(c.final_error_deg_median, 3),
                    range(c.final_error_deg_median_ci95, 3)
                )
            },
        ),
        table_of(
            "Joint-rate jitter over the last steps, median (°/s), and the RMS estimation error in the loop, median (mm / °)",
            &|c| {
                format!(
                    "{} · {} / {}",
                    num(c.jitter_deg_s_median, 2),
                    num(c.estimation_error_mm_median, 2),
                    num(c.estimation_error_deg_median, 3)
                )
            },
        ),
    ]
    .join("\n")
}

fn settled_table(s: &ServoStudy) -> String {
    let mut noise: Vec<f64> = s.settle.iter().map(|c| c.noise_px).collect();
    noise.sort_by(f64::total_cmp);
    noise.dedup();
    let mut frames: Vec<usize> = s.settle.iter().map(|c| c.desired_frames).collect();
    frames.sort_unstable();
    frames.dedup();
    let (one, many) = (
        frames.first().copied().unwrap_or(1),
        frames.last().copied().unwrap_or(1),
    );
    let mut header = vec!["loop".to_string()];
    header.extend(
        noise
            .iter()
            .map(|n| format!("σ = {n} px: error mm / ° with {one} → {many} desired images")),
    );
    header.push(format!("jitter °/s at σ = {} px", noise.last().copied().unwrap_or(0.0)));
    let rows: Vec<Vec<String>> = s
        .variants
        .iter()
        .map(|v| {
            let mut row = vec![format!("`{}`", v.name)];
            for &n in &noise {
                let (a, b) = (s.settle_cell(v.name, n, one), s.settle_cell(v.name, n, many));
                row.push(format!(
                    "{} / {} → {} / {}",
                    num(a.and_then(|c| c.error_mm_median), 2),
                    num(a.and_then(|c| c.error_deg_median), 3),
                    num(b.and_then(|c| c.error_mm_median), 2),
                    num(b.and_then(|c| c.error_deg_median), 3),
                ));
            }
            let last = noise.last().copied().unwrap_or(0.0);
            row.push(num(
                s.settle_cell(v.name, last, one).and_then(|c| c.jitter_deg_s_median),
                2,
            ));
            row
        })
        .collect();
    table(&header, &rows)
}

fn correlation_table(c: &Claim3) -> String {
    let mut noise: Vec<f64> = c.correlations.iter().map(|r| r.noise_px).collect();
    noise.sort_by(f64::total_cmp);
    noise.dedup();
    let mut metrics: Vec<&str> = Vec::new();
    for r in &c.correlations {
        if !metrics.contains(&r.metric) {
            metrics.push(r.metric);
        }
    }
    let mut header = vec!["response".to_string()];
    header.extend(noise.iter().map(|n| format!("σ = {n} px: ρ rotation / translation")));
    let rows: Vec<Vec<String>> = metrics
        .iter()
        .map(|m| {
            let mut row = vec![m.to_string()];
            for &n in &noise {
                row.push(
                    match c.correlations.iter().find(|r| r.metric == *m && r.noise_px == n) {
                        Some(r) => format!(
                            "{} / {}",
                            signed(r.with_rotation_error, 2),
                            signed(r.with_translation_error, 2)
                        ),
                        None => "—".into(),
                    },
                );
            }
            row
        })
        .collect();
    table(&header, &rows)
}

fn claim3_findings(c: &Claim3, s: &ServoStudy) -> String {
    let mut out = format!("**Verdict: {}.**\n\n", c.verdict.as_str());
    let stop = |v: &str, n: f64| s.stop_cell(v, n);
    let high = s.stop.iter().map(|c| c.noise_px).fold(0.0, f64::max);
    if let (Some(t), Some(e)) = (stop("truth", 0.0), stop("ekf", 0.0)) {
        out.push_str(&format!(
            "- Noise-free, every single-frame estimator's loop converges like the truth's ({} steps, {} mm at the stop): their estimates are exact, and `posit-centroid`'s bias is the same in the desired and the current image, so it cancels. The EKF differs ({} steps, {} mm / {}°): its constant-velocity model lags while the arm moves.\n",
            num(t.steps_median, 0),
            num(t.final_error_mm_median, 2),
            num(e.steps_median, 0),
            num(e.final_error_mm_median, 2),
            num(e.final_error_deg_median, 3),
        ));
    }
    if let (Some(e), Some(p), Some(gn), Some(po)) = (
        stop("ekf", high),
        stop("epnp", high),
        stop("epnp-gn", high),
        stop("posit", high),
    ) {
        out.push_str(&format!(
            "- Under noise the loop stops only when its estimate stays within the tolerance for {} frames, so the estimate's scatter decides success: at {high} px the EKF (initialised by EPnP, fusing frames) converges in {} % of the trials, EPnP+GN in {} %, EPnP in {} %, POSIT in {} %, with rotation estimation errors of {}, {}, {} and {}°; the jitter of the joint rates follows the same order ({}, {}, {}, {}°/s).\n",
            s.consecutive_frames,
            f(100.0 * e.success_rate, 1),
            f(100.0 * gn.success_rate, 1),
            f(100.0 * p.success_rate, 1),
            f(100.0 * po.success_rate, 1),
            num(e.estimation_error_deg_median, 2),
            num(gn.estimation_error_deg_median, 2),
            num(p.estimation_error_deg_median, 2),
            num(po.estimation_error_deg_median, 2),
            num(e.jitter_deg_s_median, 2),
            num(gn.jitter_deg_s_median, 2),
            num(p.jitter_deg_s_median, 2),
            num(po.jitter_deg_s_median, 2),
        ));
    }
    if let (Some(e), Some(u)) = (stop("ekf", 1.0), stop("ekf-u", 1.0)) {
        out.push_str(&format!(
            "- A better estimate does not always help: told the commanded motion, the EKF's rotation error at 1 px drops from {}° to {}°, yet success ({} % / {} %), steps ({} / {}) and jitter ({} / {}°/s) do not change — the gain is made while the arm moves, the stop is decided near the goal where it hardly does.\n",
            num(e.estimation_error_deg_median, 3),
            num(u.estimation_error_deg_median, 3),
            f(100.0 * e.success_rate, 1),
            f(100.0 * u.success_rate, 1),
            num(e.steps_median, 0),
            num(u.steps_median, 0),
            num(e.jitter_deg_s_median, 2),
            num(u.jitter_deg_s_median, 2),
        ));
    }
    if let (Some(pc), Some(p)) = (stop("posit-centroid", 1.0), stop("posit", 1.0)) {
        out.push_str(&format!(
            "- Nor does a worse one always hurt: `posit-centroid`'s translation error in the loop is {} mm against POSIT's {} mm at 1 px, yet it succeeds in {} % of the trials against {} %: its bias cancels against the desired image's, and its scatter is smaller.\n",
            num(pc.estimation_error_mm_median, 2),
            num(p.estimation_error_mm_median, 2),
            f(100.0 * pc.success_rate, 1),
            f(100.0 * p.success_rate, 1),
        ));
    }
    let finals: Vec<f64> = s
        .stop
        .iter()
        .filter(|c| c.noise_px <= 1.0)
        .filter_map(|c| c.final_error_mm_median)
        .collect();
    let (lo, hi) = finals
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    // the settled errors and estimation errors across the estimators, at the middle
    // noise level with the most desired images
    let mut settle_noise: Vec<f64> = s.settle.iter().map(|c| c.noise_px).collect();
    settle_noise.sort_by(f64::total_cmp);
    settle_noise.dedup();
    let mid = settle_noise.get(settle_noise.len() / 2).copied().unwrap_or(1.0);
    let settled: Vec<_> = s
        .settle
        .iter()
        .filter(|x| x.variant != "truth" && x.noise_px == mid && x.desired_frames == c.desired_frames)
        .collect();
    let range = |v: Vec<f64>| {
        v.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)))
    };
    let (s_lo, s_hi) = range(settled.iter().filter_map(|x| x.error_mm_median).collect());
    let (e_lo, e_hi) = range(settled.iter().filter_map(|x| x.estimation_error_mm_median).collect());
    out.push_str(&format!(
        "- The final accuracy is the tolerance's and the desired image's: up to 1 px every loop stops {}–{} mm from the goal (the truth's {} mm) with a tolerance of {} mm. Run on without the stop, the loops settle at errors set mostly by the desired image: averaging {} of them leaves {} of the error of one. Then, at {mid} px, the estimators settle {}–{} mm from the goal ({} between the worst and the best) while their estimation errors span {}–{} mm ({}): the loop itself averages the estimate over many frames (each step moves it by λT of its error).\n",
        f(lo, 2),
        f(hi, 2),
        num(stop("truth", 1.0).and_then(|t| t.final_error_mm_median), 2),
        s.tolerance_mm,
        c.desired_frames,
        c.desired_image_share
            .iter()
            .map(|(n, x)| format!("{} % at {n} px", f(100.0 * x, 0)))
            .collect::<Vec<_>>()
            .join(", "),
        f(s_lo, 2),
        f(s_hi, 2),
        times(s_hi / s_lo),
        f(e_lo, 2),
        f(e_hi, 2),
        times(e_hi / e_lo),
    ));
    out
}

fn criteria() -> String {
    format!(
        "- Claim 1 holds if iterated POSIT errs noise-free (an SOP residue) and POSIT's X or Y is {} times poorer against the bound than its angles, or the centroid reading errs in X and Y only and above the noise somewhere; holds only under stated conditions if the pattern is there but not the SOP residue; does not hold otherwise.\n\
         - Claim 2 holds if the EKF with the paper's r and q beats POSIT in translation and rotation in every condition and the errors change more than twofold across the grid; holds only under stated conditions if it beats POSIT in some; does not hold otherwise.\n\
         - Claim 3 holds if every response metric follows the estimate (a rank correlation of at least {} with the rotation estimation error across the estimators, at some noise level) and noise-free every loop behaves as the truth's; holds only under stated conditions if some metrics follow; does not hold if none.\n",
        POORER, STRONG_CORRELATION
    )
}

/// Every block's content, in [`BLOCKS`]' order. Fails when the studies lack a cell the
/// findings need.
pub fn render(v: &Verdict) -> Result<Vec<(&'static str, String)>, String> {
    let fi =
        findings(v).ok_or("the studies lack a cell the verdict needs (the paper's EKF cell, a noise-free level, …)")?;
    let noise = fi.claim1.noise_px;
    let blocks = vec![
        ("verdicts", verdicts(&fi)),
        ("setup", setup(v)),
        ("claim1-path", claim1_path(&v.estimators, noise)),
        ("claim1-noise-free", claim1_noise_free(&v.estimators, noise)),
        ("claim1-sweep", claim1_sweep(&v.estimators, noise)),
        ("claim1-centroid", claim1_centroid(&v.estimators)),
        ("claim1-findings", claim1_findings(&fi.claim1, &v.estimators)),
        ("claim2-grid", claim2_grid(&v.ekf, 1.0)),
        ("claim2-summary", claim2_summary(&v.ekf, &fi.claim2)),
        ("claim2-findings", claim2_findings(&fi.claim2, &v.ekf)),
        ("claim3-stop", stop_tables(&v.servo)),
        ("claim3-settled", settled_table(&v.servo)),
        ("claim3-correlation", correlation_table(&fi.claim3)),
        ("claim3-findings", claim3_findings(&fi.claim3, &v.servo)),
        ("criteria", criteria()),
    ];
    debug_assert!(blocks.iter().map(|b| b.0).eq(BLOCKS.iter().copied()));
    Ok(blocks)
}

/// The blocks of `doc` that are missing or malformed (checked before the studies run).
pub fn check_markers(doc: &str) -> Result<(), BlockError> {
    for name in BLOCKS {
        crate::doc_tables::block(doc, name)?;
    }
    Ok(())
}

/// `doc` with every block rewritten from `blocks` ([`render`]).
pub fn rewrite(doc: &str, blocks: &[(&str, String)]) -> Result<String, BlockError> {
    let mut out = doc.to_string();
    for (name, content) in blocks {
        out = replace_block(&out, name, content)?;
    }
    Ok(out)
}

/// Every line of `doc`'s blocks that differs from `blocks` beyond [`CHECK_TOLERANCE`].
pub fn check(doc: &str, blocks: &[(&str, String)]) -> Result<Vec<BlockDifference>, BlockError> {
    let mut diffs = Vec::new();
    for (name, content) in blocks {
        diffs.extend(compare_block(doc, name, content, CHECK_TOLERANCE)?);
    }
    Ok(diffs)
}

/// The verdict word of each claim, for the terminal.
pub fn summary(v: &Verdict) -> Option<[(u8, VerdictWord); 3]> {
    let fi = findings(v)?;
    Some([(1, fi.claim1.verdict), (2, fi.claim2.verdict), (3, fi.claim3.verdict)])
}
