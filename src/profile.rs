//! Profiles of time: the scalar factor `s(t)` that makes a load, a term's magnitude, a
//! prescribed motion or a rest shape vary in time.
//!
//! Scene syntax (one table, tagged by `kind`; unknown keys are errors):
//!
//! ```toml
//! profile = { kind = "constant", value = 1.0 }              # s = value (default 1)
//! profile = { kind = "ramp", start = 0.0, end = 0.5 }       # 0 before start, linear, 1 after end
//! profile = { kind = "ramp", start = 0.1, end = 0.2, from = 1.0, to = 3.0 }
//! profile = { kind = "table", times = [0, 1, 2], values = [0, 1, 0] }  # piecewise linear
//! profile = { kind = "sin", amplitude = 0.01, frequency = 5.0, phase = 0.0, offset = 0.0 }
//! ```
//!
//! `sin`: `s = offset + amplitude sin(2 pi frequency t + phase)` (frequency in Hz, phase in
//! rad). `table`: linear between the points (times strictly increasing), held at the first
//! and last values outside. Every profile is continuous in `t`; [`Profile::rate`] is its
//! derivative (1/s; one-sided at a kink, the right-hand one).

use serde::{Deserialize, Serialize};

fn one() -> f64 {
    1.0
}

/// A scalar function of time (s), dimensionless unless its user says otherwise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Profile {
    /// `s(t) = value` (default 1).
    Constant {
        /// The value (default 1).
        #[serde(default = "one")]
        value: f64,
    },
    /// `from` until `start` (s), linear to `to` at `end` (s), `to` afterwards.
    Ramp {
        /// Start time (s), default 0.
        #[serde(default)]
        start: f64,
        /// End time (s), > start (required).
        end: f64,
        /// Value before `start` (default 0).
        #[serde(default)]
        from: f64,
        /// Value after `end` (default 1).
        #[serde(default = "one")]
        to: f64,
    },
    /// Piecewise linear through `(times[i], values[i])`, constant outside.
    Table {
        /// Times (s), strictly increasing, at least one.
        times: Vec<f64>,
        /// Values, one per time.
        values: Vec<f64>,
    },
    /// `offset + amplitude sin(2 pi frequency t + phase)`.
    Sin {
        /// Amplitude (required).
        amplitude: f64,
        /// Frequency (Hz, required, >= 0).
        frequency: f64,
        /// Phase (rad, default 0).
        #[serde(default)]
        phase: f64,
        /// Offset (default 0).
        #[serde(default)]
        offset: f64,
    },
}

impl Default for Profile {
    fn default() -> Self {
        Profile::Constant { value: 1.0 }
    }
}

impl Profile {
    /// The constant profile `s = 1`.
    pub const ONE: Profile = Profile::Constant { value: 1.0 };

    /// Check the parameters; the message names the offending key (relative to the
    /// profile's table: `end`, `times`, ...) and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |k: &str, v: f64| {
            if v.is_finite() { Ok(()) } else { Err(format!("{k} = {v} is invalid: expected a finite number")) }
        };
        match self {
            Profile::Constant { value } => finite("value", *value),
            Profile::Ramp { start, end, from, to } => {
                finite("start", *start)?;
                finite("end", *end)?;
                finite("from", *from)?;
                finite("to", *to)?;
                if end <= start {
                    return Err(format!("end = {end} is invalid: expected a time (s) after start = {start}"));
                }
                Ok(())
            }
            Profile::Table { times, values } => {
                if times.is_empty() || times.len() != values.len() {
                    return Err(format!(
                        "times has {} entries and values {}: expected as many values as times, at least one",
                        times.len(),
                        values.len()
                    ));
                }
                for (i, (&t, &v)) in times.iter().zip(values).enumerate() {
                    finite(&format!("times[{i}]"), t)?;
                    finite(&format!("values[{i}]"), v)?;
                    if i > 0 && t <= times[i - 1] {
                        return Err(format!(
                            "times[{i}] = {t} is invalid: expected times strictly increasing (times[{}] = {})",
                            i - 1,
                            times[i - 1]
                        ));
                    }
                }
                Ok(())
            }
            Profile::Sin { amplitude, frequency, phase, offset } => {
                finite("amplitude", *amplitude)?;
                finite("phase", *phase)?;
                finite("offset", *offset)?;
                if !(frequency.is_finite() && *frequency >= 0.0) {
                    return Err(format!("frequency = {frequency} is invalid: expected a finite value >= 0 (Hz)"));
                }
                Ok(())
            }
        }
    }

    /// `s(t)`.
    pub fn value(&self, t: f64) -> f64 {
        match self {
            Profile::Constant { value } => *value,
            Profile::Ramp { start, end, from, to } => {
                let u = ((t - start) / (end - start)).clamp(0.0, 1.0);
                from + (to - from) * u
            }
            Profile::Table { times, values } => {
                let i = times.partition_point(|&ti| ti <= t);
                if i == 0 {
                    values[0]
                } else if i == times.len() {
                    values[i - 1]
                } else {
                    let u = (t - times[i - 1]) / (times[i] - times[i - 1]);
                    values[i - 1] + (values[i] - values[i - 1]) * u
                }
            }
            Profile::Sin { amplitude, frequency, phase, offset } => {
                offset + amplitude * (2.0 * std::f64::consts::PI * frequency * t + phase).sin()
            }
        }
    }

    /// `ds/dt` (1/s) at `t` (right-hand derivative at a kink).
    pub fn rate(&self, t: f64) -> f64 {
        match self {
            Profile::Constant { .. } => 0.0,
            Profile::Ramp { start, end, from, to } => {
                if t >= *start && t < *end {
                    (to - from) / (end - start)
                } else {
                    0.0
                }
            }
            Profile::Table { times, values } => {
                let i = times.partition_point(|&ti| ti <= t);
                if i == 0 || i == times.len() { 0.0 } else { (values[i] - values[i - 1]) / (times[i] - times[i - 1]) }
            }
            Profile::Sin { amplitude, frequency, phase, .. } => {
                let w = 2.0 * std::f64::consts::PI * frequency;
                amplitude * w * (w * t + phase).cos()
            }
        }
    }

    /// True if `s` does not depend on time.
    pub fn is_constant(&self) -> bool {
        matches!(self, Profile::Constant { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Profile, String> {
        #[derive(Deserialize)]
        struct W {
            profile: Profile,
        }
        toml::from_str::<W>(s).map(|w| w.profile).map_err(|e| e.message().to_string())
    }

    #[test]
    fn values_and_rates_of_each_kind() {
        let p = parse("profile = { kind = \"ramp\", start = 1.0, end = 3.0, from = 2.0, to = 4.0 }").unwrap();
        assert_eq!([p.value(0.0), p.value(2.0), p.value(5.0)], [2.0, 3.0, 4.0]);
        assert_eq!([p.rate(0.5), p.rate(2.0), p.rate(3.0)], [0.0, 1.0, 0.0]);
        let p = parse("profile = { kind = \"table\", times = [0.0, 1.0, 3.0], values = [0.0, 2.0, 1.0] }").unwrap();
        assert_eq!([p.value(-1.0), p.value(0.5), p.value(2.0), p.value(9.0)], [0.0, 1.0, 1.5, 1.0]);
        assert_eq!([p.rate(0.5), p.rate(2.0), p.rate(9.0)], [2.0, -0.5, 0.0]);
        let p = parse("profile = { kind = \"sin\", amplitude = 2.0, frequency = 0.25, offset = 1.0 }").unwrap();
        // t = 1 s: a quarter period: sin(pi/2) = 1.
        assert!((p.value(1.0) - 3.0).abs() < 1e-15 && p.rate(1.0).abs() < 1e-15);
        assert!((p.rate(0.0) - 2.0 * 2.0 * std::f64::consts::PI * 0.25).abs() < 1e-15);
        assert_eq!(parse("profile = { kind = \"constant\" }").unwrap().value(7.0), 1.0);
        assert!(Profile::default().is_constant());
    }

    #[test]
    fn bad_profiles_name_the_key() {
        let e = parse("profile = { kind = \"ramp\", end = 1.0, stop = 2.0 }").unwrap_err();
        assert!(e.contains("unknown field `stop`"), "{e}");
        let p = parse("profile = { kind = \"ramp\", start = 2.0, end = 1.0 }").unwrap();
        assert_eq!(p.validate().unwrap_err(), "end = 1 is invalid: expected a time (s) after start = 2");
        let p = parse("profile = { kind = \"table\", times = [0.0, 0.0], values = [1.0, 2.0] }").unwrap();
        assert!(p.validate().unwrap_err().starts_with("times[1] = 0 is invalid"));
        let p = parse("profile = { kind = \"table\", times = [0.0], values = [] }").unwrap();
        assert!(p.validate().unwrap_err().contains("times has 1 entries and values 0"));
        let p = parse("profile = { kind = \"sin\", amplitude = 1.0, frequency = -1.0 }").unwrap();
        assert!(p.validate().unwrap_err().starts_with("frequency = -1 is invalid"));
    }
}
