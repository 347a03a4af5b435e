//! ln(1 + x) in f64 from + − × ÷ alone, the algorithm of its WGSL twin `ln_1p` in
//! `shaders/log.wgsl` (f64 `log` is wrong on lavapipe: Vulkan's extended instructions are 32-bit).
//!
//! Range reduction 1 + x = 2ᵏ m with m ∈ [√½, √2), then ln m = 2 atanh s with
//! s = (m − 1)/(m + 1), |s| ≤ 0.1716, by its odd series to s²³ (relative truncation < 1e-18);
//! ln 2 is split into a high part exact in k·ln2_hi and a low part (fdlibm's constants). Where
//! k = 0 the argument x is used as m − 1 directly, so digits of a small x are kept (log1p).

const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
const SQRT_2: f64 = std::f64::consts::SQRT_2;
const SQRT_HALF: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// ln(1 + x) for x > −1.
pub fn ln_1p(x: f64) -> f64 {
    let mut m = 1.0 + x;
    let mut f = x;
    let mut k = 0.0;
    if !(SQRT_HALF..SQRT_2).contains(&m) {
        while m >= SQRT_2 {
            m *= 0.5;
            k += 1.0;
        }
        while m < SQRT_HALF {
            m *= 2.0;
            k -= 1.0;
        }
        f = m - 1.0;
    }
    let s = f / (2.0 + f);
    let s2 = s * s;
    // atanh(s)/s − 1 = s²/3 + s⁴/5 + … + s²²/23, by Horner in s².
    let mut p = 1.0 / 23.0;
    let mut d = 21.0;
    while d > 1.0 {
        p = p * s2 + 1.0 / d;
        d -= 2.0;
    }
    let ln_m = 2.0 * s + 2.0 * s * (s2 * p);
    k * LN2_HI + (ln_m + k * LN2_LO)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agrees_with_the_standard_library() {
        let mut worst: f64 = 0.0;
        for i in 0..=20_000 {
            // 1 + x over (1e-3, 1e3), log-spaced, and small x on both sides of zero.
            let y = 10f64.powf(-3.0 + 6.0 * i as f64 / 20_000.0);
            for x in [y - 1.0, y * 1e-9, -y * 1e-9] {
                let rel = (ln_1p(x) - x.ln_1p()).abs() / x.ln_1p().abs();
                worst = worst.max(rel);
            }
        }
        assert!(worst < 1e-15, "worst relative difference {worst:e}");
    }
}
