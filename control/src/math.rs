//! Small scalar helpers shared by the laws (all branch-free of allocation).

/// `sign(x)` with `sign(0) = 0`.
#[inline]
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Eq. 19 of 000: `sat(x) = x/|x|` for `|x| ≥ ε`, `x/ε` inside the boundary layer.
#[inline]
pub fn sat(x: f64, eps: f64) -> f64 {
    (x / eps).clamp(-1.0, 1.0)
}

/// `|x|^r sign(x)`, the terminal attractor term of eqs 5 and 39.
#[inline]
pub fn sig_pow(x: f64, r: f64) -> f64 {
    x.abs().powf(r) * sign(x)
}
