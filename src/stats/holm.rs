//! Holm's step-down adjusted p-values (Holm, "A simple sequentially rejective multiple
//! test procedure", Scand. J. Statist. 6, 1979).
//!
//! Sort the m p-values ascending, `p₍₁₎ ≤ … ≤ p₍ₘ₎`. The adjusted value of the i-th is
//! `max_{j ≤ i} min(1, (m − j + 1)·p₍ⱼ₎)`; a hypothesis is rejected at α when its adjusted
//! value is ≤ α, which is Holm's procedure (compare p₍ᵢ₎ with α/(m − i + 1), stop at the
//! first that fails). It holds the family-wise error rate at α under any dependence.

/// The adjusted p-values, in the input's order. NaN stays NaN and takes no part.
pub fn holm_adjusted(p: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..p.len()).filter(|&i| !p[i].is_nan()).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]).then(a.cmp(&b)));
    let m = order.len();
    let mut out = p.to_vec();
    let mut running: f64 = 0.0;
    for (i, &k) in order.iter().enumerate() {
        running = running.max(((m - i) as f64 * p[k]).min(1.0));
        out[k] = running;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_reference() {
        // statsmodels.stats.multitest.multipletests([0.01, 0.04, 0.03, 0.005],
        //   method="holm")[1] = [0.03, 0.06, 0.06, 0.02]
        let got = holm_adjusted(&[0.01, 0.04, 0.03, 0.005]);
        for (g, e) in got.iter().zip([0.03, 0.06, 0.06, 0.02]) {
            assert!((g - e).abs() < 1e-15, "{got:?}");
        }
        // multipletests([0.02, 0.011, 0.9, 0.5], method="holm")[1] = [0.06, 0.044, 1, 1]:
        // the running maximum keeps them monotone; capped at 1
        let got = holm_adjusted(&[0.02, 0.011, 0.9, 0.5]);
        for (g, e) in got.iter().zip([0.06, 0.044, 1.0, 1.0]) {
            assert!((g - e).abs() < 1e-15, "{got:?}");
        }
        assert_eq!(holm_adjusted(&[0.2]), vec![0.2]);
        assert!(holm_adjusted(&[]).is_empty());
        let got = holm_adjusted(&[f64::NAN, 0.01]);
        assert!(got[0].is_nan() && got[1] == 0.01);
    }
}
