// Compressible neo-Hookean material (paper eq. 2b); twin of `physics::material::NeoHookean`.

struct NeoHookean {
    lambda: f64,
    mu: f64,
}

struct ElasticState {
    fe: Mat3,
    // He = Fe − I.
    he: Mat3,
    fe_inv_t: Mat3,
    je_minus_1: f64,
}

// W(Fe) = λ/4 (Je² − 1) − (λ/2 + μ) ln Je + μ/2 (Fe:Fe − 3), Fe:Fe − 3 = 2 tr He + He:He.
fn strain_energy(m: NeoHookean, s: ElasticState) -> f64 {
    let jm1 = s.je_minus_1;
    let je2_minus_1 = jm1 * (jm1 + 2.0lf);
    let ln_je = ln_1p(jm1);
    return m.lambda / 4.0lf * je2_minus_1 - (m.lambda / 2.0lf + m.mu) * ln_je
        + m.mu / 2.0lf * (2.0lf * trace(s.he) + ddot(s.he, s.he));
}

// Pe = μ (Fe − Fe⁻ᵀ) + λ/2 (Je² − 1) Fe⁻ᵀ (paper eq. 3a).
fn stress(m: NeoHookean, s: ElasticState) -> Mat3 {
    let jm1 = s.je_minus_1;
    let je2_minus_1 = jm1 * (jm1 + 2.0lf);
    return (s.fe - s.fe_inv_t) * m.mu + s.fe_inv_t * (m.lambda / 2.0lf * je2_minus_1);
}

// dPe = μ dFe + λ Je² (Fe⁻ᵀ:dFe) Fe⁻ᵀ − (λ/2 (Je² − 1) − μ) Fe⁻ᵀ dFeᵀ Fe⁻ᵀ.
fn stress_increment(m: NeoHookean, s: ElasticState, dfe: Mat3) -> Mat3 {
    let jm1 = s.je_minus_1;
    let je2 = (1.0lf + jm1) * (1.0lf + jm1);
    let je2_minus_1 = jm1 * (jm1 + 2.0lf);
    let fit = s.fe_inv_t;
    let vol = ddot(fit, dfe);
    return dfe * m.mu + fit * (m.lambda * je2 * vol)
        - fit * transpose(dfe) * fit * (m.lambda / 2.0lf * je2_minus_1 - m.mu);
}
