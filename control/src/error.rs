//! Error type of the control crate: `Copy`, never allocates.

/// Which stability condition of the sliding perturbation observer failed.
///
/// The observer's error dynamics inside the boundary layer have the
/// characteristic polynomial `p³ + (k1/ε0)p² + (k2/ε0)p + α3²(k2/ε0)` (eq 27's
/// denominator, ERRATA 3). Routh–Hurwitz for a monic cubic `p³ + a p² + b p + c`
/// requires `a > 0`, `b > 0`, `c > 0` and `a·b > c`; the last one reduces to
/// `α3² < k1/ε0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObserverCondition {
    /// A gain that must be strictly positive and finite is not.
    NotPositive {
        /// Name of the gain (`k1`, `k2`, `eps0`, `alpha3`, `lambda_d`).
        gain: &'static str,
        /// Its value.
        value: f64,
    },
    /// Routh–Hurwitz `a·b > c`, i.e. `α3² < k1/ε0`, is violated: the
    /// continuous-time observer is unstable.
    Alpha3TooLarge {
        /// `α3²` (1/s).
        alpha3_squared: f64,
        /// `k1/ε0` (1/s), the bound `α3²` must stay below.
        k1_over_eps0: f64,
    },
    /// The forward-Euler discretisation at the control period is unstable
    /// (Jury test on the discrete characteristic polynomial failed), although the
    /// continuous observer may be stable: the poles are too fast for the period.
    DiscreteUnstable {
        /// Control period (s).
        dt: f64,
        /// Spectral radius bound reached (|a0| of the discrete polynomial or the
        /// Jury determinant that failed).
        jury_index: u8,
    },
}

/// Errors of the control crate.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ControlError {
    /// Observer gains for a joint are refused because the observer would be unstable.
    #[error("joint {joint}: observer gains rejected: {condition}")]
    UnstableObserver {
        /// Joint index (0-based).
        joint: usize,
        /// The condition that failed.
        condition: ObserverCondition,
    },
    /// A controller parameter is outside its allowed range.
    #[error("joint {joint}: parameter `{name}` = {value} is outside {min}..={max}")]
    OutOfRange {
        /// Joint index (0-based); `usize::MAX` for parameters that are not per joint.
        joint: usize,
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// The leader's target inertia is too small for the force-reflection
    /// gain and the follower's inertia uncertainty ([`crate::impedance`]).
    #[error(
        "joint {joint}: target inertia J_d = {target_inertia} kg·m² is not above \
         k_f·ρ·J_n,max = {bound:.4} kg·m²: a follower up to ρ lighter than its nominal model \
         puts an inertia error of up to that much into the reflected torque, and the leader's \
         effective inertia J_d + k_f (J − J_n) turns negative (unstable). Raise \
         leader.target_inertia or lower leader.force_gain"
    )]
    ReflectedInertia {
        /// Joint index (0-based).
        joint: usize,
        /// Configured `J_d` (kg·m²).
        target_inertia: f64,
        /// `k_f ρ J_n,max` (kg·m²), which `J_d` must exceed.
        bound: f64,
    },
}

impl core::fmt::Display for ObserverCondition {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            ObserverCondition::NotPositive { gain, value } => {
                write!(f, "`{gain}` = {value} must be finite and > 0")
            }
            ObserverCondition::Alpha3TooLarge {
                alpha3_squared,
                k1_over_eps0,
            } => write!(
                f,
                "alpha3^2 = {alpha3_squared:.4} is not below k1/eps0 = {k1_over_eps0:.4}; \
                 Routh-Hurwitz on p^3 + (k1/eps0)p^2 + (k2/eps0)p + alpha3^2 (k2/eps0) fails, \
                 the observer is unstable (choose alpha3 < {:.4})",
                k1_over_eps0.sqrt()
            ),
            ObserverCondition::DiscreteUnstable { dt, jury_index } => write!(
                f,
                "forward-Euler observer at dt = {dt} s is unstable (Jury condition {jury_index} \
                 fails): the poles are too fast for the control period"
            ),
        }
    }
}

/// Check that `value` lies in `min..=max` and is finite.
///
/// # Errors
/// [`ControlError::OutOfRange`] naming the parameter otherwise.
pub fn check_range(
    joint: usize,
    name: &'static str,
    value: f64,
    min: f64,
    max: f64,
) -> Result<f64, ControlError> {
    if value.is_finite() && value >= min && value <= max {
        Ok(value)
    } else {
        Err(ControlError::OutOfRange {
            joint,
            name,
            value,
            min,
            max,
        })
    }
}
