//! Velocity Verlet (the default integrator).
//!
//! V^{n+1/2} = V^n + (dt/2) A^n,  X^{n+1} = X^n + dt V^{n+1/2},  A^{n+1} = F(X^{n+1}) / ρ,
//! V^{n+1} = V^{n+1/2} + (dt/2) A^{n+1}.  Ghost particles follow their prescribed motion.
//!
//! Between two sub-steps of one advance nothing reads the state, so the closing half kick of
//! one and the opening half kick and drift of the next are one pass over the particles (in
//! the force evaluation's closing pass), which also writes the compact kernel's lines: the
//! same operations on each value, in the same order, as two passes.

use crate::forces::{PARTICLE_CHUNK, apply_ghosts, compute_forces};
use crate::material::pmb_compact::P4;
use crate::model::Model;
use crate::state::State;
use crate::work::Work;
use rayon::ThreadPool;
use rayon::prelude::*;

/// One Verlet substep t → t + dt; returns the bonds broken. `more`: another sub-step of the
/// same dt follows at once (its opening then rides on this one's closing pass).
pub(crate) fn step(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    ext: &[Vec<f64>; 3],
    pool: &ThreadPool,
    dt: f64,
    more: bool,
) -> u64 {
    let h = 0.5 * dt;
    if !std::mem::take(&mut work.opened) {
        open(state, work, pool, h, dt);
    }
    state.time += dt;
    apply_ghosts(model, state, state.time);
    if work.lines_fresh {
        // The ghosts were put back on their motion after the lines were written.
        let [x, y, z] = &state.u;
        for &c in &model.ghosts {
            work.uf[c].u = P4([x[c], y[c], z[c], 0.0]);
        }
    }
    // The closing half kick V += h A rides on the accelerations' pass.
    compute_forces(
        model,
        state,
        work,
        ext,
        pool,
        true,
        Some(h),
        more.then_some(dt),
    )
}

/// The opening half kick and drift, V += h A and U += dt V (ghosts have A = 0 and are put
/// back on their prescribed motion after), the three components in one pass; where the
/// compact kernel's lines exist, they take the new u.
fn open(state: &mut State, work: &mut Work, pool: &ThreadPool, h: f64, dt: f64) {
    const K: usize = PARTICLE_CHUNK;
    let n = state.u[0].len();
    let lines = (work.uf.len() == n && !work.split_passes)
        .then_some(crate::forces::SendUf(work.uf.as_mut_ptr()));
    let [ux, uy, uz] = &mut state.u;
    let [vx, vy, vz] = &mut state.v;
    let [ax, ay, az] = &state.a;
    pool.install(|| {
        (
            ux.par_chunks_mut(K),
            uy.par_chunks_mut(K),
            uz.par_chunks_mut(K),
        )
            .into_par_iter()
            .zip((
                vx.par_chunks_mut(K),
                vy.par_chunks_mut(K),
                vz.par_chunks_mut(K),
            ))
            .zip((ax.par_chunks(K), ay.par_chunks(K), az.par_chunks(K)))
            .enumerate()
            .for_each(|(j, (((ux, uy, uz), (vx, vy, vz)), (ax, ay, az)))| {
                for (u, v, a) in [(&mut *ux, vx, ax), (&mut *uy, vy, ay), (&mut *uz, vz, az)] {
                    for c in 0..u.len() {
                        v[c] += h * a[c];
                        u[c] += dt * v[c];
                    }
                }
                if let Some(l) = &lines {
                    // SAFETY: chunk j's lines, which no other task touches.
                    let uf = unsafe { std::slice::from_raw_parts_mut(l.0.add(j * K), ux.len()) };
                    crate::material::pmb_compact::put_u(uf, [ux, uy, uz]);
                }
            })
    });
    work.lines_fresh = lines.is_some();
}
