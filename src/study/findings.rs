//! What the studies' numbers say about each claim: the derived figures the verdict rests
//! on and the criteria that turn them into one of three verdicts. The criteria are
//! written here once; `docs/verdict.md` states them in words beside the numbers.

use super::ekf_tuning::EkfStudy;
use super::estimators::EstimatorStudy;
use super::servo_response::ServoStudy;
use super::Verdict;
use serde::Serialize;

/// A claim's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum VerdictWord {
    /// The claim holds as stated.
    Holds,
    /// It holds only under conditions the verdict states.
    HoldsOnlyUnderStatedConditions,
    /// It does not hold.
    DoesNotHold,
}

impl VerdictWord {
    /// The words in the document.
    pub fn as_str(self) -> &'static str {
        match self {
            VerdictWord::Holds => "holds",
            VerdictWord::HoldsOnlyUnderStatedConditions => "holds only under stated conditions",
            VerdictWord::DoesNotHold => "does not hold",
        }
    }
}

/// How much larger (relative to the bound) an error must be to count as "poorer": 20 %,
/// several times the ±3–4 % sampling error of the RMS errors compared.
pub const POORER: f64 = 1.2;

/// An error this small (mm or degrees) is zero: what iterated POSIT, EPnP and EPnP+GN
/// leave on noise-free images (they converge to 1e-9 and better).
pub const EXACT: f64 = 1e-6;

/// A rank correlation at least this strong (in absolute value) across the estimators
/// counts as the response following the estimate.
pub const STRONG_CORRELATION: f64 = 0.8;

/// The RMS errors of an estimator on the paper's path at one noise level, each ÷ the bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoundRatios {
    /// X, Y, Z, roll, pitch, yaw.
    pub components: [f64; 6],
    /// The translation's length.
    pub translation: f64,
    /// The rotation angle.
    pub rotation: f64,
}

impl BoundRatios {
    /// The largest of X and Y.
    pub fn xy(&self) -> f64 {
        self.components[0].max(self.components[1])
    }

    /// The largest of roll, pitch, yaw.
    pub fn angles(&self) -> f64 {
        self.components[3..].iter().copied().fold(0.0, f64::max)
    }
}

/// Claim 1's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim1 {
    /// The verdict.
    pub verdict: VerdictWord,
    /// The noise level of the comparisons (px; the study's largest).
    pub noise_px: f64,
    /// POSIT's largest noise-free RMS error on the path: translation component (mm),
    /// angle (degrees).
    pub posit_noise_free: (f64, f64),
    /// POS's (the SOP model alone) noise-free RMS translation (mm) and rotation (degrees).
    pub pos_noise_free: (f64, f64),
    /// posit-centroid's noise-free RMS error in X and Y (mm), in Z (mm) and its largest
    /// angle (degrees).
    pub centroid_noise_free: (f64, f64, f64),
    /// POSIT ÷ the bound on the path.
    pub posit: BoundRatios,
    /// posit-centroid ÷ the bound.
    pub centroid: BoundRatios,
    /// POS ÷ the bound.
    pub pos: BoundRatios,
    /// EPnP+GN ÷ the bound (the maximum-likelihood reference).
    pub epnp_gn: BoundRatios,
    /// Sweep cells where posit-centroid's noise-free X bias exceeds the bound on X at
    /// 1 px, of all cells.
    pub centroid_cells_above_noise: (usize, usize),
    /// Per distance, the smallest off-axis angle at which it does (degrees), if any.
    pub centroid_crossover_deg: Vec<(f64, Option<f64>)>,
    /// The SOP approximation could explain a translation-only error: converged POSIT has a
    /// noise-free error and POS's rotation is good.
    pub sop_explains: bool,
    /// POSIT's X or Y is poorer (÷ bound) than its angles by [`POORER`].
    pub xy_pattern: bool,
}

fn ratios(study: &EstimatorStudy, estimator: &str, noise_px: f64) -> Option<BoundRatios> {
    let row = study.path.row(estimator, noise_px)?;
    let bound = study.path.bound(noise_px)?;
    let div = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    Some(BoundRatios {
        components: std::array::from_fn(|i| div(row.rms[i], bound.rms[i])),
        translation: div(row.rms_translation_mm, bound.translation_mm),
        rotation: div(row.rms_rotation_deg, bound.rotation_deg),
    })
}

fn max_of(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, f64::max)
}

/// Claim 1's figures and verdict.
pub fn claim1(study: &EstimatorStudy, noise_levels: &[f64]) -> Option<Claim1> {
    let noise = noise_levels.iter().copied().fold(0.0, f64::max);
    let free = |name: &str| study.path.row(name, 0.0);
    let posit0 = free("posit")?;
    let pos0 = free("pos")?;
    let centroid0 = free("posit-centroid")?;
    let posit = ratios(study, "posit", noise)?;
    let pos = ratios(study, "pos", noise)?;
    let centroid = ratios(study, "posit-centroid", noise)?;
    let epnp_gn = ratios(study, "epnp-gn", noise)?;
    let posit_noise_free = (max_of(&posit0.rms[..3]), max_of(&posit0.rms[3..]));
    let pos_noise_free = (pos0.rms_translation_mm, pos0.rms_rotation_deg);
    let centroid_noise_free = (
        centroid0.rms[0].max(centroid0.rms[1]),
        centroid0.rms[2],
        max_of(&centroid0.rms[3..]),
    );
    // where the centroid reading's bias exceeds the noise
    let mut above = 0;
    let mut cells = 0;
    let mut crossover = Vec::new();
    let mut distances: Vec<f64> = study.sweep.bounds.iter().map(|b| b.distance_m).collect();
    distances.dedup();
    for &d in &distances {
        let mut first = None;
        for b in study.sweep.bounds.iter().filter(|b| b.distance_m == d) {
            let Some(row) = study.sweep.row("posit-centroid", 0.0, d, b.off_axis_deg) else {
                continue;
            };
            let Some(bias) = row.bias else { continue };
            cells += 1;
            if bias[0].abs() > b.rms_1px[0] {
                above += 1;
                first = first.or(Some(b.off_axis_deg));
            }
        }
        crossover.push((d, first));
    }
    let sop_explains = posit_noise_free.0 > EXACT && pos.angles() * POORER < pos.xy().max(pos.components[2]);
    let xy_pattern = posit.xy() > POORER * posit.angles();
    let centroid_pattern =
        centroid_noise_free.0 > EXACT && centroid_noise_free.1 < EXACT && centroid_noise_free.2 < EXACT && above > 0;
    let verdict = match (xy_pattern || centroid_pattern, sop_explains) {
        (true, true) => VerdictWord::Holds,
        (true, false) => VerdictWord::HoldsOnlyUnderStatedConditions,
        (false, _) => VerdictWord::DoesNotHold,
    };
    Some(Claim1 {
        verdict,
        noise_px: noise,
        posit_noise_free,
        pos_noise_free,
        centroid_noise_free,
        posit,
        centroid,
        pos,
        epnp_gn,
        centroid_cells_above_noise: (above, cells),
        centroid_crossover_deg: crossover,
        sop_explains,
        xy_pattern,
    })
}

/// The EKF with the paper's tuning against a single-frame estimator in one condition.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim2Condition {
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// Path speed.
    pub speed: f64,
    /// The paper's cell better than POSIT in translation.
    pub paper_beats_posit_translation: bool,
    /// … in rotation.
    pub paper_beats_posit_rotation: bool,
    /// The best cell's q/r for the translation, and its RMS (mm).
    pub best_translation: (f64, f64),
    /// The best cell's q/r for the rotation, and its RMS (degrees).
    pub best_rotation: (f64, f64),
    /// Cells better than every single-frame estimator in both translation and rotation.
    pub cells_beating_single_frame: usize,
    /// Cells below the single-frame bound in both.
    pub cells_below_bound: usize,
    /// Cells of the grid.
    pub cells: usize,
}

/// Claim 2's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim2 {
    /// The verdict.
    pub verdict: VerdictWord,
    /// The paper's r and q.
    pub paper: (f64, f64),
    /// Per condition.
    pub conditions: Vec<Claim2Condition>,
    /// The largest relative difference of the RMS errors (translation or rotation) between
    /// cells with the same q/r, over every condition.
    pub same_ratio_spread: f64,
    /// Cells that share their q/r with another cell, of all cells.
    pub cells_sharing_a_ratio: usize,
    /// The largest ÷ the smallest RMS translation error of the grid, over the conditions.
    pub translation_span: f64,
}

/// The paper's EKF tuning.
pub const PAPER_R: f64 = 1000.0;
/// The paper's EKF tuning.
pub const PAPER_Q: f64 = 0.01;

/// Claim 2's figures and verdict.
pub fn claim2(study: &EkfStudy) -> Option<Claim2> {
    let mut conditions = Vec::new();
    let mut keys: Vec<(f64, f64)> = study.bounds.iter().map(|b| (b.noise_px, b.speed)).collect();
    keys.dedup();
    let mut span: f64 = 1.0;
    for &(n, s) in &keys {
        let cells: Vec<_> = study.cells.iter().filter(|c| c.noise_px == n && c.speed == s).collect();
        let bound = study.bound(n, s)?;
        let posit = study.reference("posit", n, s)?;
        let refs: Vec<_> = study
            .references
            .iter()
            .filter(|r| r.noise_px == n && r.speed == s)
            .collect();
        let best_t_single = refs
            .iter()
            .map(|r| r.errors.rms_translation_mm)
            .fold(f64::INFINITY, f64::min);
        let best_r_single = refs
            .iter()
            .map(|r| r.errors.rms_rotation_deg)
            .fold(f64::INFINITY, f64::min);
        let paper = study.cell(PAPER_R, PAPER_Q, n, s);
        let best = |f: &dyn Fn(&&super::ekf_tuning::EkfCell) -> f64| {
            cells
                .iter()
                .min_by(|a, b| f(a).total_cmp(&f(b)))
                .map(|c| (c.q / c.r, f(c)))
                .unwrap_or((f64::NAN, f64::NAN))
        };
        let (t_min, t_max) = cells.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), c| {
            (lo.min(c.errors.rms_translation_mm), hi.max(c.errors.rms_translation_mm))
        });
        if t_min > 0.0 {
            span = span.max(t_max / t_min);
        }
        conditions.push(Claim2Condition {
            noise_px: n,
            speed: s,
            paper_beats_posit_translation: paper
                .is_some_and(|p| p.errors.rms_translation_mm < posit.errors.rms_translation_mm),
            paper_beats_posit_rotation: paper
                .is_some_and(|p| p.errors.rms_rotation_deg < posit.errors.rms_rotation_deg),
            best_translation: best(&|c| c.errors.rms_translation_mm),
            best_rotation: best(&|c| c.errors.rms_rotation_deg),
            cells_beating_single_frame: cells
                .iter()
                .filter(|c| c.errors.rms_translation_mm < best_t_single && c.errors.rms_rotation_deg < best_r_single)
                .count(),
            cells_below_bound: cells
                .iter()
                .filter(|c| {
                    c.errors.rms_translation_mm < bound.translation_mm && c.errors.rms_rotation_deg < bound.rotation_deg
                })
                .count(),
            cells: cells.len(),
        });
    }
    // cells with the same q/r (within rounding of the decades)
    let mut spread: f64 = 0.0;
    let mut sharing = 0;
    for a in &study.cells {
        let mut shares = false;
        for b in &study.cells {
            let skip = std::ptr::eq(a, b)
                || a.noise_px != b.noise_px
                || a.speed != b.speed
                || ((a.q / a.r) / (b.q / b.r) - 1.0).abs() > 1e-9;
            if skip {
                continue;
            }
            shares = true;
            let rel = |x: f64, y: f64| (x - y).abs() / x.max(y).max(f64::MIN_POSITIVE);
            spread = spread
                .max(rel(a.errors.rms_translation_mm, b.errors.rms_translation_mm))
                .max(rel(a.errors.rms_rotation_deg, b.errors.rms_rotation_deg));
        }
        sharing += usize::from(shares);
    }
    let better_translation = conditions.iter().filter(|c| c.paper_beats_posit_translation).count();
    let better_rotation = conditions.iter().filter(|c| c.paper_beats_posit_rotation).count();
    let depends = span > 2.0;
    let verdict = if !depends || (better_translation == 0 && better_rotation == 0) {
        VerdictWord::DoesNotHold
    } else if better_translation == conditions.len() && better_rotation == conditions.len() {
        VerdictWord::Holds
    } else {
        VerdictWord::HoldsOnlyUnderStatedConditions
    };
    Some(Claim2 {
        verdict,
        paper: (PAPER_R, PAPER_Q),
        conditions,
        same_ratio_spread: spread,
        cells_sharing_a_ratio: sharing,
        translation_span: span,
    })
}

/// Spearman's rank correlation of two samples (average ranks for ties); `None` when one
/// of them does not vary or the lengths differ.
pub fn spearman(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 3 || !a.iter().chain(b).all(|x| x.is_finite()) {
        return None;
    }
    let ranks = |x: &[f64]| -> Vec<f64> {
        let mut idx: Vec<usize> = (0..x.len()).collect();
        idx.sort_by(|&i, &j| x[i].total_cmp(&x[j]));
        let mut r = vec![0.0; x.len()];
        let mut i = 0;
        while i < idx.len() {
            let mut j = i;
            while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
                j += 1;
            }
            for &k in &idx[i..=j] {
                r[k] = (i + j) as f64 / 2.0;
            }
            i = j + 1;
        }
        r
    };
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

/// One response metric's rank correlation with the loop's estimation error, across the
/// estimators, at one noise level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResponseCorrelation {
    /// The metric.
    pub metric: &'static str,
    /// Pixel noise σ (px).
    pub noise_px: f64,
    /// With the RMS rotation estimation error (signed so that positive means the better
    /// estimate gives the better response).
    pub with_rotation_error: Option<f64>,
    /// With the RMS translation estimation error (signed the same way).
    pub with_translation_error: Option<f64>,
}

/// Claim 3's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim3 {
    /// The verdict.
    pub verdict: VerdictWord,
    /// Noise-free, every estimator's loop converges in the truth's median steps (±1)
    /// except these.
    pub noise_free_unlike_truth: Vec<String>,
    /// Rank correlations (estimators other than the truth).
    pub correlations: Vec<ResponseCorrelation>,
    /// The settled error with several desired images ÷ with one, median over the
    /// estimators, at each noise level.
    pub desired_image_share: Vec<(f64, f64)>,
    /// Desired images of the settled experiment's second cell.
    pub desired_frames: usize,
}

/// The response metrics of the stop experiment and the settled one, with the sign that
/// makes "larger is better" (success) or "smaller is better" (the rest) agree.
pub const STOP_METRICS: [&str; 4] = ["success rate", "steps", "final error", "jitter"];
/// The settled experiment's metrics.
pub const SETTLE_METRICS: [&str; 2] = ["settled error", "settled jitter"];

/// Claim 3's figures and verdict.
pub fn claim3(study: &ServoStudy) -> Option<Claim3> {
    let estimators: Vec<&str> = study
        .variants
        .iter()
        .filter(|v| v.source != crate::sim::pbvs::PoseSource::Truth)
        .map(|v| v.name)
        .collect();
    let truth0 = study.stop_cell("truth", 0.0);
    let noise_free_unlike_truth = match truth0 {
        Some(t) => estimators
            .iter()
            .filter(|e| {
                study.stop_cell(e, 0.0).is_some_and(|c| {
                    c.success_rate < t.success_rate
                        || (c.steps_median.unwrap_or(f64::NAN) - t.steps_median.unwrap_or(f64::NAN)).abs() > 1.0
                        || (c.final_error_mm_median.unwrap_or(f64::NAN) / t.final_error_mm_median.unwrap_or(f64::NAN)
                            - 1.0)
                            .abs()
                            > 0.1
                })
            })
            .map(|e| e.to_string())
            .collect(),
        None => Vec::new(),
    };
    let mut noise: Vec<f64> = study.stop.iter().map(|c| c.noise_px).filter(|&n| n > 0.0).collect();
    noise.sort_by(f64::total_cmp);
    noise.dedup();
    let mut correlations = Vec::new();
    for &n in &noise {
        let cells: Vec<_> = estimators.iter().filter_map(|e| study.stop_cell(e, n)).collect();
        if cells.len() != estimators.len() {
            continue;
        }
        let er: Vec<f64> = cells
            .iter()
            .map(|c| c.estimation_error_deg_median.unwrap_or(f64::NAN))
            .collect();
        let et: Vec<f64> = cells
            .iter()
            .map(|c| c.estimation_error_mm_median.unwrap_or(f64::NAN))
            .collect();
        for metric in STOP_METRICS {
            // larger success is better: flip its sign so that +1 means "follows"
            let (values, sign): (Vec<f64>, f64) = match metric {
                "success rate" => (cells.iter().map(|c| c.success_rate).collect(), -1.0),
                "steps" => (cells.iter().map(|c| c.steps_median.unwrap_or(f64::NAN)).collect(), 1.0),
                "final error" => (
                    cells
                        .iter()
                        .map(|c| c.final_error_mm_median.unwrap_or(f64::NAN))
                        .collect(),
                    1.0,
                ),
                _ => (
                    cells
                        .iter()
                        .map(|c| c.jitter_deg_s_median.unwrap_or(f64::NAN))
                        .collect(),
                    1.0,
                ),
            };
            correlations.push(ResponseCorrelation {
                metric,
                noise_px: n,
                with_rotation_error: spearman(&er, &values).map(|r| sign * r),
                with_translation_error: spearman(&et, &values).map(|r| sign * r),
            });
        }
    }
    let frames = study.settle.iter().map(|c| c.desired_frames).max().unwrap_or(1);
    let mut settle_noise: Vec<f64> = study.settle.iter().map(|c| c.noise_px).collect();
    settle_noise.sort_by(f64::total_cmp);
    settle_noise.dedup();
    let mut desired_image_share = Vec::new();
    for &n in &settle_noise {
        let cells_k = |k: usize| -> Vec<_> { estimators.iter().filter_map(|e| study.settle_cell(e, n, k)).collect() };
        let (one, many) = (cells_k(1), cells_k(frames));
        let er: Vec<f64> = many
            .iter()
            .map(|c| c.estimation_error_deg_median.unwrap_or(f64::NAN))
            .collect();
        let et: Vec<f64> = many
            .iter()
            .map(|c| c.estimation_error_mm_median.unwrap_or(f64::NAN))
            .collect();
        for (metric, values) in [
            (
                SETTLE_METRICS[0],
                many.iter()
                    .map(|c| c.error_mm_median.unwrap_or(f64::NAN))
                    .collect::<Vec<_>>(),
            ),
            (
                SETTLE_METRICS[1],
                many.iter().map(|c| c.jitter_deg_s_median.unwrap_or(f64::NAN)).collect(),
            ),
        ] {
            correlations.push(ResponseCorrelation {
                metric,
                noise_px: n,
                with_rotation_error: spearman(&er, &values),
                with_translation_error: spearman(&et, &values),
            });
        }
        let shares: Vec<f64> = one
            .iter()
            .zip(&many)
            .filter_map(|(a, b)| Some(b.error_mm_median? / a.error_mm_median?))
            .collect();
        if let Some(m) = super::median(shares) {
            desired_image_share.push((n, m));
        }
    }
    let follows = |metric: &str| {
        correlations
            .iter()
            .any(|c| c.metric == metric && c.with_rotation_error.is_some_and(|r| r >= STRONG_CORRELATION))
    };
    let followed: Vec<&str> = STOP_METRICS
        .iter()
        .chain(SETTLE_METRICS.iter())
        .copied()
        .filter(|m| follows(m))
        .collect();
    let all = STOP_METRICS.len() + SETTLE_METRICS.len();
    let verdict = if followed.is_empty() {
        VerdictWord::DoesNotHold
    } else if followed.len() == all && noise_free_unlike_truth.is_empty() {
        VerdictWord::Holds
    } else {
        VerdictWord::HoldsOnlyUnderStatedConditions
    };
    Some(Claim3 {
        verdict,
        noise_free_unlike_truth,
        correlations,
        desired_image_share,
        desired_frames: frames,
    })
}

/// Every claim's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Findings {
    /// Claim 1.
    pub claim1: Claim1,
    /// Claim 2.
    pub claim2: Claim2,
    /// Claim 3.
    pub claim3: Claim3,
}

/// The findings of a verdict's studies; `None` when a study lacks a cell the criteria
/// need (a configuration without the paper's EKF cell, say).
pub fn findings(v: &Verdict) -> Option<Findings> {
    Some(Findings {
        claim1: claim1(&v.estimators, &v.config.estimators.noise_px)?,
        claim2: claim2(&v.ekf)?,
        claim3: claim3(&v.servo)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_of_monotone_and_tied_samples() {
        let a = [1.0, 2.0, 3.0, 4.0];
        assert!((spearman(&a, &[10.0, 20.0, 30.0, 40.0]).unwrap() - 1.0).abs() < 1e-12);
        assert!((spearman(&a, &[4.0, 3.0, 2.0, 1.0]).unwrap() + 1.0).abs() < 1e-12);
        // a monotone but non-linear relation is a perfect rank correlation
        assert!((spearman(&a, &[1.0, 8.0, 27.0, 1000.0]).unwrap() - 1.0).abs() < 1e-12);
        // ties get average ranks: ranks (0, 1.5, 1.5, 3) against (0, 1, 2, 3)
        let r = spearman(&a, &[1.0, 2.0, 2.0, 3.0]).unwrap();
        assert!((r - 4.5 / (4.5f64 * 5.0).sqrt()).abs() < 1e-12, "{r}");
        assert_eq!(spearman(&a, &[1.0, 1.0, 1.0, 1.0]), None);
        assert_eq!(spearman(&a[..2], &[1.0, 2.0]), None);
        assert_eq!(spearman(&a, &[1.0, f64::NAN, 2.0, 3.0]), None);
    }
}
