//! Velocity Verlet (the default integrator).
//!
//! V^{n+1/2} = V^n + (dt/2) A^n,  X^{n+1} = X^n + dt V^{n+1/2},  A^{n+1} = F(X^{n+1}) / ρ,
//! V^{n+1} = V^{n+1/2} + (dt/2) A^{n+1}.  Ghost particles follow their prescribed motion.

use crate::forces::{PARTICLE_CHUNK, apply_ghosts, compute_forces};
use crate::model::Model;
use crate::state::State;
use crate::work::Work;
use rayon::ThreadPool;
use rayon::prelude::*;

/// One Verlet substep t → t + dt; returns the bonds broken.
pub(crate) fn step(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    ext: &[Vec<f64>; 3],
    pool: &ThreadPool,
    dt: f64,
) -> u64 {
    const K: usize = PARTICLE_CHUNK;
    let h = 0.5 * dt;
    pool.install(|| {
        for d in 0..3 {
            let (u, v, a) = (&mut state.u[d], &mut state.v[d], &state.a[d]);
            // Ghosts have a = 0 and are put back on their prescribed motion just below.
            u.par_chunks_mut(K)
                .zip(v.par_chunks_mut(K))
                .zip(a.par_chunks(K))
                .for_each(|((u, v), a)| {
                    for c in 0..u.len() {
                        v[c] += h * a[c];
                        u[c] += dt * v[c];
                    }
                });
        }
    });
    state.time += dt;
    apply_ghosts(model, state, state.time);
    // The closing half kick V += h A rides on the accelerations' pass.
    compute_forces(model, state, work, ext, pool, true, Some(h))
}
