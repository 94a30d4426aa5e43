//! The vehicle's parameters (MAVLink parameter protocol): the live CAS gains, the pilot
//! command timeout and the MANUAL_CONTROL full-scale acceleration. All are REAL32.

/// One parameter; its index in the list is its position in [`Param::ALL`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// CAS pitch-rate feedback gain (`CAS_KQ`).
    CasKq,
    /// CAS angle-of-attack feedback gain (`CAS_KA`).
    CasKa,
    /// CAS integral gain on the acceleration error (`CAS_KI`).
    CasKi,
    /// CAS proportional gain on the acceleration error (`CAS_KP`).
    CasKp,
    /// CAS feed-forward gain on the command (`CAS_KFF`).
    CasKff,
    /// Pilot command timeout, s (`CMD_TIMEOUT_S`).
    CommandTimeout,
    /// MANUAL_CONTROL full-scale acceleration, m/s² (`MAN_ACC_MAX`).
    ManualAccelMax,
}

impl Param {
    /// Every parameter, in index order.
    pub const ALL: [Param; 7] = [
        Param::CasKq,
        Param::CasKa,
        Param::CasKi,
        Param::CasKp,
        Param::CasKff,
        Param::CommandTimeout,
        Param::ManualAccelMax,
    ];

    /// The MAVLink parameter id (at most 16 characters).
    pub fn name(self) -> &'static str {
        match self {
            Param::CasKq => "CAS_KQ",
            Param::CasKa => "CAS_KA",
            Param::CasKi => "CAS_KI",
            Param::CasKp => "CAS_KP",
            Param::CasKff => "CAS_KFF",
            Param::CommandTimeout => "CMD_TIMEOUT_S",
            Param::ManualAccelMax => "MAN_ACC_MAX",
        }
    }

    /// The MAVLink parameter index.
    pub fn index(self) -> u16 {
        Param::ALL.iter().position(|p| *p == self).unwrap_or(0) as u16
    }

    /// The parameter at MAVLink index `index`, if any.
    pub fn from_index(index: i64) -> Option<Param> {
        usize::try_from(index)
            .ok()
            .and_then(|i| Param::ALL.get(i).copied())
    }

    /// The parameter with MAVLink id `name`, if any.
    pub fn from_name(name: &str) -> Option<Param> {
        Param::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Whether `value` is acceptable: gains finite (any sign: a gain is the user's choice),
    /// the timeout and the full-scale acceleration finite and positive.
    pub fn accepts(self, value: f64) -> bool {
        value.is_finite()
            && match self {
                Param::CommandTimeout => value > 0.0,
                Param::ManualAccelMax => value > 0.0,
                _ => true,
            }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_fit_the_16_char_field() {
        for (i, p) in Param::ALL.into_iter().enumerate() {
            assert!(p.name().len() <= 16);
            assert_eq!(Param::from_name(p.name()), Some(p));
            assert_eq!(usize::from(p.index()), i);
            assert_eq!(Param::from_index(i as i64), Some(p));
        }
        assert_eq!(Param::from_index(-1), None);
        assert_eq!(Param::from_name("NOPE"), None);
        assert!(!Param::CommandTimeout.accepts(0.0));
        assert!(!Param::CasKq.accepts(f64::NAN));
    }
}
