//! The hook through which an immersed boundary (or any body force that needs the predicted
//! velocity) enters the RK3 substep, between the predictor and the Poisson solve (SPEC §1):
//!
//! ```text
//! u* = u^{r-1} + dt (alpha_r RHS^{r-1} + beta_r RHS^{r-2} - gamma_r grad p^{r-3/2})
//! u^ = u* + gamma_r dt f_ibm          <- Forcing::apply
//! ```

use crate::field::{Field, Velocity};
use crate::grid::Grid;

/// What the substep tells a forcing about where it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SubstepInfo {
    /// Time step number n of the step being taken (t_n -> t_{n+1}).
    pub step: u64,
    /// RK substep r = 1, 2, 3.
    pub substep: usize,
    /// t_n.
    pub time: f64,
    /// The full step dt.
    pub dt: f64,
    /// gamma_r dt, the substep's effective time step.
    pub gamma_dt: f64,
}

/// What the step tells a forcing when it ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepEnd {
    /// t_{n+1}.
    pub time: f64,
    /// The step's dt.
    pub dt: f64,
    /// The mean driving force per unit volume over the step (-G, the mean pressure gradient).
    pub drive_force: [f64; 3],
}

/// A forcing applied to the predicted velocity inside each RK substep.
pub trait Forcing {
    /// Called after the predictor of every substep. On entry `vel` holds u* with its ghost
    /// layers filled for the case's boundary conditions; on return its interior holds
    /// u^ = u* + gamma_r dt f. The caller fills the ghost layers again afterwards.
    fn apply(&mut self, grid: &Grid, vel: &mut Velocity, info: &SubstepInfo);

    /// Whether [`Forcing::apply`] does anything; when false the substep skips the call and the
    /// ghost refill after it. The default is true.
    fn is_active(&self) -> bool {
        true
    }

    /// Called once at the end of a full step with u^{n+1} and p^{n+1} (ghosts filled), e.g. to
    /// evaluate probe tractions. The default does nothing.
    fn end_of_step(&mut self, _grid: &Grid, _vel: &Velocity, _p: &Field, _end: &StepEnd) {}
}

/// No forcing: the case has no immersed bodies, and nothing is computed.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoForcing;

impl Forcing for NoForcing {
    fn is_active(&self) -> bool {
        false
    }

    #[inline]
    fn apply(&mut self, _grid: &Grid, _vel: &mut Velocity, _info: &SubstepInfo) {}
}
