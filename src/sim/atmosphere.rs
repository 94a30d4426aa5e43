//! The International Standard Atmosphere from −500 m to 20 000 m
//! (docs/design.md, "The simulated vehicle"): troposphere with a 6.5 K/km lapse, isothermal layer
//! above 11 km. Outside that range is an error, not a guess.

use super::SimError;
use crate::G0_M_S2;

/// Lowest altitude the atmosphere model covers, m.
pub const ISA_MIN_ALTITUDE_M: f64 = -500.0;
/// Highest altitude the atmosphere model covers, m.
pub const ISA_MAX_ALTITUDE_M: f64 = 20_000.0;
/// Specific gas constant of air, J/(kg K).
pub(super) const R_AIR: f64 = 287.05287;
const GAMMA_AIR: f64 = 1.4;
const T_SEA_LEVEL_K: f64 = 288.15;
const P_SEA_LEVEL_PA: f64 = 101_325.0;
pub(super) const LAPSE_K_PER_M: f64 = 0.0065;
/// The troposphere includes this altitude; the isothermal layer starts above it.
pub(super) const TROPOPAUSE_M: f64 = 11_000.0;
pub(super) const T_TROPOPAUSE_K: f64 = 216.65;
/// The troposphere's pressure exponent g/(R L): p ∝ T^n, so ρ ∝ T^(n−1).
pub(super) const TROPOSPHERE_PRESSURE_EXPONENT: f64 = G0_M_S2 / (R_AIR * LAPSE_K_PER_M);
const P_TROPOPAUSE_PA: f64 = 22_632.06;

/// Air properties at one altitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Atmosphere {
    /// Static temperature, K.
    pub temperature_k: f64,
    /// Static pressure, Pa.
    pub pressure_pa: f64,
    /// Density, kg/m³.
    pub density_kg_m3: f64,
    /// Speed of sound, m/s.
    pub speed_of_sound_m_s: f64,
}

impl Atmosphere {
    /// The ISA at `altitude_m` (m); an error outside the model's range.
    #[inline]
    pub fn at(altitude_m: f64) -> Result<Atmosphere, SimError> {
        if !(ISA_MIN_ALTITUDE_M..=ISA_MAX_ALTITUDE_M).contains(&altitude_m) {
            return Err(SimError::OutsideAtmosphere {
                altitude_m,
                min_m: ISA_MIN_ALTITUDE_M,
                max_m: ISA_MAX_ALTITUDE_M,
            });
        }
        let (temperature_k, pressure_pa) = if altitude_m <= TROPOPAUSE_M {
            let t = T_SEA_LEVEL_K - LAPSE_K_PER_M * altitude_m;
            let exponent = TROPOSPHERE_PRESSURE_EXPONENT;
            (t, P_SEA_LEVEL_PA * (t / T_SEA_LEVEL_K).powf(exponent))
        } else {
            let t = T_TROPOPAUSE_K;
            let p = P_TROPOPAUSE_PA * (-G0_M_S2 * (altitude_m - TROPOPAUSE_M) / (R_AIR * t)).exp();
            (t, p)
        };
        Ok(Atmosphere {
            temperature_k,
            pressure_pa,
            density_kg_m3: pressure_pa / (R_AIR * temperature_k),
            speed_of_sound_m_s: (GAMMA_AIR * R_AIR * temperature_k).sqrt(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn sea_level_matches_the_standard() {
        let atm = Atmosphere::at(0.0).unwrap();
        assert_eq!(atm.temperature_k, 288.15);
        assert_eq!(atm.pressure_pa, 101_325.0);
        assert!(
            rel(atm.density_kg_m3, 1.225) < 1e-4,
            "{}",
            atm.density_kg_m3
        );
        assert!(rel(atm.speed_of_sound_m_s, 340.294) < 1e-5);
    }

    #[test]
    fn tropopause_is_continuous_and_matches_tables() {
        let below = Atmosphere::at(11_000.0).unwrap();
        let above = Atmosphere::at(11_000.0 + 1e-9).unwrap();
        assert!((below.temperature_k - 216.65).abs() < 1e-9);
        assert!(
            (below.pressure_pa - 22_632.06).abs() < 0.1,
            "{}",
            below.pressure_pa
        );
        assert!(rel(above.pressure_pa, below.pressure_pa) < 1e-5);
        assert!(
            rel(below.density_kg_m3, 0.36391) < 1e-4,
            "{}",
            below.density_kg_m3
        );
    }

    #[test]
    fn stratosphere_and_mid_troposphere_match_tables() {
        // US Standard Atmosphere 1976 values.
        let h20 = Atmosphere::at(20_000.0).unwrap();
        assert!(rel(h20.pressure_pa, 5474.89) < 1e-4, "{}", h20.pressure_pa);
        assert!(rel(h20.density_kg_m3, 0.088035) < 1e-4);
        let h8 = Atmosphere::at(8_000.0).unwrap();
        assert!((h8.temperature_k - 236.15).abs() < 1e-9);
        assert!(rel(h8.pressure_pa, 35_599.8) < 1e-4, "{}", h8.pressure_pa);
        assert!(rel(h8.density_kg_m3, 0.525_17) < 1e-4);
    }

    #[test]
    fn outside_the_range_is_an_error() {
        for h in [-500.1, 20_000.1, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                Atmosphere::at(h),
                Err(SimError::OutsideAtmosphere { .. })
            ));
        }
        assert!(Atmosphere::at(-500.0).is_ok());
    }
}
