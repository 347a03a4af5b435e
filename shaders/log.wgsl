// ln(1 + x) in f64 from + − × ÷ alone; twin of `physics::log::ln_1p` (see there for the
// algorithm). f64 `log` is wrong on lavapipe, so it is not used.

const LN2_HI: f64 = 6.93147180369123816490e-1lf;
const LN2_LO: f64 = 1.90821492927058770002e-10lf;
const SQRT_2: f64 = 1.4142135623730951lf;
const SQRT_HALF: f64 = 0.7071067811865476lf;

fn ln_1p(x: f64) -> f64 {
    var m = 1.0lf + x;
    var f = x;
    var k = 0.0lf;
    if !(m >= SQRT_HALF && m < SQRT_2) {
        while m >= SQRT_2 {
            m *= 0.5lf;
            k += 1.0lf;
        }
        while m < SQRT_HALF {
            m *= 2.0lf;
            k -= 1.0lf;
        }
        f = m - 1.0lf;
    }
    let s = f / (2.0lf + f);
    let s2 = s * s;
    var p = 1.0lf / 23.0lf;
    var d = 21.0lf;
    while d > 1.0lf {
        p = p * s2 + 1.0lf / d;
        d -= 2.0lf;
    }
    let ln_m = 2.0lf * s + 2.0lf * s * (s2 * p);
    return k * LN2_HI + (ln_m + k * LN2_LO);
}
