//! Documented gain presets.

use crate::error::ControlError;
use crate::spo::SpoGains;
use nalgebra::Vector3;

/// Table 1 of 000 for the joints (base, link 2, end effector).
///
/// `k1 = 39`, `k2 = 507`, `ε0 = 1` correspond to a triple pole at `λd = 13`
/// (the table's `c = 13`); eq 34 then gives `α3 = sqrt(13/3) ≈ 2.08`. The table
/// instead lists `α3` = 2.58 (base), 10 (link 2) and 4.08 (end effector)
/// (ERRATA 5). Routh–Hurwitz requires `α3² < k1/ε0 = 39`, i.e. `α3 < 6.24`:
///
/// * `literal = true` returns exactly the table; it is **refused** with
///   [`ControlError::UnstableObserver`] because link 2's `α3 = 10` is unstable;
/// * `literal = false` keeps `k1, k2, ε0` and takes `α3` from eq 34 for every
///   joint, which is what the table's own `c = 13` implies.
///
/// # Errors
/// See above.
pub fn table1(literal: bool, dt: f64) -> Result<SpoGains<3>, ControlError> {
    let k1 = Vector3::repeat(39.0);
    let k2 = Vector3::repeat(507.0);
    let eps0 = Vector3::repeat(1.0);
    let alpha3 = if literal {
        Vector3::new(2.58, 10.0, 4.08)
    } else {
        Vector3::repeat((13.0f64 / 3.0).sqrt())
    };
    SpoGains::explicit(k1, k2, eps0, alpha3, dt)
}

#[cfg(test)]
mod tests {
    use crate::error::{ControlError, ObserverCondition};

    #[test]
    fn literal_table1_is_refused_on_link2() {
        match super::table1(true, 1e-3) {
            Err(ControlError::UnstableObserver {
                joint: 1,
                condition: ObserverCondition::Alpha3TooLarge { .. },
            }) => {}
            other => panic!("{other:?}"),
        }
        assert!(super::table1(false, 1e-3).is_ok());
    }
}
