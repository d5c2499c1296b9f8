//! The profile's squared-error kernels (`sse_lanes`, `gn_sums`) against summing what the
//! closed-form recurrence (`sweep_lanes`) visits: they must give the same bits, so
//! that the fit's search path, and with it every fitted number, is what it was before them.

use occufit::sim::closed_form::{gn_sums, sse_lanes, sweep_lanes, transition, GnSums, LANES, SSE_LANES};
use proptest::prelude::*;

const SCALE: f64 = 180.0 / std::f64::consts::PI;

/// The data: a smooth curve with some samples missing (NaN) where `mask` says so.
fn data(n: usize, mask: &[bool]) -> Vec<f64> {
    (0..n).map(|i| if mask[i % mask.len()] { f64::NAN } else { 3.0 * (0.07 * i as f64).sin() - 0.5 }).collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// Each lane of `sse_lanes` (any lane count, partly filled) is the in-order sum of what
    /// `sweep_lanes` visits for that lane, missing samples left out.
    #[test]
    fn sse_lanes_is_the_in_order_sum_of_sweep_lanes(
        gains in proptest::collection::vec((0.0f64..5.6, -0.7f64..3.7), 1..=SSE_LANES),
        e0 in -0.3f64..0.3, de0 in -2.0f64..2.0, tau0 in 0.0f64..0.01, n in 1usize..220,
        mask in proptest::collection::vec(proptest::bool::weighted(0.15), 1..17),
    ) {
        let h = 0.01;
        let kk: Vec<(f64, f64)> = gains.iter().map(|&(a, b)| (a.exp(), b.exp())).collect();
        let pm: Vec<[[f64; 2]; 2]> = kk.iter().map(|&(kp, kd)| transition(kp, kd, h)).collect();
        let y = data(n, &mask);
        let got = sse_lanes::<SSE_LANES>(&kk, &pm, e0, de0, tau0, &y, SCALE);
        let mut want = vec![0.0f64; kk.len()];
        for (c, (kc, pc)) in kk.chunks(LANES).zip(pm.chunks(LANES)).enumerate() {
            sweep_lanes(kc, pc, e0, de0, tau0, n, |l, i, e| {
                let d = e * SCALE - y[i];
                if !d.is_nan() {
                    want[c * LANES + l] += d * d;
                }
            });
        }
        for (l, g) in got.iter().enumerate() {
            let w = want.get(l).copied().unwrap_or(0.0);
            prop_assert_eq!(g.to_bits(), w.to_bits(), "lane {}: {} vs {}", l, g, w);
        }
    }

    /// `gn_sums` (the profile's inner quasi-Newton search): with uniform spacing its sums are the
    /// in-order sums over what `sweep_lanes` visits for the three gain pairs (the same bits), and
    /// with the spacing stepped time by time (`None`) the squared error agrees within 1e-9
    /// relative and the sensitivity sums within 1e-6 (they are difference quotients over a step of
    /// 1e-8 to 1e-6, which amplify a rounding difference of the responses up to 1e8 times).
    #[test]
    fn gn_sums_are_the_sums_over_the_three_responses(
        ln_kp in 0.0f64..5.6, ln_kd in -0.7f64..3.7, e0 in -0.3f64..0.3, de0 in -2.0f64..2.0,
        tau0 in 0.0f64..0.01, n in 1usize..220, step in 1e-8f64..1e-6, flip in proptest::bool::ANY,
        mask in proptest::collection::vec(proptest::bool::weighted(0.15), 1..17),
    ) {
        let h = 0.01;
        let d = if flip { -step } else { step };
        let kk = [(ln_kp.exp(), ln_kd.exp()), ((ln_kp + d).exp(), ln_kd.exp()), (ln_kp.exp(), (ln_kd + d).exp())];
        let inv = [1.0 / d, 1.0 / d];
        let pm: Vec<[[f64; 2]; 2]> = kk.iter().map(|&(kp, kd)| transition(kp, kd, h)).collect();
        let y = data(n, &mask);
        let times: Vec<f64> = (0..n).map(|i| i as f64 * h).collect();
        let got = gn_sums(kk, inv, e0, de0, tau0, &times, Some(h), &y, SCALE);
        let mut e = vec![[0.0f64; 3]; n];
        sweep_lanes(&kk, &pm, e0, de0, tau0, n, |l, i, v| e[i][l] = v);
        let mut want = GnSums { sse: 0.0, jtj: [0.0; 3], jtr: [0.0; 2] };
        for (ei, &yi) in e.iter().zip(&y) {
            let r = ei[0] * SCALE - yi;
            if r.is_nan() {
                continue;
            }
            let j1 = (ei[1] - ei[0]) * SCALE * inv[0];
            let j2 = (ei[2] - ei[0]) * SCALE * inv[1];
            want.sse += r * r;
            want.jtj[0] += j1 * j1;
            want.jtj[1] += j1 * j2;
            want.jtj[2] += j2 * j2;
            want.jtr[0] += j1 * r;
            want.jtr[1] += j2 * r;
        }
        prop_assert_eq!(got, want);
        let stepped = gn_sums(kk, inv, e0, de0, tau0, &times, None, &y, SCALE);
        let close = |a: f64, b: f64, s: f64| (a - b).abs() <= 1e-6 * s.max(1e-300);
        prop_assert!((stepped.sse - got.sse).abs() <= 1e-9 * got.sse.max(1e-300), "sse {} vs {}", stepped.sse, got.sse);
        let sj = got.jtj[0].max(got.jtj[2]);
        for k in 0..3 {
            prop_assert!(close(stepped.jtj[k], got.jtj[k], sj), "jtj[{}] {} vs {}", k, stepped.jtj[k], got.jtj[k]);
        }
        let sr = (got.sse * sj).sqrt();
        for k in 0..2 {
            prop_assert!(close(stepped.jtr[k], got.jtr[k], sr), "jtr[{}] {} vs {}", k, stepped.jtr[k], got.jtr[k]);
        }
    }
}
