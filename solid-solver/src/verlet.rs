//! Velocity Verlet (the default integrator).
//!
//! V^{n+1/2} = V^n + (dt/2) A^n,  X^{n+1} = X^n + dt V^{n+1/2},  A^{n+1} = F(X^{n+1}) / ρ,
//! V^{n+1} = V^{n+1/2} + (dt/2) A^{n+1}.  Ghost particles follow their prescribed motion.

use crate::forces::{apply_ghosts, compute_forces, pads_each_substep, sync_padded};
use crate::model::Model;
use crate::state::State;
use crate::work::Work;
use rayon::ThreadPool;

/// One Verlet substep t → t + dt; returns the bonds broken.
pub(crate) fn step(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    ext: &[Vec<f64>; 3],
    pool: &ThreadPool,
    dt: f64,
) -> u64 {
    let h = 0.5 * dt;
    for d in 0..3 {
        let (u, v, a) = (&mut state.u[d], &mut state.v[d], &state.a[d]);
        // Ghosts have a = 0 and are put back on their prescribed motion just below.
        for c in 0..u.len() {
            v[c] += h * a[c];
            u[c] += dt * v[c];
        }
    }
    state.time += dt;
    apply_ghosts(model, state, state.time);
    if pads_each_substep(model) {
        sync_padded(model, state, work);
    }
    let broken = compute_forces(model, state, work, ext, pool, true);
    for d in 0..3 {
        let (v, a) = (&mut state.v[d], &state.a[d]);
        for c in 0..v.len() {
            v[c] += h * a[c];
        }
    }
    broken
}
