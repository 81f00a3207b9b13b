//! [`Checker`]: the configuration's range checks, naming the file and the key.

use super::ConfigError;

/// Range checks that name the file and the key.
pub struct Checker<'a> {
    /// File named in messages.
    pub file: &'a str,
}

impl Checker<'_> {
    /// `value` must be finite and within `min ..= max`.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] naming `key`.
    pub fn range(&self, key: &str, value: f64, min: f64, max: f64) -> Result<(), ConfigError> {
        if value.is_finite() && value >= min && value <= max {
            Ok(())
        } else {
            Err(ConfigError::OutOfRange {
                file: self.file.into(),
                key: key.into(),
                value,
                min,
                max,
            })
        }
    }

    /// Every element of `values` within `min ..= max`; keys are `key[i]`.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] for the first bad element.
    pub fn all(&self, key: &str, values: &[f64], min: f64, max: f64) -> Result<(), ConfigError> {
        for (i, &v) in values.iter().enumerate() {
            self.range(&format!("{key}[{i}]"), v, min, max)?;
        }
        Ok(())
    }

    /// An [`ConfigError::Invalid`] for `key`.
    pub fn invalid(&self, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.into(),
            key: key.into(),
            message: message.into(),
        }
    }
}
