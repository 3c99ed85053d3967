//! Wray's low-storage three-stage Runge-Kutta (the fluid's, SPEC §1) on y = (u, V), y' = (V, A):
//!
//! y^r = y^{r−1} + dt (α_r y'(y^{r−1}) + β_r y'(y^{r−2})),  α = 8/15, 5/12, 3/4,
//! β = 0, −17/60, −5/12; stage r ends at t + (8/15, 2/3, 1) dt.

use crate::forces::{apply_ghosts, compute_forces};
use crate::model::Model;
use crate::model::Motion;
use crate::state::State;
use crate::work::Work;
use rayon::ThreadPool;

/// α_r.
pub const ALPHA: [f64; 3] = [8.0 / 15.0, 5.0 / 12.0, 3.0 / 4.0];
/// β_r.
pub const BETA: [f64; 3] = [0.0, -17.0 / 60.0, -5.0 / 12.0];
/// Stage end times as fractions of dt.
pub const STAGE_END: [f64; 3] = [8.0 / 15.0, 2.0 / 3.0, 1.0];

/// One RK3 step t → t + dt (three force evaluations); returns the bonds broken.
pub(crate) fn step(
    model: &Model,
    state: &mut State,
    work: &mut Work,
    ext: &[Vec<f64>; 3],
    pool: &ThreadPool,
    dt: f64,
) -> u64 {
    let t0 = state.time;
    let mut broken = 0;
    for r in 0..3 {
        let (al, be) = (ALPHA[r] * dt, BETA[r] * dt);
        for d in 0..3 {
            let [pu0, pu1, pu2, pv0, pv1, pv2] = &mut work.rk_prev;
            let (pu, pv) = match d {
                0 => (pu0, pv0),
                1 => (pu1, pv1),
                _ => (pu2, pv2),
            };
            let (u, v, a) = (&mut state.u[d], &mut state.v[d], &state.a[d]);
            for c in 0..u.len() {
                if model.motion[c] != Motion::Free {
                    continue;
                }
                let (du, dv) = (v[c], a[c]);
                u[c] += al * du + be * pu[c];
                v[c] += al * dv + be * pv[c];
                pu[c] = du;
                pv[c] = dv;
            }
        }
        state.time = t0 + STAGE_END[r] * dt;
        apply_ghosts(model, state, state.time);
        broken += compute_forces(model, state, work, ext, pool, true, None, None);
    }
    broken
}
