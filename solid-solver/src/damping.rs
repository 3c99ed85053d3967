//! Pairwise damping: an internal, self-balancing force on the relative velocity of bonded
//! pairs along the bond (rigid translation and rotation are left alone):
//!
//! D_h = Σ_l eta λ_hl Γ dV ((V_l − V_h)·ê) ê,  ê = ζ/|ζ|,  eta = pair · c0 Δs / sqrt(E/ρ).

use crate::bond::{CHUNK, Piece};
use crate::model::Model;
use crate::state::State;
use crate::work::Work;
use rayon::ThreadPool;
use rayon::prelude::*;

/// Adds D_h to the force densities (needs the padded u and V synced).
pub(crate) fn add_damping(model: &Model, state: &State, work: &mut Work, pool: &ThreadPool) {
    let eta = model.terms.pair_damping;
    let (u, v, bonds, layout) = (&work.u_pad, &work.v_pad, &model.bonds, &model.layout);
    let state_chunk = CHUNK * layout.n_off;
    let [fx, fy, fz] = &mut work.force;
    let intact = &state.intact;
    let chunk = |pieces: &[Piece], st: &[u8], f: [&mut [f64]; 3]| {
        let [fx, fy, fz] = f;
        for pc in pieces {
            for i in 0..pc.len {
                let p = pc.pad + i;
                let mut acc = [0.0; 3];
                for (o, b) in bonds.iter().enumerate() {
                    if st[o * CHUNK + pc.local + i] == 0 {
                        continue;
                    }
                    let q = (p as isize + b.delta) as usize;
                    let z: [f64; 3] = std::array::from_fn(|d| b.xi[d] + (u[d][q] - u[d][p]));
                    let r2 = z[0] * z[0] + z[1] * z[1] + z[2] * z[2];
                    let dvn = (0..3).map(|d| (v[d][q] - v[d][p]) * z[d]).sum::<f64>();
                    let s = eta * b.gamma_dv * dvn / r2;
                    for d in 0..3 {
                        acc[d] += s * z[d];
                    }
                }
                fx[pc.local + i] += acc[0];
                fy[pc.local + i] += acc[1];
                fz[pc.local + i] += acc[2];
            }
        }
    };
    pool.install(|| {
        fx.par_chunks_mut(CHUNK)
            .zip(fy.par_chunks_mut(CHUNK))
            .zip(fz.par_chunks_mut(CHUNK))
            .zip(intact.par_chunks(state_chunk))
            .enumerate()
            .for_each(|(ch, (((fx, fy), fz), st))| chunk(layout.chunk_pieces(ch), st, [fx, fy, fz]))
    });
}
