//! `[coupling]`: which programs take part, the run's phases, time-step rules and deadlines, and
//! the thresholds of the checks across sections (`crate::facts::check_across`).
//!
//! ```toml
//! [coupling]
//! solid_program = "solid-solver"   # any executable: a path (absolute or relative to the case
//!                                   # directory) or a name on PATH
//! solid_args = []                   # extra arguments given to the solid program
//! fixed_steps = 200                 # N_fix: the solid is held fixed and rigid for steps 0..N_fix
//! fracture_from = 400               # N_frac: bonds may break from this step on
//! max_substeps = 1000               # R = ceil(dt / dt_s) may not exceed this
//! cfl = [1.0, 0.9]                  # optional: the fluid's CFL while the solid is fixed, and
//!                                   # after (SPEC §4); absent: fluid.time.cfl throughout
//! startup_deadline_s = 120          # a solver that is not READY by then is stopped
//! step_deadline_s = 600             # a solver silent for longer than this is stopped
//! gravity = [0.0, 0.0, 0.0]         # g: the solid feels rho_s g, the fluid's probes add the
//!                                   # hydrostatic pressure rho_f g . x (buoyancy)
//! ```

use super::{Problems, Validate, key};
use serde::{Deserialize, Serialize};

/// The `[coupling]` table of a case.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CouplingSection {
    /// The solid program: an executable path (absolute, or relative to the case directory) or a
    /// program name looked up on PATH (and beside the launcher). Any program that speaks the
    /// protocol of [`crate::messages`] may stand here.
    pub solid_program: String,
    /// Extra arguments for the solid program, after `coupled CASE_DIR --run-id ID`.
    pub solid_args: Vec<String>,
    /// The fluid program; by default `fluid-solver` beside the launcher or on PATH.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fluid_program: Option<String>,
    /// Extra arguments for the fluid program.
    pub fluid_args: Vec<String>,
    /// N_fix: the solid is held fixed and rigid during steps `0..fixed_steps` (SPEC §3).
    pub fixed_steps: u64,
    /// N_frac: bond breaking is enabled from this step on. Must be >= `fixed_steps`.
    pub fracture_from: u64,
    /// A fixed coupled time step. Absent: each step takes the fluid's stability limit
    /// (capped by `dt_max`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// An upper bound on the coupled time step.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_max: Option<f64>,
    /// The largest number of solid sub-steps R = ceil(dt / dt_s) per coupled step.
    pub max_substeps: u64,
    /// The fluid's CFL number per phase, `[while the solid is fixed, after]` (SPEC §4: 1.0 then
    /// 0.9). Absent: `fluid.time.cfl` for the whole run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cfl: Option<[f64; 2]>,
    /// Seconds a solver may take from start to READY.
    pub startup_deadline_s: f64,
    /// Seconds any program may wait for its peer's next message before it gives up.
    pub step_deadline_s: f64,
    /// Gravity g (acceleration). The solid gets the body force rho_s g; the fluid (of constant
    /// density) carries it as the hydrostatic pressure rho_f g . x, which its probes add to the
    /// load on the solid, so a body at rest in fluid at rest feels (rho_s - rho_f) V g.
    pub gravity: [f64; 3],
}

impl Default for CouplingSection {
    fn default() -> Self {
        CouplingSection {
            solid_program: "solid-solver".into(),
            solid_args: Vec::new(),
            fluid_program: None,
            fluid_args: Vec::new(),
            fixed_steps: 0,
            fracture_from: 0,
            dt: None,
            dt_max: None,
            max_substeps: 1000,
            cfl: None,
            startup_deadline_s: 120.0,
            step_deadline_s: 600.0,
            gravity: [0.0; 3],
        }
    }
}

impl CouplingSection {
    /// The phase flags of step `n`: (solid fixed, fracture enabled).
    pub fn phase(&self, n: u64) -> (bool, bool) {
        (n < self.fixed_steps, n >= self.fracture_from)
    }
}

impl Validate for CouplingSection {
    fn validate(&self, prefix: &str, p: &mut Problems) {
        p.check(
            !self.solid_program.trim().is_empty(),
            key(prefix, "solid_program"),
            &self.solid_program,
            "the path or name of the solid executable",
        );
        if let Some(f) = &self.fluid_program {
            p.check(
                !f.trim().is_empty(),
                key(prefix, "fluid_program"),
                f,
                "the path or name of the fluid executable",
            );
        }
        p.check(
            self.fracture_from >= self.fixed_steps,
            key(prefix, "fracture_from"),
            self.fracture_from,
            format!(
                ">= coupling.fixed_steps = {} (bonds can only break once the solid is free)",
                self.fixed_steps
            ),
        );
        if let Some(dt) = self.dt {
            p.positive(key(prefix, "dt"), dt);
        }
        p.check(
            self.dt_max.is_none(),
            key(prefix, "dt_max"),
            self.dt_max,
            "absent: bound the coupled step with fluid.time.dt_max",
        );
        p.check(
            self.max_substeps >= 1,
            key(prefix, "max_substeps"),
            self.max_substeps,
            "at least 1",
        );
        if let Some(c) = self.cfl {
            p.check(
                c.iter().all(|x| x.is_finite() && *x > 0.0 && *x <= 1.0),
                key(prefix, "cfl"),
                c,
                "two CFL numbers in (0, 1]: while the solid is fixed, and after",
            );
        }
        p.positive(key(prefix, "startup_deadline_s"), self.startup_deadline_s);
        p.positive(key(prefix, "step_deadline_s"), self.step_deadline_s);
        p.check(
            self.gravity.iter().all(|g| g.is_finite()),
            key(prefix, "gravity"),
            format!("{:?}", self.gravity),
            "three finite numbers",
        );
    }
}

/// Density ratio rho_s/rho_f below which the explicit (weak) coupling is expected to suffer the
/// added-mass instability (SPEC §3: it needs rho_s/rho_f well above 1).
pub const ADDED_MASS_RATIO_WARN: f64 = 10.0;

/// The same under `[fluid.ibm] load = "forcing"`: below it a free body's deformation modes may
/// grow, fed by the forcing on the fluid its volume holds (docs/ibm.md, "Stability of a free
/// body under the forcing rule": rho_s / rho_f = 50 grew, 200 did not).
pub const FORCING_RATIO_WARN: f64 = 200.0;

/// Δs / dx below which a coupled case is refused.
pub const MIN_SPACING_RATIO: f64 = 0.25;
/// Δs / dx above which a coupled case is refused.
pub const MAX_SPACING_RATIO: f64 = 2.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fracture_before_release_is_refused_with_every_problem() {
        let c = CouplingSection {
            solid_program: " ".into(),
            fixed_steps: 10,
            fracture_from: 5,
            dt: Some(-1.0),
            step_deadline_s: 0.0,
            ..Default::default()
        };
        let mut p = Problems::default();
        c.validate("coupling", &mut p);
        let keys: Vec<_> = p.0.iter().map(|x| x.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "coupling.solid_program",
                "coupling.fracture_from",
                "coupling.dt",
                "coupling.step_deadline_s"
            ]
        );
    }

    #[test]
    fn phases_follow_n_fix_and_n_frac() {
        let c = CouplingSection {
            fixed_steps: 2,
            fracture_from: 4,
            ..Default::default()
        };
        let phases: Vec<_> = (0..5).map(|n| c.phase(n)).collect();
        assert_eq!(
            phases,
            [
                (true, false),
                (true, false),
                (false, false),
                (false, false),
                (false, true)
            ]
        );
    }
}
