//! Normal-probe tractions on the Lagrangian markers (SPEC §3, after Wang et al.).
//!
//! At marker h with outward normal n = -n_in, root R on the effective wall and tip T = R + l n:
//!
//! ```text
//! dp/dn|_T = grad p|_T . n                 grad p by central differences, interpolated with delta_D
//! dp/dn|_R = -rho_f (dV_h/dt) . n [+ mu (lap u)|_T . n]   (wall acceleration [+ viscous part])
//! p_R      = p_T - (l/2) (dp/dn|_R + dp/dn|_T)
//! t_h      = -p_R n + mu (du/dn|_R + (grad u)^T|_T . n)
//! ```
//!
//! du/dn|_R from the tip gradient (SPEC), (u_T - V_h)/l, or a quadratic profile: [`WallGradient`];
//! the bracketed viscous term: [`WallPressure`]. Defaults: quadratic, viscous (docs/ibm.md).
//!
//! The root sits on the wall the forcing makes ([`Probe::root_shift`]), and the pressure is the
//! whole pressure, the mean pressure gradient and the hydrostatic part included.
//!
//! ```text
//! p_c      = p_R + (grad p|_T)_tangential . d + dp/dn|_R (d . n),   d = pressure point - R
//! force    = -p_c a_h + (t_h + p_R n) A_h   (a_h the vector area; = t_h A_h when a_h = A_h n
//!                                          and d = 0; the solid divides by its particle volume)
//! ```
//!
//! Each derivative is evaluated at its natural staggered point (dp/dx on x faces, du/dx at
//! centres, du/dy on z-edges, ...) and interpolated to T with the Roma kernel, so a linear
//! velocity and a quadratic pressure are sampled exactly.

use crate::field::{Field, Velocity};
use crate::grid::Grid;
use crate::ibm::kernel::{POINTS, Stencil};
use coupler_proto::messages::{MARKER_FORCED, Marker, Traction};
use rayon::prelude::*;

/// How the wall-normal velocity derivative at the root is obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WallGradient {
    /// SPEC §3: du/dn|_R = grad u|_T . n (a linear profile between root and tip).
    Tip,
    /// A linear profile through the wall velocity V_h and the tip velocity u_T:
    /// du/dn|_R = (u_T - V_h) / l (first order in l).
    OneSided,
    /// A quadratic profile through the wall velocity V_h, the tip velocity u_T and the tip
    /// derivative: du/dn|_R = 2 (u_T - V_h) / l - grad u|_T . n (second order in l). The
    /// default (docs/ibm.md: the tip rule gives 0.47-0.67 of the forcing drag on a sphere).
    #[default]
    Quadratic,
}

/// The wall-normal pressure gradient at the root used to extrapolate the tip pressure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WallPressure {
    /// SPEC §3: dp/dn|_R = -rho_f (dV_h/dt) . n (the inviscid wall momentum balance).
    Spec,
    /// The no-slip wall momentum balance with its viscous part:
    /// dp/dn|_R = -rho_f (dV_h/dt) . n + mu (lap u)|_T . n, the Laplacian taken at the tip.
    /// The default.
    #[default]
    Viscous,
    /// As `Viscous`, with the Laplacian extrapolated linearly to the root from the tip and a
    /// second point l further out: mu (2 lap u|_T - lap u|_T2) . n.
    Extrapolated,
}

/// A probe rule: how the wall shear and the wall pressure are obtained from the tip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ProbeRule {
    /// Wall-normal velocity derivative at the root.
    pub gradient: WallGradient,
    /// Wall-normal pressure gradient at the root.
    pub pressure: WallPressure,
}

impl From<WallGradient> for ProbeRule {
    fn from(gradient: WallGradient) -> Self {
        ProbeRule {
            gradient,
            pressure: WallPressure::Spec,
        }
    }
}

/// Interpolates the difference `(f[q + plus] - f[q - minus]) inv_d` over a stencil.
#[inline]
fn interpolate_difference(st: &Stencil, f: &[f64], plus: usize, minus: usize, inv_d: f64) -> f64 {
    let mut s = 0.0;
    for q in 0..POINTS {
        if st.weight(q) != 0.0 {
            let i = st.index(q);
            s += st.weight(q) * (f[i + plus] - f[i - minus]);
        }
    }
    s * inv_d
}

/// grad p at `x`: `g[b] = dp/dx_b`, from the differences on the `b` faces.
pub fn pressure_gradient(grid: &Grid, p: &Field, x: [f64; 3]) -> [f64; 3] {
    let stride = grid.strides();
    std::array::from_fn(|b| {
        let mut off = [0.5; 3];
        off[b] = 1.0;
        let mut reach = [[0, 0]; 3];
        reach[b] = [0, 1];
        let st = Stencil::at_offset(grid, x, off, [false; 3], reach);
        interpolate_difference(&st, &p.data, stride[b], 0, grid.inv_d[b])
    })
}

/// grad u at `x`: `g[a][b] = du_a/dx_b`, each from its natural staggered point.
pub fn velocity_gradient(grid: &Grid, vel: &Velocity, x: [f64; 3]) -> [[f64; 3]; 3] {
    let stride = grid.strides();
    std::array::from_fn(|a| {
        std::array::from_fn(|b| {
            let mut off = [0.5; 3];
            let mut reach = [[0, 0]; 3];
            if a == b {
                // du_a/dx_a at centres: (u_a[i] - u_a[i-1]) / d.
                reach[a] = [1, 0];
                let st = Stencil::at_offset(grid, x, off, [false; 3], reach);
                interpolate_difference(&st, &vel.0[a].data, 0, stride[a], grid.inv_d[a])
            } else {
                // du_a/dx_b on edges: offset 1 along a and b, (u_a[j+1] - u_a[j]) / d_b.
                off[a] = 1.0;
                off[b] = 1.0;
                reach[b] = [0, 1];
                let st = Stencil::at_offset(grid, x, off, [false; 3], reach);
                interpolate_difference(&st, &vel.0[a].data, stride[b], 0, grid.inv_d[b])
            }
        })
    })
}

/// lap u at `x`: each component's 7-point Laplacian at its own faces, interpolated to `x`.
pub fn velocity_laplacian(grid: &Grid, vel: &Velocity, x: [f64; 3]) -> [f64; 3] {
    let stride = grid.strides();
    std::array::from_fn(|a| {
        let f = &vel.0[a];
        let st = Stencil::at_offset(grid, x, f.loc.offset(), [false; 3], [[1, 1]; 3]);
        let d = &f.data;
        let mut s = 0.0;
        for q in 0..POINTS {
            if st.weight(q) != 0.0 {
                let i = st.index(q);
                let mut l = 0.0;
                for b in 0..3 {
                    let h = grid.inv_d[b] * grid.inv_d[b];
                    l += (d[i + stride[b]] - 2.0 * d[i] + d[i - stride[b]]) * h;
                }
                s += st.weight(q) * l;
            }
        }
        s
    })
}

/// What every probe shares: its length, the fluid's viscosity, the rule, where the root sits
/// and the parts of the pressure that the periodic field does not hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probe {
    /// l, the distance from the root to the tip (absolute).
    pub length: f64,
    /// Dynamic viscosity mu.
    pub mu: f64,
    /// How the wall shear and the wall pressure gradient are taken.
    pub rule: ProbeRule,
    /// Where the root sits relative to the marker's material surface, along the outward normal
    /// (absolute): the effective wall of the forcing minus the surface. The root is
    /// R = X_h + (surface_offset + root_shift) n.
    pub root_shift: f64,
    /// The mean pressure gradient G of the drive (the linear part of the pressure, -f_drive),
    /// not held by the periodic pressure field.
    pub mean_pressure_gradient: [f64; 3],
    /// Gravity g: the hydrostatic pressure rho_f g . x is not held by the pressure field either
    /// (rho_f = 1).
    pub gravity: [f64; 3],
}

impl Probe {
    /// A probe of length `length` with its root on the marker's surface and no linear pressure.
    pub fn new(length: f64, mu: f64, rule: impl Into<ProbeRule>) -> Probe {
        Probe {
            length,
            mu,
            rule: rule.into(),
            root_shift: 0.0,
            mean_pressure_gradient: [0.0; 3],
            gravity: [0.0; 3],
        }
    }

    /// The gradient of the linear part of the pressure, G + rho_f g.
    pub fn linear_pressure_gradient(&self) -> [f64; 3] {
        std::array::from_fn(|a| self.mean_pressure_gradient[a] + self.gravity[a])
    }
}

/// The probe traction of one marker.
///
/// The pressure is the whole pressure: the periodic field plus (G + rho_f g) . x, and the wall
/// balance includes gravity, dp/dn|_R = -rho_f a.n + rho_f g.n [+ mu lap u.n]. So a body at rest
/// in fluid at rest feels exactly its buoyancy, and a body in a pressure-driven flow feels the
/// G V part of its load.
pub fn probe_one(grid: &Grid, vel: &Velocity, p: &Field, m: &Marker, probe: &Probe) -> Traction {
    let (length, mu, rule) = (probe.length, probe.mu, probe.rule);
    let n = m.normal.map(|c| -c);
    let shift = m.surface_offset + probe.root_shift;
    let root: [f64; 3] = std::array::from_fn(|a| m.position[a] + shift * n[a]);
    let tip: [f64; 3] = std::array::from_fn(|a| root[a] + length * n[a]);
    let lin = probe.linear_pressure_gradient();
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let p_t = Stencil::new(grid, p.loc, tip).interpolate(&p.data) + dot(lin, tip);
    // The whole pressure gradient at the tip: the periodic field's plus the linear part.
    let gp = pressure_gradient(grid, p, tip);
    let grad_t: [f64; 3] = std::array::from_fn(|a| gp[a] + lin[a]);
    let dpdn_t = dot(grad_t, n);
    let mut dpdn_r = -dot(m.acceleration, n) + dot(probe.gravity, n);
    if rule.pressure != WallPressure::Spec {
        let lap_t = dot(velocity_laplacian(grid, vel, tip), n);
        let lap_r = if rule.pressure == WallPressure::Extrapolated {
            let tip2: [f64; 3] = std::array::from_fn(|a| tip[a] + length * n[a]);
            2.0 * lap_t - dot(velocity_laplacian(grid, vel, tip2), n)
        } else {
            lap_t
        };
        dpdn_r += mu * lap_r;
    }
    let p_r = p_t - 0.5 * length * (dpdn_r + dpdn_t);
    let g = velocity_gradient(grid, vel, tip);
    // (grad u) . n and (grad u)^T . n at the tip.
    let mut dudn: [f64; 3] = std::array::from_fn(|a| (0..3).map(|b| g[a][b] * n[b]).sum());
    let transposed: [f64; 3] = std::array::from_fn(|a| (0..3).map(|b| g[b][a] * n[b]).sum());
    if rule.gradient != WallGradient::Tip {
        for a in 0..3 {
            let u_t = Stencil::new(grid, vel.0[a].loc, tip).interpolate(&vel.0[a].data);
            dudn[a] = match rule.gradient {
                WallGradient::OneSided => (u_t - m.velocity[a]) / length,
                _ => 2.0 * (u_t - m.velocity[a]) / length - dudn[a],
            };
        }
    }
    let traction: [f64; 3] = std::array::from_fn(|a| -p_r * n[a] + mu * (dudn[a] + transposed[a]));
    let forced = m.flags & MARKER_FORCED != 0;
    // The pressure acts on the vector area at the pressure point, carried there from the root
    // with the wall balance along n and the tip's gradient across n (exact for a linear
    // pressure); the viscous traction t + p_R n acts on the area.
    let d: [f64; 3] = std::array::from_fn(|a| m.pressure_point[a] - root[a]);
    let across: [f64; 3] = std::array::from_fn(|a| grad_t[a] - dpdn_t * n[a]);
    let p_c = p_r + dot(across, d) + dpdn_r * dot(d, n);
    let force: [f64; 3] = if forced {
        std::array::from_fn(|a| -p_c * m.area_vector[a] + (traction[a] + p_r * n[a]) * m.area)
    } else {
        [0.0; 3]
    };
    Traction {
        force,
        traction,
        pressure: p_r,
        id: m.id,
    }
}

/// Probe tractions of all markers into `out` (same order), in parallel over markers when
/// `parallel` (each marker is independent, so the result does not depend on the thread count).
pub fn probe_tractions(
    grid: &Grid,
    vel: &Velocity,
    p: &Field,
    markers: &[Marker],
    probe: &Probe,
    parallel: bool,
    out: &mut [Traction],
) {
    assert_eq!(markers.len(), out.len());
    if parallel {
        out.par_iter_mut()
            .zip(markers.par_iter())
            .with_min_len(64)
            .for_each(|(t, m)| *t = probe_one(grid, vel, p, m, probe));
    } else {
        for (t, m) in out.iter_mut().zip(markers) {
            *t = probe_one(grid, vel, p, m, probe);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Location;

    /// Fills a field (ghosts included) from a function of position.
    fn fill(grid: &Grid, f: &mut Field, fun: impl Fn([f64; 3]) -> f64) {
        for k in -1..=grid.n[2] as isize {
            for j in -1..=grid.n[1] as isize {
                for i in -1..=grid.n[0] as isize {
                    let x = grid.position(f.loc, i, j, k);
                    f.data[grid.idx(i, j, k)] = fun(x);
                }
            }
        }
    }

    #[test]
    fn probe_recovers_a_linear_shear_and_pressure() {
        let g = Grid::new([16, 16, 16], [1.0; 3], [false; 3]);
        let mut vel = Velocity::zeros(&g);
        let (s, q) = (0.7, -0.3);
        fill(&g, &mut vel.0[0], |x| s * x[2]);
        fill(&g, &mut vel.0[1], |x| q * x[0]);
        let mut p = Field::zeros(&g, Location::Center);
        // p = 2 - 3 z: dp/dz = -3 everywhere, matched by the wall acceleration.
        fill(&g, &mut p, |x| 2.0 - 3.0 * x[2]);
        let z_r = 0.4;
        let m = Marker {
            position: [0.5, 0.5, z_r],
            normal: [0.0, 0.0, -1.0],
            // dp/dn|_R = -a.n = dp/dz with n = +z  =>  a_z = 3.
            acceleration: [0.0, 0.0, 3.0],
            area: 2.0,
            area_vector: [0.0, 0.0, 2.0],
            pressure_point: [0.5, 0.5, 0.4],
            volume: 0.5,
            flags: MARKER_FORCED,
            ..Marker::default()
        };
        let mu = 0.01;
        let l = 2.0 * g.d[0];
        let probe =
            |vel: &Velocity, rule: ProbeRule| probe_one(&g, vel, &p, &m, &Probe::new(l, mu, rule));
        let t = probe(&vel, WallGradient::Tip.into());
        // A linear profile through the wall velocity (0 at the root): both modes agree.
        let mut vel2 = Velocity::zeros(&g);
        fill(&g, &mut vel2.0[0], |x| s * (x[2] - z_r));
        let t0 = probe(&vel2, WallGradient::Tip.into());
        let t1 = probe(&vel2, WallGradient::Quadratic.into());
        assert!((t0.traction[0] - t1.traction[0]).abs() < 1e-12);
        // A quadratic profile u = s r + c r^2 from the wall: only the quadratic mode is exact.
        let c = 1.3;
        fill(&g, &mut vel2.0[0], |x| {
            s * (x[2] - z_r) + c * (x[2] - z_r).powi(2)
        });
        let t1 = probe(&vel2, WallGradient::Quadratic.into());
        // The kernel interpolates a quadratic with an O(dx^2) second-moment error.
        assert!(
            (t1.traction[0] - mu * s).abs() < mu * c * g.d[0],
            "{:?}",
            t1.traction
        );
        let t0 = probe(&vel2, WallGradient::Tip.into());
        assert!((t0.traction[0] - mu * (s + 4.0 * c * g.d[0])).abs() < 1e-12);
        let p_exact = 2.0 - 3.0 * z_r;
        let tol = 1e-12;
        assert!(
            (t.pressure - p_exact).abs() < tol,
            "{} vs {p_exact}",
            t.pressure
        );
        // t = -p n + mu (grad u + grad u^T) n with n = e_z: t_x = mu s, t_y = 0, t_z = -p.
        assert!((t.traction[0] - mu * s).abs() < tol, "{:?}", t.traction);
        assert!(t.traction[1].abs() < tol);
        assert!((t.traction[2] + p_exact).abs() < tol);
        assert!((t.force[0] - mu * s * 2.0).abs() < tol);
        // One-sided: (u_T - V_h) / l = s + c l for the quadratic profile.
        let t2 = probe(&vel2, WallGradient::OneSided.into());
        assert!((t2.traction[0] - mu * (s + c * l)).abs() < mu * c * g.d[0]);
        // Viscous wall pressure gradient: u_z = c x^2 has lap u . n = 2 c, so
        // p_R = p_exact - (l / 2) 2 mu c.
        fill(&g, &mut vel2.0[2], |x| c * x[0] * x[0]);
        let rule = ProbeRule {
            gradient: WallGradient::Tip,
            pressure: WallPressure::Viscous,
        };
        let lap = velocity_laplacian(&g, &vel2, [0.5, 0.5, z_r + l]);
        assert!((lap[2] - 2.0 * c).abs() < 1e-9, "{lap:?}");
        let t3 = probe(&vel2, rule);
        let want = p_exact - l * mu * c;
        assert!(
            (t3.pressure - want).abs() < 1e-9,
            "{} vs {want}",
            t3.pressure
        );
    }

    /// Fluid under gravity and a mean pressure gradient G, the periodic field zero: a wall that
    /// accelerates with the drive (a = -G) sees the whole pressure (G + g) . R at the probe's
    /// root, which sits at the marker's surface plus the root shift, for either pressure rule.
    #[test]
    fn probe_adds_the_linear_pressure_at_the_root() {
        let g = Grid::new([16, 16, 16], [1.0; 3], [true; 3]);
        let vel = Velocity::zeros(&g);
        let p = Field::zeros(&g, Location::Center);
        let n_in = [0.6, 0.0, -0.8];
        let grad = [0.5, -0.25, 0.0];
        let m = Marker {
            position: [0.5, 0.4, 0.3],
            normal: n_in,
            acceleration: grad.map(|x| -x),
            area: 0.01,
            area_vector: n_in.map(|c| -0.01 * c),
            // The material surface, 0.03 outside the marker.
            pressure_point: [0.5 - 0.03 * 0.6, 0.4, 0.3 + 0.03 * 0.8],
            volume: 0.01 / 16.0,
            surface_offset: 0.03,
            flags: MARKER_FORCED,
            ..Marker::default()
        };
        for pressure in [WallPressure::Spec, WallPressure::Viscous] {
            let mut probe = Probe::new(
                2.0 * g.d[0],
                0.01,
                ProbeRule {
                    gradient: WallGradient::Quadratic,
                    pressure,
                },
            );
            probe.root_shift = 0.02;
            probe.mean_pressure_gradient = grad;
            probe.gravity = [0.0, 0.0, -2.0];
            let t = probe_one(&g, &vel, &p, &m, &probe);
            let root: [f64; 3] = std::array::from_fn(|a| m.position[a] - 0.05 * n_in[a]);
            let lin = probe.linear_pressure_gradient();
            let want: f64 = (0..3).map(|a| lin[a] * root[a]).sum();
            assert!(
                (t.pressure - want).abs() < 1e-13,
                "{} vs {want}",
                t.pressure
            );
            // The force: the pressure at the pressure point (the surface) on the vector area.
            let at_surface: f64 = (0..3).map(|a| lin[a] * m.pressure_point[a]).sum();
            for a in 0..3 {
                // t = -p_R n with n = -n_in.
                assert!((t.traction[a] - want * n_in[a]).abs() < 1e-13);
                assert!((t.force[a] + at_surface * m.area_vector[a]).abs() < 1e-15);
            }
        }
    }

    /// The extrapolated wall pressure gradient is exact when lap u . n is linear in the distance
    /// from the wall: u_z = c z^3 has lap u_z = 6 c z, so dp/dn|_R = mu 6 c z_R, while the
    /// viscous rule takes 6 c z_T.
    #[test]
    fn extrapolated_wall_pressure_gradient_is_exact_for_a_linear_laplacian() {
        let g = Grid::new([16, 16, 16], [1.0; 3], [false; 3]);
        let mut vel = Velocity::zeros(&g);
        let c = 0.7;
        fill(&g, &mut vel.0[2], |x| c * x[2].powi(3));
        let p = Field::zeros(&g, Location::Center);
        let z_r = 0.4;
        let m = Marker {
            position: [0.5, 0.5, z_r],
            normal: [0.0, 0.0, -1.0],
            area: 1.0,
            area_vector: [0.0, 0.0, 1.0],
            pressure_point: [0.5, 0.5, z_r],
            volume: 1.0,
            flags: MARKER_FORCED,
            ..Marker::default()
        };
        let (mu, l) = (0.01, 2.0 * g.d[0]);
        let rule = |pressure| ProbeRule {
            gradient: WallGradient::Tip,
            pressure,
        };
        let t = probe_one(
            &g,
            &vel,
            &p,
            &m,
            &Probe::new(l, mu, rule(WallPressure::Extrapolated)),
        );
        let want = -0.5 * l * mu * 6.0 * c * z_r;
        assert!(
            (t.pressure - want).abs() < 1e-12,
            "{} vs {want}",
            t.pressure
        );
        let t = probe_one(
            &g,
            &vel,
            &p,
            &m,
            &Probe::new(l, mu, rule(WallPressure::Viscous)),
        );
        let viscous = -0.5 * l * mu * 6.0 * c * (z_r + l);
        assert!(
            (t.pressure - viscous).abs() < 1e-12,
            "{} vs {viscous}",
            t.pressure
        );
    }
}
