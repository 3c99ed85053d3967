//! What a program's `check` tells the launcher about its own section of a case, and the checks
//! across sections the launcher makes from them.
//!
//! Each program owns its section (`[fluid]`, `[solid]`) and is the only one that reads it. The
//! launcher validates `[coupling]` and `[run]` itself, runs `PROGRAM check CASE_DIR --facts` for
//! each program, and checks across sections (the solid inside the fluid box, spacings against
//! dx, the sub-step count, memory) from the [`Facts`] they print, never from the other's schema.
//! A solid program written elsewhere implements `check --facts` and the protocol, nothing more
//! (docs/coupling.md, "Swapping in another solid solver").
//!
//! The form on stdout is TOML (exit status 0; a refused case exits non-zero with its problems
//! on stderr):
//!
//! ```toml
//! role = "solid"                       # "fluid" or "solid"
//! protocol = 5                         # the coupler protocol the program speaks
//! spacing = 0.1                        # fluid: its smallest cell size dx; solid: its lattice spacing
//! bounds = [[0.2, 0.2, 0.2], [0.6, 0.6, 0.6]]  # fluid: its box; solid: its particles' (optional)
//! dt_stable = 1.2e-5                   # solid: dt_s; fluid: its largest step (optional)
//! memory_bytes = 2.4e7                 # about the most it will allocate
//! threads = 0                          # worker threads asked for (0: one per core)
//! density = 800.0                      # solid: rho_s / rho_f
//! notes = ["bonds break by ..."]       # lines `launcher check` prints
//! [keys]                               # the case keys behind the facts, for messages:
//! spacing = ["solid.spacing", "0.1"]   # fact = [key, value as written]
//! ```

use crate::case::Problems;
use crate::case::coupling::{CouplingSection, MAX_SPACING_RATIO, MIN_SPACING_RATIO};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The environment variable by which the launcher gives the solid program the path of the
/// fluid's facts (`OUTPUT_DIR/fluid-facts.toml`): what a solid needs of the fluid (its dx, what
/// it returns) without reading `[fluid]`. A solid that needs nothing of it ignores it.
pub const FLUID_FACTS_ENV: &str = "FSI_FLUID_FACTS";

/// What a program reports about its section of a case (see the module docs for the form).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Facts {
    /// "fluid" or "solid".
    pub role: String,
    /// The coupler protocol version the program speaks.
    pub protocol: u32,
    /// Fluid: its smallest cell size dx. Solid: its lattice spacing Δs.
    pub spacing: f64,
    /// Fluid: its box. Solid: the bounding box of its particles, when known before set-up.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bounds: Option<[[f64; 3]; 2]>,
    /// Solid: its stable step dt_s. Fluid: the largest step it may take (its fixed dt, or its
    /// CFL estimate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt_stable: Option<f64>,
    /// About the most the program will allocate, in bytes.
    pub memory_bytes: f64,
    /// Worker threads asked for (0: one per core).
    #[serde(default)]
    pub threads: usize,
    /// Fluid: its fixed step, when it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt_fixed: Option<f64>,
    /// Fluid: how often (steps) it recomputes its dt limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt_every: Option<u64>,
    /// Fluid: what it returns to the solid, "forcing" or "probes".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load: Option<String>,
    /// Solid: rho_s / rho_f (rho_f = 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density: Option<f64>,
    /// Solid: the fluid spacing its case gives, when it gives one (it should be the fluid's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid_spacing: Option<f64>,
    /// Lines `launcher check` prints under its verdict.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
    /// The case key and value (as written) behind a fact, for the launcher's messages.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub keys: BTreeMap<String, [String; 2]>,
}

impl Facts {
    /// The facts as the TOML a program prints.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("facts always serialise")
    }

    /// Parses what a program printed; the error says what is wrong.
    pub fn from_toml(text: &str) -> Result<Facts, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// The case key and value behind `fact`, or the role and the fact's name.
    pub fn key_of(&self, fact: &str, value: impl FnOnce() -> String) -> (String, String) {
        match self.keys.get(fact) {
            Some([k, v]) => (k.clone(), v.clone()),
            None => (format!("{} {fact}", self.role), value()),
        }
    }

    /// These facts with `fact` standing for the case's `key = value`.
    pub fn with_key(mut self, fact: &str, key: &str, value: String) -> Facts {
        self.keys.insert(fact.into(), [key.into(), value]);
        self
    }
}

/// True when box `inner` lies inside `outer` (boundaries included, with a relative slack of
/// 1e-12 of the outer box's size for round-off).
pub fn contains(outer: &[[f64; 3]; 2], inner: &[[f64; 3]; 2]) -> bool {
    (0..3).all(|d| {
        let slack = 1e-12 * (outer[1][d] - outer[0][d]).abs();
        inner[0][d] >= outer[0][d] - slack && inner[1][d] <= outer[1][d] + slack
    })
}

/// The checks of a coupled case across its sections, from the two programs' facts: the solid
/// inside the fluid box; a coupled dt the solid can sub-step in at most `max_substeps` steps;
/// a fixed `coupling.dt` that is the fluid's, a CFL per phase only for a CFL-driven fluid that
/// recomputes its dt every step; the solid's spacing within [`MIN_SPACING_RATIO`] to
/// [`MAX_SPACING_RATIO`] fluid cells, and no second, different dx typed in `[solid]`.
pub fn check_across(c: &CouplingSection, fluid: &Facts, solid: &Facts, p: &mut Problems) {
    if let (Some(fb), Some(sb)) = (fluid.bounds, solid.bounds) {
        p.check(
            contains(&fb, &sb),
            "solid",
            format!("particles spanning {:?}..{:?}", sb[0], sb[1]),
            format!("a solid inside the fluid box {:?}..{:?}", fb[0], fb[1]),
        );
    }
    if let Some(dt_s) = solid.dt_stable {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            p.push(
                "solid",
                format!("dt_s = {dt_s}"),
                "a finite stable solid time step > 0",
            );
        } else if let Some(dt) = c.dt.or(fluid.dt_stable) {
            let which = if c.dt.is_some() {
                "coupling.dt"
            } else {
                "fluid dt (from its CFL)"
            };
            let r = (dt / dt_s).ceil();
            p.check(
                dt.is_finite() && r <= c.max_substeps as f64,
                which,
                dt,
                format!(
                    "a step the solid can sub-step: R = ceil(dt / dt_s) = ceil({dt:e} / {dt_s:e}) = {r} \
                     exceeds coupling.max_substeps = {}",
                    c.max_substeps
                ),
            );
        }
    }
    if let Some(dt) = c.dt {
        require(
            p,
            fluid.dt_fixed == Some(dt),
            fluid.key_of("dt_fixed", || format!("{:?}", fluid.dt_fixed)),
            format!(
                "Some({dt}), the same as coupling.dt = {dt} (the fluid takes the coupled step)"
            ),
        );
    }
    if let (Some(cfl), Some(dt)) = (c.cfl, fluid.dt_fixed) {
        let (k, _) = fluid.key_of("dt_fixed", String::new);
        p.push(
            "coupling.cfl",
            format!("{cfl:?}"),
            format!("absent while {k} = {dt} fixes the step (a CFL needs a CFL-driven fluid)"),
        );
    }
    if fluid.dt_fixed.is_none()
        && let Some(every) = fluid.dt_every
    {
        require(
            p,
            every == 1,
            fluid.key_of("dt_every", || every.to_string()),
            "1 in a coupled case (the launcher takes the dt the fluid reports for every step)"
                .into(),
        );
    }
    let dx = fluid.spacing;
    // The markers are one per surface particle: much coarser than the fluid grid, the forcing
    // leaks between them; much finer, most of them share a cell.
    let ratio = solid.spacing / dx;
    require(
        p,
        ratio.is_finite() && (MIN_SPACING_RATIO..=MAX_SPACING_RATIO).contains(&ratio),
        solid.key_of("spacing", || solid.spacing.to_string()),
        format!(
            "a lattice spacing between {MIN_SPACING_RATIO} and {MAX_SPACING_RATIO} fluid cells \
             (the fluid's dx is {dx:e}, so Δs / dx = {ratio:.3}): the immersed boundary forces \
             the fluid at one marker per surface particle"
        ),
    );
    if let Some(fs) = solid.fluid_spacing {
        require(
            p,
            (fs / dx - 1.0).abs() < 1e-9,
            solid.key_of("fluid_spacing", || fs.to_string()),
            format!(
                "absent in a coupled case (it is the fluid's dx, {dx:e}, taken from the fluid \
                 grid), or exactly that"
            ),
        );
    }
}

/// Records the problem `key = value: expected ...` unless `ok` holds.
fn require(p: &mut Problems, ok: bool, (key, value): (String, String), expected: String) {
    if !ok {
        p.push(key, value, expected);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fluid() -> Facts {
        Facts {
            role: "fluid".into(),
            protocol: 5,
            spacing: 0.1,
            bounds: Some([[0.0; 3], [1.0, 0.5, 1.0]]),
            dt_stable: Some(1e-3),
            memory_bytes: 1e6,
            threads: 0,
            dt_fixed: None,
            dt_every: Some(1),
            load: Some("forcing".into()),
            density: None,
            fluid_spacing: None,
            notes: vec![],
            keys: BTreeMap::new(),
        }
    }

    fn solid() -> Facts {
        Facts {
            role: "solid".into(),
            spacing: 0.1,
            bounds: Some([[0.1, 0.1, 0.0], [0.9, 0.4, 0.25]]),
            dt_stable: Some(1e-4),
            density: Some(800.0),
            dt_every: None,
            load: None,
            ..fluid()
        }
        .with_key("spacing", "solid.spacing", "0.1".into())
    }

    fn problems(c: &CouplingSection, f: &Facts, s: &Facts) -> Problems {
        let mut p = Problems::default();
        check_across(c, f, s, &mut p);
        p
    }

    #[test]
    fn facts_read_back_as_printed() {
        let s = solid();
        assert_eq!(Facts::from_toml(&s.to_toml()).unwrap(), s);
        let e = Facts::from_toml("role = \"solid\"\nspacing = 0.1\n").unwrap_err();
        assert!(e.contains("protocol"), "{e}");
    }

    #[test]
    fn a_solid_outside_the_fluid_box_is_refused() {
        let c = CouplingSection::default();
        let out = Facts {
            bounds: Some([[0.1, 0.1, 0.0], [0.9, 0.6, 0.25]]),
            ..solid()
        };
        let p = problems(&c, &fluid(), &out);
        assert_eq!(p.0.len(), 1, "{:?}", p.0);
        assert_eq!(p.0[0].key, "solid");
        assert!(p.0[0].expected.contains("inside the fluid box"));
        // Touching the wall z = 0 is inside.
        let touching = Facts {
            bounds: Some([[0.0; 3], [1.0, 0.5, 0.25]]),
            ..solid()
        };
        assert!(problems(&c, &fluid(), &touching).is_empty());
    }

    #[test]
    fn a_dt_the_solid_cannot_sub_step_is_refused() {
        let c = CouplingSection {
            dt: Some(1e-2),
            max_substeps: 100,
            ..Default::default()
        };
        let f = Facts {
            dt_fixed: Some(1e-2),
            ..fluid()
        };
        let s = Facts {
            dt_stable: Some(1e-5),
            ..solid()
        };
        let p = problems(&c, &f, &s);
        assert_eq!(p.0.len(), 1, "{:?}", p.0);
        assert_eq!(p.0[0].key, "coupling.dt");
        assert!(p.0[0].expected.contains("= 1000"), "{}", p.0[0]);
        // 100 sub-steps exactly is fine.
        let c = CouplingSection {
            dt: Some(1e-3),
            ..c
        };
        let f = Facts {
            dt_fixed: Some(1e-3),
            ..f
        };
        assert!(problems(&c, &f, &s).is_empty());
    }

    #[test]
    fn spacings_and_the_dt_rules_name_the_programs_keys() {
        let c = CouplingSection {
            cfl: Some([1.0, 0.9]),
            dt: Some(1e-3),
            ..Default::default()
        };
        let f = Facts {
            dt_fixed: Some(2e-3),
            dt_stable: Some(2e-3),
            ..fluid()
        }
        .with_key("dt_fixed", "fluid.time.dt", "Some(0.002)".into());
        let s = Facts {
            spacing: 0.5,
            fluid_spacing: Some(0.2),
            ..solid()
        }
        .with_key(
            "fluid_spacing",
            "solid.interface.fluid_spacing",
            "0.2".into(),
        );
        let p = problems(&c, &f, &s);
        let keys: Vec<&str> = p.0.iter().map(|x| x.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "fluid.time.dt",
                "coupling.cfl",
                "solid.spacing",
                "solid.interface.fluid_spacing"
            ],
            "{:?}",
            p.0
        );
        // A program that names no keys is named by its role.
        let mut bare = s.clone();
        bare.keys.clear();
        let p = problems(&CouplingSection::default(), &fluid(), &bare);
        assert!(p.0.iter().any(|x| x.key == "solid spacing"), "{:?}", p.0);
    }
}
