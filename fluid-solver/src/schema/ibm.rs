//! `[fluid.ibm]`: immersed rigid bodies and the multi-direct forcing (SPEC §3, Breugem 2012).
//!
//! ```toml
//! [fluid.ibm]
//! iterations = 2        # N_s, forcing iterations per RK substep
//! retraction = 0.3      # forcing points this far inside the surface, in units of dx
//! probe_length = 2.0    # normal-probe length l, in units of dx
//! probe_gradient = "quadratic"  # tip (SPEC) | one_sided | quadratic
//! probe_pressure = "viscous"    # spec (SPEC) | viscous | extrapolated
//! load = "forcing"      # what a coupled solid receives: forcing (default) | probes (SPEC)
//!
//! [[fluid.ibm.bodies]]
//! kind = "sphere"       # sphere | cylinder | plane | file
//! center = [2.0, 2.0, 2.0]
//! diameter = 1.0
//! motion = "fixed"      # fixed | translate | oscillate
//! ```
//!
//! A case without `[fluid.ibm]` or with an empty `bodies` list does no IBM work.

use coupler_proto::case::{Problems, Validate, key};
use serde::{Deserialize, Serialize};

/// The `[fluid.ibm]` table.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct IbmSection {
    /// N_s, multi-direct forcing iterations per RK substep (SPEC §3: 2 by default).
    pub iterations: u32,
    /// Inward retraction of the forcing points from the material surface along n_in, in units
    /// of dx (Breugem 2012: 0.3, the default for every kind of marker). The surface is where
    /// each marker's `surface_offset` puts it: on the markers of rigid bodies, on the body's
    /// smooth surface outside the particle centres of a peridynamic solid (Δs / 2 on a flat
    /// face); the probes' root sits on the wall the forcing makes, wherever that is.
    pub retraction: f64,
    /// Normal-probe length l in units of dx (SPEC §3: 2).
    pub probe_length: f64,
    /// How the probes take the wall-normal velocity derivative: "tip" (SPEC §3, the tip's
    /// gradient), "one_sided" ((u_T - V_h) / l, a linear profile) or "quadratic" (the default:
    /// through the wall velocity, the tip velocity and the tip gradient).
    pub probe_gradient: ProbeGradient,
    /// The wall-normal pressure gradient the probes extrapolate with: "spec" (SPEC §3, the
    /// wall acceleration), "viscous" (adds mu (lap u) . n taken at the tip; the default) or
    /// "extrapolated" (lap u extrapolated to the wall from two points).
    pub probe_pressure: ProbePressure,
    /// The load each marker returns to a coupled solid: "forcing" (the default: the marker's
    /// share of the immersed-boundary forcing, -Σ_r γ_r F_h dV_h / dt, plus the hydrostatic
    /// pressure on its faces; the solid adds the inertia of the fluid its volume holds) or
    /// "probes" (SPEC §3, the normal-probe tractions t_h A_h). docs/ibm.md, "Which load the
    /// solid receives"; a free deformable body lighter than about 200 times the fluid may be
    /// unstable under "forcing" (docs/ibm.md, "Stability of a free body under the forcing
    /// rule").
    pub load: LoadRule,
    /// The rigid bodies.
    pub bodies: Vec<BodySection>,
}

/// The probes' wall-gradient rule (see `fluid_solver::probe::WallGradient`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum ProbeGradient {
    /// du/dn at the root = du/dn at the tip (SPEC).
    Tip,
    /// A linear profile from the wall velocity to the tip velocity: (u_T - V_h) / l.
    #[serde(rename = "one_sided")]
    OneSided,
    /// A quadratic profile from the wall to the tip (the default).
    #[default]
    Quadratic,
}

/// The probes' wall pressure-gradient rule (see `fluid_solver::probe::WallPressure`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum ProbePressure {
    /// dp/dn at the root = -rho_f a . n (SPEC).
    Spec,
    /// dp/dn at the root = -rho_f a . n + mu (lap u) . n (the viscous part from the tip; the
    /// default).
    #[default]
    Viscous,
    /// As `viscous`, with lap u extrapolated linearly to the root from the tip and a second point
    /// l further out (docs/ibm.md: closer on curved walls, not yet validated as a default).
    Extrapolated,
}

/// What the fluid returns to a coupled solid for each marker (see [`IbmSection::load`]).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum LoadRule {
    /// The marker's share of the forcing (momentum conserving: the solid receives exactly the
    /// momentum the forcing takes from the fluid; the default).
    #[default]
    Forcing,
    /// The normal-probe tractions of SPEC §3.
    Probes,
}

impl Default for IbmSection {
    fn default() -> Self {
        IbmSection {
            iterations: 2,
            retraction: 0.3,
            probe_length: 2.0,
            probe_gradient: ProbeGradient::Quadratic,
            probe_pressure: ProbePressure::Viscous,
            load: LoadRule::Forcing,
            bodies: Vec::new(),
        }
    }
}

/// The shape of a rigid body.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum BodyKind {
    /// A sphere of `diameter` around `center`.
    Sphere,
    /// An infinite circular cylinder of `diameter` along `axis` through `center`.
    Cylinder,
    /// An infinite plane through `center`, `normal` pointing into the solid, which must be a
    /// coordinate direction (±x, ±y, ±z).
    Plane,
    /// Markers read from `file` (positions relative to `center`).
    File,
}

/// How a rigid body moves.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum MotionKind {
    /// At rest.
    #[default]
    Fixed,
    /// x(t) = center + velocity t.
    Translate,
    /// x(t) = center + amplitude sin(2 pi frequency t).
    Oscillate,
}

/// One `[[fluid.ibm.bodies]]` entry.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BodySection {
    /// The shape.
    pub kind: BodyKind,
    /// A name used in logs and force output (defaults to `body<index>`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Centre (sphere, cylinder), a point on the plane, or the origin of file markers, at t = 0.
    pub center: [f64; 3],
    /// Diameter (sphere, cylinder).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diameter: Option<f64>,
    /// Cylinder axis: "x", "y" or "z".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<String>,
    /// Plane: unit normal pointing into the solid side (a coordinate direction).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<[f64; 3]>,
    /// File bodies: path of the marker file, relative to the case directory. One marker per line,
    /// `x y z nx ny nz area volume` (position relative to `center`, normal into the solid);
    /// `#` starts a comment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// The motion.
    #[serde(default)]
    pub motion: MotionKind,
    /// Translation velocity (motion = "translate").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<[f64; 3]>,
    /// Oscillation amplitude (motion = "oscillate").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude: Option<[f64; 3]>,
    /// Oscillation frequency (motion = "oscillate").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency: Option<f64>,
    /// A velocity added to every marker without moving it: a plane sliding in its own plane
    /// (Couette), for example. Must be tangential for planes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surface_velocity: Option<[f64; 3]>,
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Validate for IbmSection {
    fn validate(&self, prefix: &str, p: &mut Problems) {
        p.check(
            (1..=20).contains(&self.iterations),
            key(prefix, "iterations"),
            self.iterations,
            "an integer in 1..=20",
        );
        p.in_range(key(prefix, "retraction"), self.retraction, 0.0, 1.0);
        p.in_range(key(prefix, "probe_length"), self.probe_length, 0.5, 10.0);
        for (b, body) in self.bodies.iter().enumerate() {
            body.validate(&key(prefix, &format!("bodies[{b}]")), p);
        }
    }
}

impl Validate for BodySection {
    fn validate(&self, prefix: &str, p: &mut Problems) {
        p.check(
            finite3(&self.center),
            key(prefix, "center"),
            self.center,
            "three finite numbers",
        );
        let needs = |p: &mut Problems, present: bool, name: &str, what: &str| {
            p.check(
                present,
                key(prefix, name),
                "missing",
                format!("{what} for kind = {:?}", self.kind).to_lowercase(),
            );
        };
        let forbid = |p: &mut Problems, present: bool, name: &str| {
            p.check(
                !present,
                key(prefix, name),
                "present",
                format!("no `{name}` for kind = {:?}", self.kind).to_lowercase(),
            );
        };
        match self.kind {
            BodyKind::Sphere | BodyKind::Cylinder => {
                match self.diameter {
                    Some(d) => {
                        p.positive(key(prefix, "diameter"), d);
                    }
                    None => needs(p, false, "diameter", "a diameter > 0"),
                }
                if self.kind == BodyKind::Cylinder {
                    match &self.axis {
                        Some(a) => {
                            p.check(
                                matches!(a.as_str(), "x" | "y" | "z"),
                                key(prefix, "axis"),
                                a,
                                "\"x\", \"y\" or \"z\"",
                            );
                        }
                        None => needs(p, false, "axis", "\"x\", \"y\" or \"z\""),
                    }
                } else {
                    forbid(p, self.axis.is_some(), "axis");
                }
                forbid(p, self.normal.is_some(), "normal");
                forbid(p, self.file.is_some(), "file");
            }
            BodyKind::Plane => {
                match self.normal {
                    Some(n) => {
                        let unit_axis = n.iter().filter(|&&c| c.abs() == 1.0).count() == 1
                            && n.iter().filter(|&&c| c == 0.0).count() == 2;
                        p.check(
                            unit_axis,
                            key(prefix, "normal"),
                            n,
                            "a coordinate direction such as [0, 0, -1]",
                        );
                        if let Some(s) = self.surface_velocity {
                            let dot: f64 = (0..3).map(|a| s[a] * n[a]).sum();
                            p.check(
                                dot == 0.0,
                                key(prefix, "surface_velocity"),
                                s,
                                "a velocity tangential to the plane",
                            );
                        }
                    }
                    None => needs(p, false, "normal", "a unit normal into the solid"),
                }
                forbid(p, self.diameter.is_some(), "diameter");
                forbid(p, self.axis.is_some(), "axis");
                forbid(p, self.file.is_some(), "file");
            }
            BodyKind::File => {
                match &self.file {
                    Some(f) => {
                        p.check(!f.is_empty(), key(prefix, "file"), f, "a file name");
                    }
                    None => needs(p, false, "file", "a marker file"),
                }
                forbid(p, self.diameter.is_some(), "diameter");
                forbid(p, self.axis.is_some(), "axis");
                forbid(p, self.normal.is_some(), "normal");
            }
        }
        match self.motion {
            MotionKind::Fixed => {
                forbid(p, self.velocity.is_some(), "velocity");
                forbid(p, self.amplitude.is_some(), "amplitude");
                forbid(p, self.frequency.is_some(), "frequency");
            }
            MotionKind::Translate => {
                match self.velocity {
                    Some(v) => {
                        p.check(
                            finite3(&v),
                            key(prefix, "velocity"),
                            v,
                            "three finite numbers",
                        );
                    }
                    None => needs(
                        p,
                        false,
                        "velocity",
                        "a velocity for motion = \"translate\"",
                    ),
                }
                forbid(p, self.amplitude.is_some(), "amplitude");
                forbid(p, self.frequency.is_some(), "frequency");
            }
            MotionKind::Oscillate => {
                match self.amplitude {
                    Some(v) => {
                        p.check(
                            finite3(&v),
                            key(prefix, "amplitude"),
                            v,
                            "three finite numbers",
                        );
                    }
                    None => needs(p, false, "amplitude", "an amplitude"),
                }
                match self.frequency {
                    Some(f) => {
                        p.positive(key(prefix, "frequency"), f);
                    }
                    None => needs(p, false, "frequency", "a frequency > 0"),
                }
                forbid(p, self.velocity.is_some(), "velocity");
            }
        }
        if let Some(s) = self.surface_velocity {
            p.check(
                finite3(&s),
                key(prefix, "surface_velocity"),
                s,
                "three finite numbers",
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<IbmSection, String> {
        let s: IbmSection = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut p = Problems::default();
        s.validate("fluid.ibm", &mut p);
        if p.is_empty() {
            Ok(s)
        } else {
            Err(p
                .0
                .iter()
                .map(|p| p.to_string())
                .collect::<Vec<_>>()
                .join("\n"))
        }
    }

    #[test]
    fn a_sphere_parses_with_defaults() {
        let s = parse("[[bodies]]\nkind = \"sphere\"\ncenter = [1.0, 2.0, 3.0]\ndiameter = 1.0\n")
            .unwrap();
        assert_eq!(s.iterations, 2);
        assert_eq!(s.probe_length, 2.0);
        assert_eq!(s.bodies[0].motion, MotionKind::Fixed);
    }

    #[test]
    fn bad_bodies_name_key_value_expected() {
        let e = parse("[[bodies]]\nkind = \"sphere\"\ncenter = [1.0, 2.0, 3.0]\n").unwrap_err();
        assert!(
            e.contains("fluid.ibm.bodies[0].diameter = \"missing\""),
            "{e}"
        );
        let e = parse(
            "[[bodies]]\nkind = \"plane\"\ncenter = [0.0, 0.0, 0.5]\nnormal = [0.0, 0.5, 0.5]\n",
        )
        .unwrap_err();
        assert!(e.contains("fluid.ibm.bodies[0].normal"), "{e}");
        let e = parse("iterations = 0\n").unwrap_err();
        assert!(
            e.contains("fluid.ibm.iterations = 0: expected an integer in 1..=20"),
            "{e}"
        );
        let e = parse(
            "[[bodies]]\nkind = \"sphere\"\ncenter = [0.0, 0.0, 0.5]\ndiameter = 1.0\nmotion = \"translate\"\n",
        )
        .unwrap_err();
        assert!(e.contains("fluid.ibm.bodies[0].velocity"), "{e}");
    }

    #[test]
    fn unknown_keys_are_errors() {
        let e = parse("iteration = 2\n").unwrap_err();
        assert!(e.contains("iteration"), "{e}");
        let e = parse(
            "[[bodies]]\nkind = \"sphere\"\ncenter = [1.0, 2.0, 3.0]\ndiameter = 1.0\nradius = 1\n",
        )
        .unwrap_err();
        assert!(e.contains("radius"), "{e}");
    }
}
