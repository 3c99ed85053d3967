//! The pressure Poisson solver, exact for the discrete 7-point Laplacian (CaNS's method):
//! a transform per line in x and in y that diagonalises the 1D second difference for the
//! axis' pressure conditions (`eigenvalues`, `transform`), then one tridiagonal solve in z per
//! (kx, ky) mode (`tridiag`), then the inverse transforms.
//!
//! The right-hand side and the solution live in [`Poisson::rhs`], `nx * ny * nz` values without
//! ghosts, x fastest. The singular mode (all axes periodic or Neumann-Neumann) is pinned.

pub mod eigenvalues;
pub mod transform;
pub mod tridiag;

use crate::boundary::{Boundary, PressureBc};
use crate::field::Field;
use crate::grid::Grid;
use eigenvalues::Pair;
use rayon::prelude::*;
use transform::{LineScratch, LineTransform};

struct XyScratch {
    sx: LineScratch,
    sy: LineScratch,
    t: Vec<f64>,
}

struct ZScratch {
    cp: Vec<f64>,
    q: Vec<f64>,
    lam: Vec<f64>,
}

/// The Poisson solver of one grid and set of pressure conditions, scratch included.
pub struct Poisson {
    n: [usize; 3],
    /// Per-axis condition pairs.
    pub pairs: [Pair; 3],
    tx: LineTransform,
    ty: LineTransform,
    lam_x: Vec<f64>,
    lam_y: Vec<f64>,
    bz: Vec<f64>,
    a: f64,
    z_periodic: bool,
    singular: bool,
    /// Right-hand side on entry to [`Poisson::solve`], solution on return (x fastest, no ghosts).
    pub rhs: Vec<f64>,
    scale: f64,
    xy: Vec<XyScratch>,
    kc: usize,
    z: Vec<ZScratch>,
    jc: usize,
}

/// The pair of an axis from its two face conditions.
pub fn pair_of(lo: PressureBc, hi: PressureBc) -> Pair {
    match (lo, hi) {
        (PressureBc::Periodic, _) | (_, PressureBc::Periodic) => Pair::PP,
        (PressureBc::Neumann, PressureBc::Neumann) => Pair::NN,
        (PressureBc::Dirichlet, PressureBc::Dirichlet) => Pair::DD,
        (PressureBc::Neumann, PressureBc::Dirichlet) => Pair::ND,
        (PressureBc::Dirichlet, PressureBc::Neumann) => Pair::DN,
    }
}

#[derive(Clone, Copy)]
struct SendPtr(*mut f64);
// SAFETY: used only to hand disjoint rows of one buffer to distinct workers (see solve_z).
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

impl Poisson {
    /// Plans the transforms and builds all scratch for `chunks` parallel workers.
    pub fn new(grid: &Grid, bc: &Boundary, chunks: usize) -> Poisson {
        let n = grid.n;
        let pairs = [0, 1, 2].map(|a| pair_of(bc.pressure(a, 0), bc.pressure(a, 1)));
        let tx = LineTransform::new(pairs[0], n[0]);
        let ty = LineTransform::new(pairs[1], n[1]);
        let idx2 = grid.inv_d[0] * grid.inv_d[0];
        let idy2 = grid.inv_d[1] * grid.inv_d[1];
        let a = grid.inv_d[2] * grid.inv_d[2];
        let lam_x: Vec<f64> = eigenvalues::eigenvalues(pairs[0], n[0])
            .iter()
            .map(|l| l * idx2)
            .collect();
        let lam_y: Vec<f64> = eigenvalues::eigenvalues(pairs[1], n[1])
            .iter()
            .map(|l| l * idy2)
            .collect();
        let z_periodic = pairs[2] == Pair::PP;
        let mut bz = vec![-2.0 * a; n[2]];
        if !z_periodic {
            let end = |p: PressureBc| if p == PressureBc::Neumann { a } else { -a };
            bz[0] += end(bc.pressure(2, 0));
            bz[n[2] - 1] += end(bc.pressure(2, 1));
        }
        let zero_mode = |p: Pair| matches!(p, Pair::PP | Pair::NN);
        let singular = pairs.iter().all(|&p| zero_mode(p));
        let chunks = chunks.max(1);
        let kc = n[2].div_ceil(chunks);
        let jc = n[1].div_ceil(chunks);
        let xy = (0..n[2].div_ceil(kc))
            .map(|_| XyScratch {
                sx: tx.scratch(),
                sy: ty.scratch(),
                t: vec![0.0; n[0] * n[1]],
            })
            .collect();
        let z = (0..n[1].div_ceil(jc))
            .map(|_| ZScratch {
                cp: vec![0.0; n[2] * n[0].max(2)],
                q: vec![0.0; if z_periodic { n[2] * n[0] } else { 0 }],
                lam: vec![0.0; n[0]],
            })
            .collect();
        Poisson {
            n,
            pairs,
            scale: 1.0 / (tx.norm() * ty.norm()),
            tx,
            ty,
            lam_x,
            lam_y,
            bz,
            a,
            z_periodic,
            singular,
            rhs: vec![0.0; n[0] * n[1] * n[2]],
            xy,
            kc,
            z,
            jc,
        }
    }

    /// The factor the right-hand side must be multiplied by before [`Poisson::solve_scaled`]
    /// (the transforms' normalisation).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Solves `lap x = rhs` in place in [`Poisson::rhs`] (which must have zero mean when the
    /// problem is singular). On return `rhs` holds x, whose 7-point Laplacian is the input.
    pub fn solve(&mut self) {
        let s = self.scale;
        self.rhs.par_iter_mut().for_each(|v| *v *= s);
        self.solve_scaled();
    }

    /// As [`Poisson::solve`] for a right-hand side already multiplied by [`Poisson::scale`].
    pub fn solve_scaled(&mut self) {
        self.transform_xy(true);
        self.solve_z();
        self.transform_xy(false);
    }

    fn transform_xy(&mut self, forward: bool) {
        let [nx, ny, _] = self.n;
        let slab = nx * ny;
        let (tx, ty) = (&self.tx, &self.ty);
        let y_id = ty.is_identity() || ny == 1;
        self.rhs
            .par_chunks_mut(slab * self.kc)
            .zip(self.xy.par_iter_mut())
            .for_each(|(group, s)| {
                for slab_data in group.chunks_mut(slab) {
                    if forward {
                        for row in slab_data.chunks_mut(nx) {
                            tx.forward(row, &mut s.sx);
                        }
                        if !y_id {
                            transpose(slab_data, &mut s.t, nx, ny);
                            for line in s.t.chunks_mut(ny) {
                                ty.forward(line, &mut s.sy);
                            }
                            transpose(&s.t, slab_data, ny, nx);
                        }
                    } else {
                        if !y_id {
                            transpose(slab_data, &mut s.t, nx, ny);
                            for line in s.t.chunks_mut(ny) {
                                ty.inverse(line, &mut s.sy);
                            }
                            transpose(&s.t, slab_data, ny, nx);
                        }
                        for row in slab_data.chunks_mut(nx) {
                            tx.inverse(row, &mut s.sx);
                        }
                    }
                }
            });
    }

    fn solve_z(&mut self) {
        let [nx, ny, nz] = self.n;
        let ptr = SendPtr(self.rhs.as_mut_ptr());
        let stride = nx * ny;
        let jc = self.jc;
        let (lam_x, lam_y, bz, a) = (&self.lam_x, &self.lam_y, &self.bz, self.a);
        let (z_periodic, singular) = (self.z_periodic, self.singular);
        self.z.par_iter_mut().enumerate().for_each(|(g, s)| {
            let ptr = ptr;
            for j in g * jc..((g + 1) * jc).min(ny) {
                // Mode column j: rows (k, j) for k = 0..nz, distinct from every other j's.
                // The singular mode (0, 0) is solved on its own.
                let i0 = if singular && j == 0 { 1 } else { 0 };
                let m = nx - i0;
                for i in 0..nx {
                    s.lam[i] = lam_x[i] + lam_y[j];
                }
                // SAFETY: rows (k, j), k = 0..nz, columns i0..nx, belong to this worker only
                // (workers own disjoint j ranges), and lie inside `rhs`.
                let rows = tridiag::Rows {
                    ptr: unsafe { ptr.0.add(j * nx + i0) },
                    stride,
                    nz,
                };
                if m > 0 {
                    if z_periodic && nz == 1 {
                        let row = unsafe { std::slice::from_raw_parts_mut(rows.ptr, m) };
                        for (v, l) in row.iter_mut().zip(&s.lam[i0..]) {
                            *v /= l;
                        }
                    } else if z_periodic {
                        unsafe { tridiag::cyclic_rows(rows, &s.lam[i0..], a, &mut s.cp, &mut s.q) };
                    } else {
                        unsafe { tridiag::thomas_rows(rows, &s.lam[i0..], bz, a, &mut s.cp) };
                    }
                }
                if i0 == 1 {
                    // Gather the column (0, 0), solve it pinned, scatter it back.
                    let col = &mut s.lam[..0];
                    let _ = col;
                    let base = unsafe { ptr.0.add(j * nx) };
                    let cp = &mut s.cp;
                    let (d, rest) = cp.split_at_mut(nz);
                    for k in 0..nz {
                        d[k] = unsafe { *base.add(k * stride) };
                    }
                    tridiag::singular_column(d, bz, a, z_periodic, &mut rest[..nz]);
                    for k in 0..nz {
                        unsafe { *base.add(k * stride) = d[k] };
                    }
                }
            }
        });
    }

    /// Copies the solution into the interior of a cell-centred field (ghosts untouched).
    pub fn copy_to(&self, grid: &Grid, phi: &mut Field) {
        let [nx, ny, _] = self.n;
        let slab = grid.strides()[2];
        phi.data[slab..]
            .par_chunks_mut(slab)
            .zip(self.rhs.par_chunks(nx * ny))
            .for_each(|(dst, src)| {
                for j in 0..ny {
                    let o = grid.idx(0, j as isize, -1);
                    dst[o..o + nx].copy_from_slice(&src[j * nx..(j + 1) * nx]);
                }
            });
    }
}

/// `dst[i * rows + j] = src[j * cols + i]` for a `rows x cols` matrix `src` (row-major).
fn transpose(src: &[f64], dst: &mut [f64], cols: usize, rows: usize) {
    const B: usize = 16;
    for jb in (0..rows).step_by(B) {
        for ib in (0..cols).step_by(B) {
            for j in jb..(jb + B).min(rows) {
                for i in ib..(ib + B).min(cols) {
                    dst[i * rows + j] = src[j * cols + i];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
