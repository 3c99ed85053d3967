//! Wray's low-storage three-stage Runge-Kutta (the fluid's, SPEC §1) on y = (u, V), y' = (V, A):
//!
//! y^r = y^{r−1} + dt (α_r y'(y^{r−1}) + β_r y'(y^{r−2})),  α = 8/15, 5/12, 3/4,
//! β = 0, −17/60, −5/12; stage r ends at t + (8/15, 2/3, 1) dt.

use crate::solid::{Motion, Solid};

/// α_r.
pub const ALPHA: [f64; 3] = [8.0 / 15.0, 5.0 / 12.0, 3.0 / 4.0];
/// β_r.
pub const BETA: [f64; 3] = [0.0, -17.0 / 60.0, -5.0 / 12.0];
/// Stage end times as fractions of dt.
pub const STAGE_END: [f64; 3] = [8.0 / 15.0, 2.0 / 3.0, 1.0];

impl Solid {
    /// One RK3 step t → t + dt (three force evaluations); returns the bonds broken.
    pub(crate) fn rk3_step(&mut self, dt: f64) -> u64 {
        let t0 = self.state.time;
        let mut broken = 0;
        for r in 0..3 {
            let (al, be) = (ALPHA[r] * dt, BETA[r] * dt);
            for d in 0..3 {
                let [pu0, pu1, pu2, pv0, pv1, pv2] = &mut self.work.rk_prev;
                let (pu, pv) = match d {
                    0 => (pu0, pv0),
                    1 => (pu1, pv1),
                    _ => (pu2, pv2),
                };
                let (u, v, a) = (&mut self.state.u[d], &mut self.state.v[d], &self.state.a[d]);
                for c in 0..u.len() {
                    if self.motion[c] != Motion::Free {
                        continue;
                    }
                    let (du, dv) = (v[c], a[c]);
                    u[c] += al * du + be * pu[c];
                    v[c] += al * dv + be * pv[c];
                    pu[c] = du;
                    pv[c] = dv;
                }
            }
            self.state.time = t0 + STAGE_END[r] * dt;
            self.apply_ghosts(self.state.time);
            if self.pads_each_substep() {
                self.sync_padded();
            }
            broken += self.compute_forces(true);
        }
        broken
    }
}
