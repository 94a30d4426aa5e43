//! sin and cos near an angle where libm evaluated them exactly: the angle-addition formula with
//! short series in the offset (|δ| ≤ `MAX_OFFSET_RAD`, truncation < 3e-18), about 1e-16 from
//! libm, without drift (every value comes from an exact anchor; farther away the anchor moves).

/// Largest |angle − anchor| served from the series.
pub(crate) const MAX_OFFSET_RAD: f64 = 0.01;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TrigAnchor {
    angle_rad: f64,
    sin: f64,
    cos: f64,
}

impl TrigAnchor {
    pub(crate) fn new(angle_rad: f64) -> TrigAnchor {
        TrigAnchor {
            angle_rad,
            sin: angle_rad.sin(),
            cos: angle_rad.cos(),
        }
    }

    /// (cos δ, sin δ) for δ = angle − anchor, moving the anchor to `angle_rad` (δ = 0) when
    /// it is too far (or NaN: the NaN then comes out of libm).
    #[inline]
    fn offset(&mut self, angle_rad: f64) -> (f64, f64) {
        let d = angle_rad - self.angle_rad;
        if d.abs() > MAX_OFFSET_RAD || d.is_nan() {
            *self = TrigAnchor::new(angle_rad);
            return (1.0, 0.0);
        }
        // cos δ = 1 − δ²/2 + δ⁴/24 − δ⁶/720 (next δ⁸/8! < 3e-21),
        // sin δ = δ − δ³/6 + δ⁵/120 (next δ⁷/7! < 3e-18).
        let d2 = d * d;
        let cos_d = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)));
        let sin_d = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)));
        (cos_d, sin_d)
    }

    /// sin(angle_rad); at the anchor itself libm's value to the bit.
    #[inline]
    pub(crate) fn sin(&mut self, angle_rad: f64) -> f64 {
        let (cos_d, sin_d) = self.offset(angle_rad);
        self.sin * cos_d + self.cos * sin_d
    }

    /// cos(angle_rad); at the anchor itself libm's value to the bit.
    #[inline]
    pub(crate) fn cos(&mut self, angle_rad: f64) -> f64 {
        let (cos_d, sin_d) = self.offset(angle_rad);
        self.cos * cos_d - self.sin * sin_d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_and_cos_match_libm_within_the_bound_and_as_the_anchor_walks() {
        let (mut worst, mut walker) = (0.0f64, TrigAnchor::new(-30.0));
        let mut angle = -30.0;
        while angle < 30.0 {
            let fresh = TrigAnchor::new(angle);
            for f in [-1.0, -0.37, -1e-7, 0.0, 0.02, 0.5, 1.0] {
                let a = angle + f * MAX_OFFSET_RAD;
                let (mut s, mut c) = (fresh, fresh);
                worst = worst.max((s.sin(a) - a.sin()).abs());
                worst = worst.max((c.cos(a) - a.cos()).abs());
            }
            worst = worst.max((walker.sin(angle) - angle.sin()).abs());
            worst = worst.max((walker.cos(angle) - angle.cos()).abs());
            angle += 3.3e-3;
        }
        assert!(worst <= 1e-15, "off by {worst:e}");
        // The walk moved the anchor along; at an anchor the value is libm's to the bit.
        assert!(walker.angle_rad > 30.0 - 2.0 * MAX_OFFSET_RAD);
        for a in [-2.0, 0.0, 0.3, 25.0] {
            assert_eq!(TrigAnchor::new(a).sin(a).to_bits(), a.sin().to_bits());
            assert_eq!(TrigAnchor::new(a).cos(a).to_bits(), a.cos().to_bits());
        }
        // Far away or NaN: libm, and the anchor moves there.
        let mut t = TrigAnchor::new(0.0);
        assert_eq!(t.sin(1.0), 1.0f64.sin());
        assert_eq!(t, TrigAnchor::new(1.0));
        assert!(t.cos(f64::NAN).is_nan());
    }
}
