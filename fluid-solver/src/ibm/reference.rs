//! Reference drag coefficients of a sphere in steady uniform flow, and the relative error of a
//! measured value against them.

/// Schiller & Naumann (1933): Cd = 24/Re (1 + 0.15 Re^0.687), Re < 800.
pub fn schiller_naumann(re: f64) -> f64 {
    24.0 / re * (1.0 + 0.15 * re.powf(0.687))
}

/// Clift, Grace & Weber (1978), 20 < Re <= 260: Cd = 24/Re (1 + 0.1935 Re^0.6305).
pub fn clift_grace_weber(re: f64) -> f64 {
    24.0 / re * (1.0 + 0.1935 * re.powf(0.6305))
}

/// The accepted band [lo, hi] of Cd at `re` for the `sphere-drag` validation: Re 20: 2.61-2.72
/// (Schiller-Naumann to Clift, Grace & Weber 1978); Re 50: 1.54-1.574 (the same two
/// correlations: Schiller-Naumann gives 1.538, Johnson & Patel 1999 about 1.54, Clift, Grace &
/// Weber 1.574); Re 100: 1.09 (Johnson & Patel 1999, steady axisymmetric wake). Other Re:
/// Schiller-Naumann.
pub fn sphere_cd_band(re: f64) -> (f64, f64) {
    if (re - 20.0).abs() < 1e-9 {
        (2.61, 2.72)
    } else if (re - 50.0).abs() < 1e-9 {
        (1.54, 1.574)
    } else if (re - 100.0).abs() < 1e-9 {
        (1.09, 1.09)
    } else {
        let c = schiller_naumann(re);
        (c, c)
    }
}

/// Relative distance of `cd` from the band `(lo, hi)`: 0 inside, else to the nearer end.
pub fn band_error(cd: f64, (lo, hi): (f64, f64)) -> f64 {
    if cd < lo {
        (lo - cd) / lo
    } else if cd > hi {
        (cd - hi) / hi
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schiller_naumann_matches_the_band_at_re_20() {
        assert!((schiller_naumann(20.0) - 2.61).abs() < 0.005);
        assert_eq!(band_error(2.65, sphere_cd_band(20.0)), 0.0);
        assert!((band_error(1.1 * 1.09, sphere_cd_band(100.0)) - 0.1).abs() < 1e-12);
        // The Re 50 band's upper end is the Clift, Grace & Weber correlation.
        assert!((clift_grace_weber(50.0) - sphere_cd_band(50.0).1).abs() < 5e-4);
        assert!((schiller_naumann(50.0) - 1.538).abs() < 5e-4);
    }
}
