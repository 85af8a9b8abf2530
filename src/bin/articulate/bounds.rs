//! Value parsers of the numeric options that become durations or schedules: each number is
//! finite and in a documented range before any `Duration` is made from it, and a bad one is a
//! usage error naming the option (exit 2).

use articulate::frame::{MAX_RATE_HZ, MIN_RATE_HZ, rate_in_range};

fn number(text: &str) -> Result<f64, String> {
    text.trim()
        .parse::<f64>()
        .map_err(|_| format!("{text:?} is not a number"))
}

/// A frame rate in Hz, in [`MIN_RATE_HZ`, `MAX_RATE_HZ`] (`--rate`, `--file-rate`).
pub fn rate_hz(text: &str) -> Result<f64, String> {
    let v = number(text)?;
    if rate_in_range(v) {
        Ok(v)
    } else {
        Err(format!(
            "{} Hz is not a frame rate in [{MIN_RATE_HZ}, {MAX_RATE_HZ}]",
            text.trim()
        ))
    }
}

/// The slowest replay speed other than 0 (as fast as possible), a multiple of real time.
pub const MIN_SPEED: f64 = 1e-3;
/// The fastest replay speed, a multiple of real time.
pub const MAX_SPEED: f64 = 1e3;

/// A replay speed: 0 (as fast as the daemon accepts) or in [`MIN_SPEED`, `MAX_SPEED`].
pub fn speed(text: &str) -> Result<f64, String> {
    let v = number(text)?;
    if v == 0.0 || (MIN_SPEED..=MAX_SPEED).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{} is not 0 or a speed in [{MIN_SPEED}, {MAX_SPEED}]",
            text.trim()
        ))
    }
}

/// A number in [0, `max`] (NaN is not), else an error calling it `what`.
fn at_most(text: &str, max: f64, what: &str) -> Result<f64, String> {
    let v = number(text)?;
    if (0.0..=max).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{} is not {what} in [0, {max}]", text.trim()))
    }
}

fn seconds_at_most(text: &str, max: f64) -> Result<f64, String> {
    at_most(text, max, "a number of seconds")
}

/// A fraction in [0, 1] (`eval --min-rc`).
pub fn fraction(text: &str) -> Result<f64, String> {
    at_most(text, 1.0, "a fraction")
}

/// A number of seconds (a wait, a run's length) in [0, 86400] (a day).
pub fn seconds(text: &str) -> Result<f64, String> {
    seconds_at_most(text, 86_400.0)
}

/// Seconds to linger before exit, in [0, 60] (as `daemon.shutdown_linger_s`).
pub fn linger_seconds(text: &str) -> Result<f64, String> {
    seconds_at_most(text, 60.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_take_their_ends_and_refuse_beyond_and_non_finite() {
        assert_eq!(rate_hz("0.001"), Ok(0.001));
        assert_eq!(rate_hz("100000"), Ok(1e5));
        assert_eq!(speed("0"), Ok(0.0));
        assert_eq!(speed("1000"), Ok(1e3));
        assert_eq!(linger_seconds("60"), Ok(60.0));
        assert_eq!(seconds("0"), Ok(0.0));
        for bad in ["1e-300", "1e300", "inf", "NaN", "-1", "0"] {
            assert!(rate_hz(bad).is_err(), "{bad}");
        }
        for bad in ["1e-300", "1e-4", "1001", "inf", "NaN", "-0.5"] {
            assert!(speed(bad).is_err(), "{bad}");
        }
        for bad in ["inf", "NaN", "-1", "60.5", "1e300"] {
            assert!(linger_seconds(bad).is_err(), "{bad}");
        }
        assert!(seconds("86401").is_err());
        assert_eq!(
            speed("1e-300").unwrap_err(),
            "1e-300 is not 0 or a speed in [0.001, 1000]"
        );
        assert_eq!(rate_hz("x").unwrap_err(), "\"x\" is not a number");
    }
}
