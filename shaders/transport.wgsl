// Cell transport at a quadrature point of the deformed element (paper eq. 4); twin of
// `physics::transport` (see there for the weak form). Override constants drop the terms a scene
// does not have: no advection means no SUPG either.

override DIFFUSION: bool = true;
override ADVECTION: bool = true;
override REACTION: bool = true;
override SUPG: bool = true;
// `transport.advection_form`: false = paper (σ_w = ∇·v), true = conservative (σ_s = ∇·v).
override CONSERVATIVE: bool = false;

struct TransportCoefficients {
    diffusivity: f64,
    dt: f64,
}

struct TransportPoint {
    n: array<f64, 8>,
    grad_n: array<Vec3, 8>,
    dv: f64,
    v: Vec3,
    div_v: f64,
}

// τ = ((2/Δt)² + (2|v|/h)² + 9 (4D/h²)²)^(−1/2).
fn supg_tau(dt: f64, speed: f64, h: f64, diffusivity: f64) -> f64 {
    let a = 2.0lf / dt;
    let b = 2.0lf * speed / h;
    let d = 4.0lf * diffusivity / (h * h);
    return 1.0lf / sqrt(a * a + b * b + 9.0lf * d * d);
}

// h = 2|v| / Σₐ |v·∇Nₐ|, or 0 where v = 0.
fn streamline_length(v: Vec3, grad_n: array<Vec3, 8>) -> f64 {
    var sum = 0.0lf;
    for (var a = 0u; a < 8u; a++) {
        sum += abs(dot3(v, grad_n[a]));
    }
    if sum > 0.0lf {
        return 2.0lf * sqrt(dot3(v, v)) / sum;
    }
    return 0.0lf;
}

struct PointParameters {
    sigma_w: f64,
    sigma_s: f64,
    tau: f64,
}

fn point_parameters(k: TransportCoefficients, p: TransportPoint) -> PointParameters {
    var out = PointParameters(0.0lf, 0.0lf, 0.0lf);
    if ADVECTION {
        if CONSERVATIVE {
            out.sigma_s = p.div_v;
        } else {
            out.sigma_w = p.div_v;
        }
        if SUPG {
            let h = streamline_length(p.v, p.grad_n);
            if h > 0.0lf {
                var d = 0.0lf;
                if DIFFUSION {
                    d = k.diffusivity;
                }
                out.tau = supg_tau(k.dt, sqrt(dot3(p.v, p.v)), h, d);
            }
        }
    }
    return out;
}

// yᵢ += dv [Nᵢ c/Δt + D ∇Nᵢ·∇c − (v·∇Nᵢ) c − σ_w Nᵢ c + τ (v·∇Nᵢ)(c/Δt + v·∇c + σ_s c)].
fn transport_action(k: TransportCoefficients, p: TransportPoint, c: array<f64, 8>, y: ptr<function, array<f64, 8>>) {
    let s = point_parameters(k, p);
    var c_q = 0.0lf;
    var grad_c = Vec3(0.0lf, 0.0lf, 0.0lf);
    for (var a = 0u; a < 8u; a++) {
        c_q += p.n[a] * c[a];
        grad_c += p.grad_n[a] * c[a];
    }
    let v_grad_c = dot3(p.v, grad_c);
    let strong = c_q / k.dt + v_grad_c + s.sigma_s * c_q;
    for (var i = 0u; i < 8u; i++) {
        var galerkin = p.n[i] * c_q / k.dt;
        if DIFFUSION {
            galerkin += k.diffusivity * dot3(p.grad_n[i], grad_c);
        }
        var supg = 0.0lf;
        if ADVECTION {
            let v_grad_i = dot3(p.v, p.grad_n[i]);
            galerkin += -v_grad_i * c_q - s.sigma_w * p.n[i] * c_q;
            supg = s.tau * v_grad_i * strong;
        }
        (*y)[i] += p.dv * (galerkin + supg);
    }
}

// Aᵢⱼ += dv [Nᵢ Nⱼ/Δt + D ∇Nᵢ·∇Nⱼ − (v·∇Nᵢ) Nⱼ − σ_w Nᵢ Nⱼ + τ (v·∇Nᵢ)(Nⱼ/Δt + v·∇Nⱼ + σ_s Nⱼ)] at
// 8 i + j (row i = test function i): the matrix `transport_action` applies.
fn transport_matrix(k: TransportCoefficients, p: TransportPoint, a: ptr<function, array<f64, 64>>) {
    let s = point_parameters(k, p);
    var v_grad: array<f64, 8>;
    if ADVECTION {
        for (var j = 0u; j < 8u; j++) {
            v_grad[j] = dot3(p.v, p.grad_n[j]);
        }
    }
    for (var i = 0u; i < 8u; i++) {
        for (var j = 0u; j < 8u; j++) {
            var galerkin = p.n[i] * p.n[j] / k.dt;
            if DIFFUSION {
                galerkin += k.diffusivity * dot3(p.grad_n[i], p.grad_n[j]);
            }
            var supg = 0.0lf;
            if ADVECTION {
                galerkin += -p.n[j] * v_grad[i] - s.sigma_w * p.n[i] * p.n[j];
                supg = s.tau * v_grad[i] * (p.n[j] / k.dt + v_grad[j] + s.sigma_s * p.n[j]);
            }
            (*a)[8u * i + j] += p.dv * (galerkin + supg);
        }
    }
}

// rhsᵢ += dv (cₙ/Δt + R)(Nᵢ + τ v·∇Nᵢ).
fn transport_load(k: TransportCoefficients, p: TransportPoint, c_old: f64, reaction: f64, rhs: ptr<function, array<f64, 8>>) {
    let s = point_parameters(k, p);
    var source = c_old / k.dt;
    if REACTION {
        source += reaction;
    }
    for (var i = 0u; i < 8u; i++) {
        var w = p.n[i];
        if ADVECTION {
            w += s.tau * dot3(p.v, p.grad_n[i]);
        }
        (*rhs)[i] += p.dv * source * w;
    }
}

// The diagonal of one point's element matrix: Aᵢᵢ of `physics::transport::transport_point`.
fn transport_diagonal(k: TransportCoefficients, p: TransportPoint, d: ptr<function, array<f64, 8>>) {
    let s = point_parameters(k, p);
    for (var i = 0u; i < 8u; i++) {
        var a = p.n[i] * p.n[i] / k.dt;
        if DIFFUSION {
            a += k.diffusivity * dot3(p.grad_n[i], p.grad_n[i]);
        }
        if ADVECTION {
            let v_grad_i = dot3(p.v, p.grad_n[i]);
            a += -p.n[i] * v_grad_i - s.sigma_w * p.n[i] * p.n[i]
                + s.tau * v_grad_i * (p.n[i] / k.dt + v_grad_i + s.sigma_s * p.n[i]);
        }
        (*d)[i] += p.dv * a;
    }
}
