//! The solid's state in a checkpoint: what a run needs to continue to the same bytes.
//!
//! Saved: t, the sub-step count, the phase (fixed, fracture), u, v, a, every bond's state, the
//! broken-bond count, the start of the last step (for the markers' step means) and the
//! interface detection (which particles are on it, their crack
//! gaps, the cracked ones, whether a full re-detection is due). Everything else is the model
//! (set up again from the case: lattice, bonds, stiffness, ghosts, loads) or scratch that the
//! next force evaluation rebuilds (padded mirrors, the half kernel's stiffness, contact
//! cells, forces), so restoring marks those stale.

use crate::solid::Solid;
use crate::state::State;
use serde::{Deserialize, Serialize};

/// See the module documentation: the particle count (checked on restore) and the
/// [`State`]. Its bytes are those of the format before `State` existed (the same fields in the
/// same order), so older checkpoints of the same format still load.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Particles (checked on restore).
    pub particles: usize,
    /// The state.
    pub state: State,
}

impl Solid {
    /// The state a checkpoint holds (see [`Snapshot`]).
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            particles: self.len(),
            state: self.state.clone(),
        }
    }

    /// Restores a [`Solid::snapshot`] of a solid set up from the same case.
    pub fn restore(&mut self, s: Snapshot) -> Result<(), String> {
        let n = self.len();
        let st = &s.state;
        let sizes_match = s.particles == n
            && st.intact.len() == self.state.intact.len()
            && [&st.u, &st.v, &st.a]
                .iter()
                .all(|f| f.iter().all(|c| c.len() == n))
            && st.iface.on.len() == n
            && st.iface.gap.len() == n
            && st.iface.cracked.iter().all(|&c| c < n)
            && st.step_start.is_some() == self.state.step_start.is_some()
            && st.step_start.as_ref().is_none_or(|st| {
                [&st.u, &st.v]
                    .iter()
                    .all(|f| f.iter().all(|c| c.len() == n))
            });
        if !sizes_match {
            return Err(format!(
                "the saved solid has {} particles and {} bond states, this case's {n} and {}",
                s.particles,
                st.intact.len(),
                self.state.intact.len()
            ));
        }
        self.state = s.state;
        self.work.damage_max = None;
        // The detection's record of the bond states is of another state: the next one scans all.
        self.iface.seen.clear();
        self.work.keff_stale = true;
        self.work.state_changed();
        Ok(())
    }
}
