//! A collector's declaration of the device its readings come from.

use serde::{Deserialize, Serialize};

use super::{MAX_CHANNELS, MAX_ID_LEN};

/// Highest nominal rate a device may declare, readings per second.
pub const MAX_RATE_HZ: f64 = 10_000.0;

/// What a collector says of its device in its hello: the server checks the readings of the
/// connection's streams against it, so a wrong channel count is named at once, with the
/// device, rather than reading by reading.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Device {
    /// A name several streams may share: "cyberglove", "phone", "leap".
    pub name: String,
    /// One name per value of each reading, in order.
    pub channels: Vec<String>,
    /// The values' units, for people ("deg", "m/s^2", "mm").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub units: Option<String>,
    /// Nominal readings per second.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
}

impl Device {
    /// Checks the ranges serde cannot: names of 1-64 printable bytes, 1-256 channels, each
    /// named once, a positive rate.
    pub fn check(&self) -> Result<(), DeviceError> {
        let printable =
            |what: &'static str, s: &str| match s.is_empty() || s.len() > MAX_ID_LEN || s.chars().any(char::is_control)
            {
                true => Err(DeviceError::BadName(what, s.to_string())),
                false => Ok(()),
            };
        printable("device name", &self.name)?;
        if self.channels.is_empty() || self.channels.len() > MAX_CHANNELS {
            return Err(DeviceError::Channels(self.channels.len()));
        }
        let mut seen = std::collections::HashSet::new();
        for c in &self.channels {
            printable("a channel name", c)?;
            if !seen.insert(c.as_str()) {
                return Err(DeviceError::NamedTwice(c.clone()));
            }
        }
        if let Some(u) = &self.units {
            printable("units", u)?;
        }
        match self.rate_hz {
            Some(r) if !(r.is_finite() && r > 0.0 && r <= MAX_RATE_HZ) => Err(DeviceError::Rate(r)),
            _ => Ok(()),
        }
    }
}

/// A device declaration that cannot be right.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// A name (of the device, a channel, or the units) empty, too long or with control
    /// characters.
    #[error("{0} must be 1-{MAX_ID_LEN} bytes with no control characters, not {1:?}")]
    BadName(&'static str, String),
    /// No channels, or too many.
    #[error("a device has 1-{MAX_CHANNELS} channels, not {0}")]
    Channels(usize),
    /// A channel named twice.
    #[error("channel {0:?} is named twice")]
    NamedTwice(String),
    /// A rate that is not a positive number within the limit.
    #[error("rate_hz must be above 0 and at most {MAX_RATE_HZ}, not {0}")]
    Rate(f64),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device(channels: &[&str]) -> Device {
        Device {
            name: "phone".into(),
            channels: channels.iter().map(|c| c.to_string()).collect(),
            units: Some("m/s^2".into()),
            rate_hz: Some(50.0),
        }
    }

    #[test]
    fn a_plain_declaration_passes_and_bad_ones_say_what_is_wrong() {
        device(&["ax", "ay", "az"]).check().unwrap();
        assert!(device(&[]).check().unwrap_err().to_string().contains("1-256 channels"));
        assert!(device(&["ax", "ax"])
            .check()
            .unwrap_err()
            .to_string()
            .contains("named twice"));
        assert!(device(&["a\nb"]).check().unwrap_err().to_string().contains("control"));
        let many: Vec<String> = (0..=MAX_CHANNELS).map(|i| format!("c{i}")).collect();
        let refs: Vec<&str> = many.iter().map(String::as_str).collect();
        assert!(device(&refs).check().is_err());
        for rate in [0.0, -1.0, f64::INFINITY, MAX_RATE_HZ * 2.0] {
            let d = Device {
                rate_hz: Some(rate),
                ..device(&["x"])
            };
            assert!(d.check().unwrap_err().to_string().contains("rate_hz"), "{rate}");
        }
        let nameless = Device {
            name: String::new(),
            ..device(&["x"])
        };
        assert!(nameless.check().unwrap_err().to_string().contains("device name"));
    }
}
