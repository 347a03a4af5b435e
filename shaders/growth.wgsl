// Tangential growth of the cortex, Fg = g (I − N⊗N) + N⊗N (paper eq. 1a); twin of
// `physics::growth::TangentialGrowth`.

struct TangentialGrowth {
    g: f64,
    normal: Vec3,
}

// Fg⁻¹ = (1/g)(I − N⊗N) + N⊗N.
fn growth_inverse(gr: TangentialGrowth) -> Mat3 {
    let nn = outer(gr.normal, gr.normal);
    return (IDENTITY - nn) * (1.0lf / gr.g) + nn;
}

// Fg⁻¹ − I = (1/g − 1)(I − N⊗N).
fn growth_inverse_minus_identity(gr: TangentialGrowth) -> Mat3 {
    let nn = outer(gr.normal, gr.normal);
    return (IDENTITY - nn) * ((1.0lf - gr.g) / gr.g);
}

// Jg = g².
fn growth_jacobian(gr: TangentialGrowth) -> f64 {
    return gr.g * gr.g;
}

// Jg − 1 = (g − 1)(g + 1).
fn growth_jacobian_minus_1(gr: TangentialGrowth) -> f64 {
    return (gr.g - 1.0lf) * (gr.g + 1.0lf);
}
