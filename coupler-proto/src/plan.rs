//! What each coupled step is: its dt, its phase flags and whether outputs or a checkpoint
//! follow it. The launcher and the in-process driver of the tests plan their steps here, so
//! the two agree to the bit.
//!
//! The dt of step n is the case's `coupling.dt` when set; otherwise the fluid's stability
//! limit reported after step n - 1 (or at READY), capped by `coupling.dt_max`. With
//! `coupling.cfl = [c_fixed, c_free]` that limit is min(c dt_convective, dt_viscous) from the
//! parts the fluid reports, with the c of step n's phase (SPEC §4: 1.0 then 0.9). The solid's
//! limit dt_s then sets the sub-steps R = ceil(dt / dt_s), and a step whose R would exceed
//! `coupling.max_substeps` is refused before it is taken.

use crate::case::CaseOf;
use crate::case::coupling::CouplingSection;
use crate::case::run::RunSection;
use crate::coupling::StepInfo;
use crate::messages::control_flags;

/// Why a step cannot be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The fluid reported no usable stability limit and the case fixes no dt.
    #[error(
        "step {step}: the fluid reported no usable dt limit ({limit}) and the case sets no coupling.dt"
    )]
    NoDt {
        /// The step.
        step: u64,
        /// What the fluid reported.
        limit: f64,
    },
    /// The solid would need more sub-steps than the case allows.
    #[error(
        "step {step}: dt = {dt:e} needs R = {substeps} solid sub-steps of dt_s = {dt_s:e}, more \
         than coupling.max_substeps = {limit}; lower fluid.time.dt_max (or coupling.dt) to at \
         most {:e}, or raise coupling.max_substeps", (*limit as f64) * dt_s
    )]
    TooManySubsteps {
        /// The step.
        step: u64,
        /// The planned dt.
        dt: f64,
        /// The solid's stable step.
        dt_s: f64,
        /// ceil(dt / dt_s).
        substeps: u64,
        /// `coupling.max_substeps`.
        limit: u64,
    },
}

/// The limits the fluid reports (READY, and DONE of every command): see
/// [`crate::messages::Status`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FluidLimits {
    /// Its limit at its own CFL (or its fixed dt).
    pub dt_limit: f64,
    /// Its convective bound at CFL 1.
    pub dt_convective: f64,
    /// Its other bounds (viscous, dt_max).
    pub dt_viscous: f64,
}

impl FluidLimits {
    /// The limits of a fluid's status.
    pub fn of(s: &crate::messages::Status) -> FluidLimits {
        FluidLimits {
            dt_limit: s.dt_limit,
            dt_convective: s.dt_convective,
            dt_viscous: s.dt_viscous,
        }
    }

    /// Only a dt limit (no parts known).
    pub fn only(dt_limit: f64) -> FluidLimits {
        FluidLimits {
            dt_limit,
            dt_convective: f64::INFINITY,
            dt_viscous: f64::INFINITY,
        }
    }
}

/// One planned step: what the launcher sends with STEP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedStep {
    /// Step number, start time and dt.
    pub info: StepInfo,
    /// [`control_flags`] of the step's phase.
    pub flags: u32,
    /// The solid sub-steps R this dt implies (0 when the solid is fixed).
    pub substeps: u64,
}

/// The step planner of a coupled case.
#[derive(Debug, Clone)]
pub struct Plan {
    coupling: CouplingSection,
    run: RunSection,
}

/// The sub-steps R = ceil(dt / dt_s) the solid takes for an outer step dt (the same rounding
/// as the solid's own).
pub fn substeps(dt: f64, dt_s: f64) -> u64 {
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return 1;
    }
    (dt / dt_s * (1.0 - 1e-12)).ceil().max(1.0) as u64
}

impl Plan {
    /// The plan of a case with a `[coupling]` table.
    pub fn of<F, S>(case: &CaseOf<F, S>) -> Option<Plan> {
        Some(Plan::new(case.coupling.as_ref()?, &case.run))
    }

    /// The plan of these sections.
    pub fn new(coupling: &CouplingSection, run: &RunSection) -> Plan {
        Plan {
            coupling: coupling.clone(),
            run: run.clone(),
        }
    }

    /// The number of steps of the run.
    pub fn steps(&self) -> u64 {
        self.run.steps
    }

    /// The phase flags of step `n`.
    pub fn flags(&self, n: u64) -> u32 {
        let (fixed, fracture) = self.coupling.phase(n);
        (if fixed { control_flags::SOLID_FIXED } else { 0 })
            | if fracture { control_flags::FRACTURE } else { 0 }
    }

    /// Step `n` from t = `time`, given the limits the fluid and the solid reported after the
    /// previous step (or at READY).
    pub fn step(
        &self,
        n: u64,
        time: f64,
        fluid: &FluidLimits,
        solid_limit: f64,
    ) -> Result<PlannedStep, PlanError> {
        let fixed = self.flags(n) & control_flags::SOLID_FIXED != 0;
        // With a CFL per phase, the fluid's limit at that CFL, from its parts.
        let fluid_limit = match self.coupling.cfl {
            Some(c) if fluid.dt_convective.is_finite() || fluid.dt_viscous.is_finite() => {
                let cfl = if fixed { c[0] } else { c[1] };
                (cfl * fluid.dt_convective).min(fluid.dt_viscous)
            }
            _ => fluid.dt_limit,
        };
        let dt = match self.coupling.dt {
            Some(dt) => dt,
            None => {
                let dt = self
                    .coupling
                    .dt_max
                    .map_or(fluid_limit, |m| fluid_limit.min(m));
                if fluid_limit.is_nan() || !(dt.is_finite() && dt > 0.0) {
                    return Err(PlanError::NoDt {
                        step: n,
                        limit: fluid_limit,
                    });
                }
                dt
            }
        };
        let flags = self.flags(n);
        let r = if fixed { 0 } else { substeps(dt, solid_limit) };
        if r > self.coupling.max_substeps {
            return Err(PlanError::TooManySubsteps {
                step: n,
                dt,
                dt_s: solid_limit,
                substeps: r,
                limit: self.coupling.max_substeps,
            });
        }
        Ok(PlannedStep {
            info: StepInfo { step: n, time, dt },
            flags,
            substeps: r,
        })
    }

    /// Whether the run writes outputs at its start (step 0).
    pub fn output_at_start(&self) -> bool {
        self.run.output_every > 0
    }

    /// Whether outputs follow step `n` (at step n + 1); the last step always has them.
    pub fn output_after(&self, n: u64) -> bool {
        let k = n + 1;
        k == self.run.steps
            || (self.run.output_every > 0 && k.is_multiple_of(self.run.output_every))
    }

    /// Whether a checkpoint follows step `n` (at step n + 1): every `run.checkpoint_every`
    /// steps and after the last one (so that a finished run can be extended by raising
    /// `run.steps` and resuming), when checkpoints are on.
    pub fn checkpoint_after(&self, n: u64) -> bool {
        let k = n + 1;
        self.run.checkpoint_every > 0
            && (k == self.run.steps || k.is_multiple_of(self.run.checkpoint_every))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(extra: &str) -> Plan {
        let c: CouplingSection = toml::from_str(&format!(
            "fixed_steps = 2\nfracture_from = 4\nmax_substeps = 10\n{extra}\n"
        ))
        .unwrap();
        let r: RunSection = toml::from_str("steps = 6\noutput_every = 4\n").unwrap();
        Plan::new(&c, &r)
    }

    #[test]
    fn phases_dt_and_outputs_follow_the_case() {
        let p = plan("dt_max = 0.5");
        let f: Vec<u32> = (0..6).map(|n| p.flags(n)).collect();
        let (fx, fr) = (control_flags::SOLID_FIXED, control_flags::FRACTURE);
        assert_eq!(f, [fx, fx, 0, 0, fr, fr]);
        assert_eq!(
            p.step(0, 0.0, &FluidLimits::only(0.7), 0.1)
                .unwrap()
                .info
                .dt,
            0.5
        );
        assert_eq!(
            p.step(2, 1.0, &FluidLimits::only(0.3), 0.1)
                .unwrap()
                .info
                .dt,
            0.3
        );
        assert_eq!(
            p.step(2, 1.0, &FluidLimits::only(0.3), 0.1)
                .unwrap()
                .substeps,
            3
        );
        assert!(matches!(
            p.step(3, 1.0, &FluidLimits::only(f64::NAN), 0.1),
            Err(PlanError::NoDt { step: 3, .. })
        ));
        let outs: Vec<u64> = (0..6).filter(|&n| p.output_after(n)).collect();
        assert_eq!(outs, [3, 5]);
        assert!(p.output_at_start());
        assert!((0..6).all(|n| !p.checkpoint_after(n)), "off unless asked");
        let r: RunSection = toml::from_str("steps = 6\ncheckpoint_every = 4\n").unwrap();
        let p = Plan::new(&p.coupling, &r);
        let ck: Vec<u64> = (0..6).filter(|&n| p.checkpoint_after(n)).collect();
        assert_eq!(ck, [3, 5], "every 4 steps and at the end");
    }

    #[test]
    fn a_step_needing_more_substeps_than_allowed_is_refused_with_the_figures() {
        let p = plan("");
        // Fixed steps take no sub-steps, whatever dt is.
        assert_eq!(
            p.step(0, 0.0, &FluidLimits::only(5.0), 0.1)
                .unwrap()
                .substeps,
            0
        );
        let e = p.step(2, 0.0, &FluidLimits::only(1.05), 0.1).unwrap_err();
        assert_eq!(
            e,
            PlanError::TooManySubsteps {
                step: 2,
                dt: 1.05,
                dt_s: 0.1,
                substeps: 11,
                limit: 10
            }
        );
        let m = e.to_string();
        assert!(m.contains("step 2") && m.contains("R = 11") && m.contains("max_substeps = 10"));
        assert_eq!(
            p.step(2, 0.0, &FluidLimits::only(1.0), 0.1)
                .unwrap()
                .substeps,
            10
        );
    }

    #[test]
    fn a_cfl_per_phase_scales_the_convective_bound_only() {
        let p = plan("cfl = [1.0, 0.5]");
        let f = FluidLimits {
            dt_limit: 0.09,
            dt_convective: 0.1,
            dt_viscous: 0.3,
        };
        // Fixed (steps 0, 1): CFL 1; free: 0.5; the viscous bound caps either.
        assert_eq!(p.step(1, 0.0, &f, 1.0).unwrap().info.dt, 0.1);
        assert_eq!(p.step(2, 0.0, &f, 1.0).unwrap().info.dt, 0.05);
        let v = FluidLimits {
            dt_viscous: 0.02,
            ..f
        };
        assert_eq!(p.step(1, 0.0, &v, 1.0).unwrap().info.dt, 0.02);
        // A fluid that reports no parts: its own limit.
        assert_eq!(
            p.step(2, 0.0, &FluidLimits::only(0.07), 1.0)
                .unwrap()
                .info
                .dt,
            0.07
        );
        // Without coupling.cfl the fluid's own limit, whatever the parts.
        assert_eq!(plan("").step(2, 0.0, &f, 1.0).unwrap().info.dt, 0.09);
    }
}
