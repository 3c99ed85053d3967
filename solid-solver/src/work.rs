//! A solid's [`Work`]: the scratch a force evaluation rebuilds from the model and the state.

use crate::material::pmb_half;

/// A solid's scratch: mirrors and sums that a force evaluation rebuilds from the model and the
/// [`State`], with the flags that say when they must be. Nothing here is saved in a checkpoint;
/// a restore marks it stale.
#[derive(Debug)]
pub(crate) struct Work {
    /// Padded mirrors of u (and v when damping is on); u's allocated on first use.
    pub(crate) u_pad: [Vec<f64>; 3],
    pub(crate) v_pad: [Vec<f64>; 3],
    /// Padded θ (LPS).
    pub(crate) theta_pad: Vec<f64>,
    pub(crate) theta: Vec<f64>,
    /// Q_h of the corrected LPS force state, compact and padded (see `lps::force_state`).
    pub(crate) lps_q: Vec<f64>,
    pub(crate) lps_q_pad: Vec<f64>,
    /// Total force density (internal + damping + contact + external).
    pub(crate) force: [Vec<f64>; 3],
    /// RK3 scratch: previous right-hand sides of u and v.
    pub(crate) rk_prev: [Vec<f64>; 6],
    /// Contact's cell list and candidate pairs.
    pub(crate) contact: Option<crate::contact::CellList>,
    /// The half kernel's padded force sums (allocated on its first pass).
    pub(crate) f_pad: [Vec<f64>; 3],
    /// The half kernel's effective stiffness c0 g Γ dV λ (state layout; 0 where broken or
    /// absent) and whether it must be rebuilt from `stiff` and `intact` (they changed outside
    /// the half kernel).
    pub(crate) keff: Vec<f32>,
    pub(crate) keff_stale: bool,
    /// Whether the compact kernel's copy of `keff` (in its plan's records) must be refreshed
    /// from `keff`.
    pub(crate) kb_stale: bool,
    /// The half-stencil plan (PMB: the half kernel's units and slabs, and the mirror pass of
    /// both pair kernels).
    pub(crate) half: Option<pmb_half::HalfPlan>,
    /// The compact kernel's bond lists (built when that kernel first runs).
    pub(crate) compact: Option<crate::material::pmb_compact::CompactPlan>,
    /// The compact kernel's u and force sums, a line per particle (allocated with the lists;
    /// the sums are zero between passes).
    pub(crate) uf: Vec<crate::material::pmb_compact::UF>,
    /// Whether the last compact pass left its sums in `uf` for the closing pass to take
    /// (without pair damping), instead of copying them out into the force arrays.
    pub(crate) sums_in_uf: bool,
    /// The lines in `uf` hold the state's u: the Verlet pass that moved the particles wrote
    /// them, so the next force evaluation's compact pass need not copy u in (it takes the flag
    /// whatever kernel runs).
    pub(crate) lines_fresh: bool,
    /// The last force evaluation's closing pass also made the next Verlet sub-step's opening
    /// half kick and drift (see `verlet::step`).
    pub(crate) opened: bool,
    /// Make each Verlet sub-step's passes apart, as they were before the closing pass took the
    /// next one's opening (tests: both give the same bits).
    pub(crate) split_passes: bool,
    /// Run the compact kernel's portable build even where the CPU has the vector one (tests:
    /// both give the same bits).
    pub(crate) portable: bool,
    /// Pairs broken per slab in the last half-stencil pass.
    pub(crate) slab_broken: Vec<u64>,
    /// max_h φ_h and the broken-bond count it was taken at: damage changes only when a bond
    /// breaks, so a step that broke none reports it without the pass over every family.
    pub(crate) damage_max: Option<(u64, f64)>,
    /// The forces are not those of the state (it changed since they were taken).
    pub(crate) forces_stale: bool,
    /// The internal force densities (bonds and contact, before the external, body and
    /// damping terms) of the last Verlet closing pass that ended an advance, kept where they
    /// depend on u alone (no pair damping) and no bond broke in that pass (allocated by the
    /// first `Solid::set_external_forces`; empty, nothing kept, before).
    pub(crate) f_int: [Vec<f64>; 3],
    /// `f_int` holds the internal forces of the state as it is: only the external forces
    /// changed since (`Solid::set_external_forces`), so the next advance's first forces are
    /// `f_int` plus the other terms, without a pass over the bonds.
    pub(crate) int_fresh: bool,
    /// Never reuse `f_int` (tests: both give the same bits).
    pub(crate) no_int_reuse: bool,
    /// Advances that began from `f_int`.
    pub(crate) int_reused: u64,
}

impl Work {
    /// The state changed (u, v, the bonds, the kernel): the next force evaluation is a full
    /// one.
    pub(crate) fn state_changed(&mut self) {
        self.forces_stale = true;
        self.int_fresh = false;
    }

    /// Only the external force densities changed: the internal forces kept in `f_int`, if
    /// fresh, still hold.
    pub(crate) fn external_changed(&mut self) {
        self.forces_stale = true;
    }
}
