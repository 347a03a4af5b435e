// The F-bar hexahedron (mean dilatation, variational form); twin of `backend::cpu::fbar`, where
// the formulas are derived: with F̄ = α F, α = (J̄/J)^{1/3}, Ŝ = P̂(F̄), β = ⅓ Ŝ:F,
// mₐ = Σ_p J_p F_p⁻ᵀ Grad Nₐ(p) dV_p / (V J̄) and wₐ = mₐ − F⁻ᵀ Grad Nₐ,
//   rₐ = Σ_q α [Ŝ Grad Nₐ + β wₐ] dV_q,
// and the tangent product is its derivative. Point data are recomputed in each pass over the
// quadrature points instead of being held for all eight.

// One point's deformation.
struct Kinematics {
    grad_n: array<Vec3, 8>,
    dv: f64,
    f: Mat3,
    f_inv_t: Mat3,
    j_minus_1: f64,
}

fn kinematics(x: array<Vec3, 8>, ue: array<Vec3, 8>, q: u32) -> Kinematics {
    let qp = quadrature_point(x, q);
    let h = displacement_gradient(ue, qp.grad_n);
    var k: Kinematics;
    k.grad_n = qp.grad_n;
    k.dv = qp.dv;
    k.j_minus_1 = det_one_plus_minus_one(h);
    k.f = IDENTITY + h;
    k.f_inv_t = inverse_transpose(k.f);
    return k;
}

struct Dilatation {
    j_bar_minus_1: f64,
    m: array<Vec3, 8>,
    volume: f64,
    inverted: bool,
}

// J̄ − 1 = Σ (J − 1) dV / V and mₐ.
fn dilatation(x: array<Vec3, 8>, ue: array<Vec3, 8>) -> Dilatation {
    var d: Dilatation;
    d.inverted = false;
    var excess = 0.0lf;
    d.volume = 0.0lf;
    for (var q = 0u; q < 8u; q++) {
        let k = kinematics(x, ue, q);
        if !(k.j_minus_1 > -1.0lf) {
            d.inverted = true;
            return d;
        }
        d.volume += k.dv;
        excess += k.j_minus_1 * k.dv;
        for (var a = 0u; a < 8u; a++) {
            d.m[a] += k.f_inv_t * k.grad_n[a] * ((1.0lf + k.j_minus_1) * k.dv);
        }
    }
    d.j_bar_minus_1 = excess / d.volume;
    let scale = 1.0lf / (d.volume * (1.0lf + d.j_bar_minus_1));
    for (var a = 0u; a < 8u; a++) {
        d.m[a] = d.m[a] * scale;
    }
    return d;
}

// α and the elastic state at F̄ (det F̄ = J̄ exactly).
struct Modified {
    alpha: f64,
    state: ElasticState,
}

fn modified(k: Kinematics, d: Dilatation, gr: TangentialGrowth) -> Modified {
    let avg = volume_averaged_gradient(k.f - IDENTITY, k.j_minus_1, d.j_bar_minus_1);
    return Modified(avg.alpha, elastic_state_with_jacobian(avg.h_bar, d.j_bar_minus_1, gr));
}

struct FbarResult {
    y: array<Vec3, 8>,
    inverted: bool,
}

fn fbar_residual(e: u32, x: array<Vec3, 8>, ue: array<Vec3, 8>) -> FbarResult {
    var out: FbarResult;
    let d = dilatation(x, ue);
    out.inverted = d.inverted;
    if d.inverted {
        return out;
    }
    for (var q = 0u; q < 8u; q++) {
        let k = kinematics(x, ue, q);
        let gr = growth_at(e, q);
        let md = modified(k, d, gr);
        if is_inverted(md.state) {
            out.inverted = true;
            return out;
        }
        let s = first_piola(material, md.state, gr);
        let beta = ddot(s, k.f) / 3.0lf;
        for (var a = 0u; a < 8u; a++) {
            let w = d.m[a] - k.f_inv_t * k.grad_n[a];
            out.y[a] += (s * k.grad_n[a] + w * beta) * (md.alpha * k.dv);
        }
    }
    return out;
}

struct FbarEnergy {
    value: f64,
    inverted: bool,
}

fn fbar_energy(e: u32, x: array<Vec3, 8>, ue: array<Vec3, 8>) -> FbarEnergy {
    var out = FbarEnergy(0.0lf, false);
    let d = dilatation(x, ue);
    if d.inverted {
        out.inverted = true;
        return out;
    }
    for (var q = 0u; q < 8u; q++) {
        let k = kinematics(x, ue, q);
        let gr = growth_at(e, q);
        let md = modified(k, d, gr);
        if is_inverted(md.state) {
            out.inverted = true;
            return out;
        }
        out.value += energy_density(material, md.state, gr) * k.dv;
    }
    return out;
}

// Δr for the direction v (see `backend::cpu::fbar::Prepared::apply` for the terms).
fn fbar_tangent_product(e: u32, x: array<Vec3, 8>, ue: array<Vec3, 8>, d: Dilatation, v: array<Vec3, 8>) -> array<Vec3, 8> {
    var d_ln_j_bar = 0.0lf;
    for (var a = 0u; a < 8u; a++) {
        d_ln_j_bar += dot3(d.m[a], v[a]);
    }
    let scale = 1.0lf / (d.volume * (1.0lf + d.j_bar_minus_1));
    var dm: array<Vec3, 8>;
    for (var a = 0u; a < 8u; a++) {
        dm[a] = -d.m[a] * d_ln_j_bar;
    }
    for (var q = 0u; q < 8u; q++) {
        let k = kinematics(x, ue, q);
        let df = displacement_gradient(v, k.grad_n);
        let f_term = k.f_inv_t * transpose(df) * k.f_inv_t;
        let t = (k.f_inv_t * ddot(k.f_inv_t, df) - f_term) * ((1.0lf + k.j_minus_1) * k.dv * scale);
        for (var a = 0u; a < 8u; a++) {
            dm[a] += t * k.grad_n[a];
        }
    }
    var y: array<Vec3, 8>;
    for (var q = 0u; q < 8u; q++) {
        let k = kinematics(x, ue, q);
        let gr = growth_at(e, q);
        let md = modified(k, d, gr);
        let s = first_piola(material, md.state, gr);
        let beta = ddot(s, k.f) / 3.0lf;
        let df = displacement_gradient(v, k.grad_n);
        let f_term = k.f_inv_t * transpose(df) * k.f_inv_t;
        let gamma = (d_ln_j_bar - ddot(k.f_inv_t, df)) / 3.0lf;
        let df_bar = (df + k.f * gamma) * md.alpha;
        let ds = first_piola_increment(material, md.state, gr, df_bar);
        let dbeta = (ddot(ds, k.f) + ddot(s, df)) / 3.0lf;
        for (var a = 0u; a < 8u; a++) {
            let g = k.grad_n[a];
            let w = d.m[a] - k.f_inv_t * g;
            let dw = dm[a] + f_term * g;
            let value = (s * g + w * beta) * gamma + ds * g + w * dbeta + dw * beta;
            y[a] += value * (md.alpha * k.dv);
        }
    }
    return y;
}
