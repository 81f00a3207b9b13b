//! Unit conversion at the configuration boundary.
//!
//! Fields are stored in SI (radians); configuration files spell them in
//! degrees. Use as `#[serde(rename = "x_deg", with = "teleop_control::units::degrees")]`.

/// Serialize radians as degrees and deserialize degrees into radians.
pub mod degrees {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Write a radian value as degrees.
    ///
    /// # Errors
    /// Those of the serializer.
    pub fn serialize<S: Serializer>(rad: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(rad.to_degrees())
    }

    /// Read degrees into radians.
    ///
    /// # Errors
    /// Those of the deserializer.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        f64::deserialize(d).map(f64::to_radians)
    }
}
