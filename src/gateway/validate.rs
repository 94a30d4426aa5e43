//! Range checks of the gateway's numeric options (CLI and `[gateway]`), so a NaN, a negative or
//! an absurd value is an error naming the option instead of a panic deep in the timer code.

use super::{GatewayConfig, GatewayError};

/// Longest time any option may name (≈ 31 years): every deadline stays a valid `Duration`.
const MAX_TIME_S: f64 = 1e9;

/// Checks every time, rate and interval of `config`.
pub fn check_numbers(config: &GatewayConfig) -> Result<(), GatewayError> {
    let fail = |option: &str, value: f64, want: &str| GatewayError::Config {
        file: "options".to_string(),
        why: format!("{option} = {value:?}: {want}"),
    };
    let time = |option: &str, value: f64, zero_ok: bool| {
        let ok =
            value.is_finite() && value <= MAX_TIME_S && (value > 0.0 || zero_ok && value == 0.0);
        if ok {
            Ok(())
        } else {
            let lower = if zero_ok { "0" } else { "more than 0" };
            Err(fail(
                option,
                value,
                &format!("want {lower} … {MAX_TIME_S:e} s"),
            ))
        }
    };
    // A rate is 0 (off) or at least one event per MAX_TIME_S.
    let rate = |option: &str, value: f64, zero_ok: bool| {
        let ok = value.is_finite()
            && (value >= 1.0 / MAX_TIME_S || zero_ok && value == 0.0)
            && value <= 1e9;
        if ok {
            Ok(())
        } else {
            Err(fail(
                option,
                value,
                "want a finite positive rate (0 turns it off)",
            ))
        }
    };
    if let Some(d) = config.duration_s {
        time("duration_s", d, true)?;
    }
    time("client_timeout_s", config.client_timeout_s, false)?;
    time("stats_log_interval_s", config.stats_log_interval_s, true)?;
    rate("prediction_rate_hz", config.prediction_rate_hz, true)?;
    rate("link_status_rate_hz", config.link_status_rate_hz, true)?;
    if let Some(r) = config.client_rate_fps {
        rate("client_rate_fps", r, false)?;
    }
    if let Some(h) = config.stale_horizon_s {
        time("stale_horizon_s", h, false)?;
    }
    if let Some(e) = config.unix_clock_error_s {
        time("unix_clock_error_s", e, true)?;
    }
    // A factor on the log's pace: the same bounds as a rate.
    rate("speed", config.speed, false)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    type Spoil = fn(&mut GatewayConfig);

    #[test]
    fn defaults_pass_and_each_bad_number_is_named() {
        assert!(check_numbers(&GatewayConfig::default()).is_ok());
        let cases: [(&str, Spoil); 9] = [
            ("speed", |c| c.speed = 0.0),
            ("duration_s", |c| c.duration_s = Some(f64::NAN)),
            ("duration_s", |c| c.duration_s = Some(1e300)),
            ("duration_s", |c| c.duration_s = Some(-1.0)),
            ("client_timeout_s", |c| c.client_timeout_s = 0.0),
            ("prediction_rate_hz", |c| c.prediction_rate_hz = 1e-300),
            ("client_rate_fps", |c| {
                c.client_rate_fps = Some(f64::INFINITY)
            }),
            ("stale_horizon_s", |c| c.stale_horizon_s = Some(-0.5)),
            ("unix_clock_error_s", |c| {
                c.unix_clock_error_s = Some(f64::NAN)
            }),
        ];
        for (option, spoil) in cases {
            let mut c = GatewayConfig::default();
            spoil(&mut c);
            let err = check_numbers(&c).unwrap_err().to_string();
            assert!(err.contains(option), "{option}: {err}");
        }
    }
}
