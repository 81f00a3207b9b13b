//! Classical fourth-order Runge–Kutta on fixed-size state vectors.

use nalgebra::SVector;

/// One RK4 step of `ẋ = f(x, t)` from time `t` (s) over `h` (s).
#[inline]
pub fn rk4<const S: usize>(
    x: &SVector<f64, S>,
    t: f64,
    h: f64,
    mut f: impl FnMut(&SVector<f64, S>, f64) -> SVector<f64, S>,
) -> SVector<f64, S> {
    let k1 = f(x, t);
    let k2 = f(&(x + k1 * (h / 2.0)), t + h / 2.0);
    let k3 = f(&(x + k2 * (h / 2.0)), t + h / 2.0);
    let k4 = f(&(x + k3 * h), t + h);
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector1;

    #[test]
    fn fourth_order_on_a_time_varying_system() {
        // ẋ = -x + t, x(0) = 1  =>  x(t) = t - 1 + 2 e^{-t}
        let mut x = Vector1::new(1.0);
        for i in 0..100 {
            x = super::rk4(&x, i as f64 * 0.01, 0.01, |x, t| Vector1::new(t) - x);
        }
        assert!((x[0] - (2.0 * (-1.0f64).exp())).abs() < 1e-9);
    }
}
