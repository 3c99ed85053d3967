//! Velocity Verlet (the default integrator).
//!
//! V^{n+1/2} = V^n + (dt/2) A^n,  X^{n+1} = X^n + dt V^{n+1/2},  A^{n+1} = F(X^{n+1}) / ρ,
//! V^{n+1} = V^{n+1/2} + (dt/2) A^{n+1}.  Ghost particles follow their prescribed motion.

use crate::solid::Solid;

impl Solid {
    /// One Verlet substep t → t + dt; returns the bonds broken.
    pub(crate) fn verlet_step(&mut self, dt: f64) -> u64 {
        let h = 0.5 * dt;
        for d in 0..3 {
            let (u, v, a) = (&mut self.state.u[d], &mut self.state.v[d], &self.state.a[d]);
            // Ghosts have a = 0 and are put back on their prescribed motion just below.
            for c in 0..u.len() {
                v[c] += h * a[c];
                u[c] += dt * v[c];
            }
        }
        self.state.time += dt;
        self.apply_ghosts(self.state.time);
        if self.pads_each_substep() {
            self.sync_padded();
        }
        let broken = self.compute_forces(true);
        for d in 0..3 {
            let (v, a) = (&mut self.state.v[d], &self.state.a[d]);
            for c in 0..v.len() {
                v[c] += h * a[c];
            }
        }
        broken
    }
}
