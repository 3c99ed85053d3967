//! Published results the validations compare against: the drag coefficient of a sphere in
//! steady uniform flow, the relative error of a measured value against a band of them, the
//! terminal velocity a drag law predicts for a settling sphere, and the wall effect on it; and
//! the extrapolation the validations use for the settled value of a run.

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

/// The terminal velocity of a sphere of diameter `d` and volume `v` (the volume may differ from
/// pi d^3 / 6 for a lattice body; the drag uses `d`) whose weight less its buoyancy is
/// `net_weight`, in unbounded fluid of density 1 and kinematic viscosity `nu`, by the drag law
/// `cd`: the root of net_weight = (1/2) U^2 (pi d^2 / 4) Cd(U d / nu), found by bisection.
pub fn terminal_velocity(net_weight: f64, d: f64, nu: f64, cd: impl Fn(f64) -> f64) -> f64 {
    let excess =
        |u: f64| 0.5 * u * u * std::f64::consts::PI * d * d / 4.0 * cd(u * d / nu) - net_weight;
    let (mut lo, mut hi) = (0.0, 1.0);
    while excess(hi) < 0.0 {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if excess(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Di Felice (1996, Int. J. Multiphase Flow 22, 527-533): the terminal velocity of a sphere
/// settling on the axis of a tube, over its value in unbounded fluid,
/// U / U_inf = ((1 - lambda) / (1 - 0.33 lambda))^alpha, alpha = (3.3 + 0.085 Re) / (1 + 0.1 Re),
/// with lambda = d / D_tube and Re the terminal Reynolds number (fitted over 0.1 < Re < 10^3,
/// lambda < 0.9).
pub fn di_felice_wall_factor(lambda: f64, re: f64) -> f64 {
    let alpha = (3.3 + 0.085 * re) / (1.0 + 0.1 * re);
    ((1.0 - lambda) / (1.0 - 0.33 * lambda)).powf(alpha)
}

/// The limit of a sequence approaching it geometrically, from three equally spaced samples
/// (Aitken's delta-squared); the last sample when the differences do not shrink.
pub fn aitken(a: f64, b: f64, c: f64) -> f64 {
    let (d1, d2) = (b - a, c - b);
    if d1.abs() <= d2.abs() || d1 * d2 <= 0.0 {
        return c;
    }
    c - d2 * d2 / (d2 - d1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aitken_finds_the_limit_of_a_geometric_approach() {
        let f = |t: f64| 1.0 - 0.3 * (-t / 4.0).exp();
        let u = aitken(f(8.0), f(12.0), f(16.0));
        assert!((u - 1.0).abs() < 1e-12, "{u}");
        // Not converging geometrically: the last value.
        assert_eq!(aitken(1.0, 2.0, 4.0), 4.0);
    }

    #[test]
    fn schiller_naumann_matches_the_band_at_re_20() {
        assert!((schiller_naumann(20.0) - 2.61).abs() < 0.005);
        assert_eq!(band_error(2.65, sphere_cd_band(20.0)), 0.0);
        assert!((band_error(1.1 * 1.09, sphere_cd_band(100.0)) - 0.1).abs() < 1e-12);
        // The Re 50 band's upper end is the Clift, Grace & Weber correlation.
        assert!((clift_grace_weber(50.0) - sphere_cd_band(50.0).1).abs() < 5e-4);
        assert!((schiller_naumann(50.0) - 1.538).abs() < 5e-4);
    }

    /// The terminal velocity balances the weight by the drag law it was found with; in Stokes
    /// flow it is the Stokes velocity; no wall, no effect, and a wall slows the sphere.
    #[test]
    fn terminal_velocity_balances_the_drag_law() {
        let (d, nu, w) = (1.0, 0.05, 0.9);
        let u = terminal_velocity(w, d, nu, schiller_naumann);
        let drag = 0.5 * u * u * std::f64::consts::PI / 4.0 * schiller_naumann(u * d / nu);
        assert!((drag - w).abs() < 1e-12, "{drag} vs {w}");
        // Stokes: W = 3 pi mu d U.
        let u = terminal_velocity(1e-4, d, 1.0, |re| 24.0 / re);
        let stokes = 1e-4 / (3.0 * std::f64::consts::PI);
        assert!((u - stokes).abs() < 1e-12 * stokes);
        assert!((di_felice_wall_factor(0.0, 20.0) - 1.0).abs() < 1e-15);
        let k = di_felice_wall_factor(0.125, 20.0);
        assert!(k < 1.0 && k > 0.8, "{k}");
    }
}
