//! Energy diagnostics (paper section 7): dE/dt and d²E/dt² along the sequence of accepted steps,
//! and the intervals where d²E/dt² < 0, the paper's signature of elastic instability.
//!
//! The steps are nonuniform, so each derivative is that of the cubic through the four nearest
//! points (t_{i−1}, …, t_{i+2}, or the nearest window at the ends), evaluated at t_i: exact for
//! any cubic E(t), second-order accurate in general.

/// Derivatives at `t` of the Lagrange polynomial through the points (ts[k], es[k]).
fn lagrange_derivatives(ts: &[f64], es: &[f64], t: f64) -> (f64, f64) {
    let n = ts.len();
    let (mut d1, mut d2) = (0.0, 0.0);
    for k in 0..n {
        let others: Vec<f64> = (0..n).filter(|&m| m != k).map(|m| ts[m]).collect();
        let denom: f64 = others.iter().map(|&tm| ts[k] - tm).product();
        // ℓ_k(t) = Π (t − t_m) / denom: ℓ' = Σ_m Π_{l≠m} (t − t_l), ℓ'' = Σ_{m≠l} Π_{rest}.
        let mut first = 0.0;
        let mut second = 0.0;
        for m in 0..others.len() {
            first += (0..others.len())
                .filter(|&l| l != m)
                .map(|l| t - others[l])
                .product::<f64>();
            for l in 0..others.len() {
                if l != m {
                    second += (0..others.len())
                        .filter(|&p| p != m && p != l)
                        .map(|p| t - others[p])
                        .product::<f64>();
                }
            }
        }
        d1 += es[k] * first / denom;
        d2 += es[k] * second / denom;
    }
    (d1, d2)
}

/// (dE/dt, d²E/dt²) at every t_i; None where fewer than 4 points exist.
pub fn energy_rates(t: &[f64], e: &[f64]) -> Vec<Option<(f64, f64)>> {
    assert_eq!(t.len(), e.len());
    let n = t.len();
    (0..n)
        .map(|i| {
            if n < 4 {
                return None;
            }
            let start = i.saturating_sub(1).min(n - 4);
            let w = start..start + 4;
            Some(lagrange_derivatives(&t[w.clone()], &e[w], t[i]))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_are_exact_for_a_cubic_on_nonuniform_steps() {
        let t = [0.0, 0.1, 0.25, 0.3, 0.55, 0.6, 0.9, 1.4];
        let e = |t: f64| 2.0 - 3.0 * t + 5.0 * t * t - 7.0 * t * t * t;
        let de = |t: f64| -3.0 + 10.0 * t - 21.0 * t * t;
        let d2e = |t: f64| 10.0 - 42.0 * t;
        let values: Vec<f64> = t.iter().map(|&t| e(t)).collect();
        for (ti, r) in t.iter().zip(energy_rates(&t, &values)) {
            let (d1, d2) = r.unwrap();
            assert!(
                (d1 - de(*ti)).abs() < 1e-10,
                "dE/dt at {ti}: {d1} vs {}",
                de(*ti)
            );
            assert!(
                (d2 - d2e(*ti)).abs() < 1e-9,
                "d²E/dt² at {ti}: {d2} vs {}",
                d2e(*ti)
            );
        }
    }

    #[test]
    fn rates_converge_at_second_order_for_a_smooth_function() {
        let err = |h: f64| {
            // Steps of h, 1.3 h, 1.6 h, h, …
            let t: Vec<f64> = (0..12)
                .scan(0.0, |t, k| {
                    let now = *t;
                    *t += h * (1.0 + 0.3 * ((k % 3) as f64));
                    Some(now)
                })
                .collect();
            let e: Vec<f64> = t.iter().map(|t| t.sin()).collect();
            let r = energy_rates(&t, &e);
            (r[5].unwrap().1 + t[5].sin()).abs()
        };
        let order = (err(0.02) / err(0.01)).log2();
        assert!(order > 1.8, "order {order}");
    }

    #[test]
    fn too_few_points_give_no_rates() {
        assert!(
            energy_rates(&[0.0, 1.0, 2.0], &[0.0, 1.0, 4.0])
                .iter()
                .all(|r| r.is_none())
        );
    }
}
