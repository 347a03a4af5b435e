// Growth mechanics at a quadrature point, F = Fe Fg and the two stress forms; twin of
// `physics::mechanics`. The pipeline's override constants pick the stress form and whether the
// scene grows at all; naga folds the branches away.

// `mechanics.formulation`: 0 = consistent (P = Jg Pe Fg⁻ᵀ), 1 = paper (P = Pe).
override FORM: u32 = 0u;
// false: Fg = I everywhere, no growth code is compiled.
override GROWTH: bool = true;

// Fe = F Fg⁻¹ with F = I + H (eq. 2a) and Je − 1 = ((J − 1) − (Jg − 1)) / Jg. The caller checks
// `is_inverted` (det Fe ≤ 0 or NaN).
fn elastic_state(h: Mat3, gr: TangentialGrowth) -> ElasticState {
    return elastic_state_with_jacobian(h, det_one_plus_minus_one(h), gr);
}

// As `elastic_state` for an F = I + H whose J − 1 is known already (F-bar sets det F̄ = J̄).
fn elastic_state_with_jacobian(h: Mat3, j_minus_1: f64, gr: TangentialGrowth) -> ElasticState {
    var s: ElasticState;
    if GROWTH {
        let fg_inv = growth_inverse(gr);
        s.je_minus_1 = (j_minus_1 - growth_jacobian_minus_1(gr)) / growth_jacobian(gr);
        s.he = growth_inverse_minus_identity(gr) + h * fg_inv;
    } else {
        s.je_minus_1 = j_minus_1;
        s.he = h;
    }
    s.fe = IDENTITY + s.he;
    s.fe_inv_t = inverse_transpose(s.fe);
    return s;
}

// ∛x for x > 0 in f64: an f32 first guess (f32 `pow` is right on lavapipe, f64 is not) and
// Newton steps y ← y − (y³ − x)/(3y²), each doubling the digits (2e-7 → 1e-14 → 1e-28).
fn cbrt(x: f64) -> f64 {
    var y = f64(pow(f32(x), 1.0 / 3.0));
    for (var k = 0u; k < 3u; k++) {
        y -= (y * y * y - x) / (3.0lf * y * y);
    }
    return y;
}

// F̄ = (J̄ / J)^{1/3} F: returns H̄ = F̄ − I with α in `alpha`, from H, J − 1 and J̄ − 1.
struct VolumeAveraged {
    h_bar: Mat3,
    alpha: f64,
}

fn volume_averaged_gradient(h: Mat3, j_minus_1: f64, j_bar_minus_1: f64) -> VolumeAveraged {
    let alpha = cbrt((1.0lf + j_bar_minus_1) / (1.0lf + j_minus_1));
    return VolumeAveraged(h * alpha + IDENTITY * (alpha - 1.0lf), alpha);
}

fn is_inverted(s: ElasticState) -> bool {
    return !(s.je_minus_1 > -1.0lf);
}

// The total first Piola–Kirchhoff stress.
fn first_piola(m: NeoHookean, s: ElasticState, gr: TangentialGrowth) -> Mat3 {
    let pe = stress(m, s);
    if GROWTH && FORM == 0u {
        return pe * growth_inverse(gr) * growth_jacobian(gr);
    }
    return pe;
}

// dP in the direction dF: dFe = dF Fg⁻¹, then dP = Jg dPe Fg⁻ᵀ (consistent) or dPe (paper).
fn first_piola_increment(m: NeoHookean, s: ElasticState, gr: TangentialGrowth, df: Mat3) -> Mat3 {
    if !GROWTH {
        return stress_increment(m, s, df);
    }
    let fg_inv = growth_inverse(gr);
    let dpe = stress_increment(m, s, df * fg_inv);
    if FORM == 0u {
        return dpe * fg_inv * growth_jacobian(gr);
    }
    return dpe;
}

// Jg W(Fe) (consistent) or W(Fe) (paper, eq. 14).
fn energy_density(m: NeoHookean, s: ElasticState, gr: TangentialGrowth) -> f64 {
    let w = strain_energy(m, s);
    if GROWTH && FORM == 0u {
        return growth_jacobian(gr) * w;
    }
    return w;
}
