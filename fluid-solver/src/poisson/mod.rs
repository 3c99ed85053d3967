//! The pressure Poisson solver, exact for the discrete 7-point Laplacian (CaNS's method):
//! a transform per line in x and in y that diagonalises the 1D second difference for the
//! axis' pressure conditions (`eigenvalues`, `transform`), then one tridiagonal solve in z per
//! (kx, ky) mode (`tridiag`), then the inverse transforms.
//!
//! Between the stages the coefficients live in [`Poisson::rhs`] in a transposed layout,
//! `[k][mode m of x][j]`, so that the y transform runs on contiguous lines and no transpose
//! pass is needed: the x transform reads its input line from a source (the divergence of the
//! predicted velocity, computed on the fly) and scatters its coefficients; the inverse gathers
//! them and writes straight into the ghosted pressure-correction field. The singular mode (all
//! axes periodic or Neumann-Neumann) is pinned.

pub mod eigenvalues;
pub mod transform;
pub mod tridiag;

use crate::boundary::{Boundary, PressureBc};
use crate::field::{Field, Velocity};
use crate::grid::Grid;
use eigenvalues::Pair;
use rayon::prelude::*;
use transform::{LineScratch, LineTransform};

struct XyScratch {
    sx: LineScratch,
    sy: LineScratch,
    line: Vec<f64>,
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
    mc: usize,
    slab_sums: Vec<f64>,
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
        let a = grid.inv_d[2] * grid.inv_d[2];
        let mut bz = vec![-2.0 * a; n[2]];
        if pairs[2] != Pair::PP {
            let end = |p: PressureBc| if p == PressureBc::Neumann { a } else { -a };
            bz[0] += end(bc.pressure(2, 0));
            bz[n[2] - 1] += end(bc.pressure(2, 1));
        }
        let zero_mode = |p: Pair| matches!(p, Pair::PP | Pair::NN);
        let singular = pairs.iter().all(|&p| zero_mode(p));
        let inv_d2 = grid.inv_d.map(|d| d * d);
        let mut p = Poisson::with_parts(n, pairs, inv_d2, bz, singular, chunks);
        p.rhs = vec![0.0; n[0] * n[1] * n[2]];
        p
    }

    /// A solver of `n` unknowns per axis whose x and y second differences are diagonalised by
    /// the transforms of `pairs[0]` and `pairs[1]` (scaled by `inv_d2`), and whose z operator
    /// is `inv_d2[2] (x_{k-1} + x_{k+1}) + bz[k] x_k` (cyclic when `pairs[2]` is periodic, then
    /// `bz` must be `-2 inv_d2[2]` throughout). `singular`: pin mode (0, 0, 0). Its
    /// [`Poisson::rhs`] is left empty: the caller sizes it, or lends one (`diffusion`).
    pub fn with_parts(
        n: [usize; 3],
        pairs: [Pair; 3],
        inv_d2: [f64; 3],
        bz: Vec<f64>,
        singular: bool,
        chunks: usize,
    ) -> Poisson {
        assert!(n.iter().all(|&n| n >= 1), "unknowns per axis: {n:?}");
        assert_eq!(bz.len(), n[2], "one z diagonal per unknown");
        let tx = LineTransform::new(pairs[0], n[0]);
        let ty = LineTransform::new(pairs[1], n[1]);
        let a = inv_d2[2];
        let lam_x: Vec<f64> = eigenvalues::eigenvalues(pairs[0], n[0])
            .iter()
            .map(|l| l * inv_d2[0])
            .collect();
        let lam_y: Vec<f64> = eigenvalues::eigenvalues(pairs[1], n[1])
            .iter()
            .map(|l| l * inv_d2[1])
            .collect();
        let z_periodic = pairs[2] == Pair::PP;
        let chunks = chunks.max(1);
        let kc = n[2].div_ceil(chunks);
        let mc = n[0].div_ceil(chunks);
        let xy = (0..n[2].div_ceil(kc))
            .map(|_| XyScratch {
                sx: tx.scratch(),
                sy: ty.scratch(),
                line: vec![0.0; n[0]],
            })
            .collect();
        let z = (0..n[0].div_ceil(mc))
            .map(|_| ZScratch {
                cp: vec![0.0; n[2] * n[1].max(2)],
                q: vec![0.0; if z_periodic { n[2] * n[1] } else { 0 }],
                lam: vec![0.0; n[1]],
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
            rhs: Vec::new(),
            xy,
            kc,
            z,
            mc,
            slab_sums: vec![0.0; n[2]],
        }
    }

    /// Unknowns per axis.
    pub fn unknowns(&self) -> [usize; 3] {
        self.n
    }

    /// The factor the right-hand side must be multiplied by before [`Poisson::solve_scaled`]
    /// (the transforms' normalisation).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Solves `lap x = b` for `b` given in `rhs` in the natural layout (x fastest, no ghosts,
    /// zero mean when the problem is singular); on return `rhs` holds x in the same layout.
    /// Allocates a copy of `rhs`: for tests and set-up, not for the step.
    pub fn solve(&mut self) {
        let [nx, ny, _] = self.n;
        let b = self.rhs.clone();
        let s = self.scale;
        self.forward(&|j, k, line: &mut [f64]| {
            let o = (k * ny + j) * nx;
            for (l, v) in line.iter_mut().zip(&b[o..o + nx]) {
                *l = v * s;
            }
            0.0
        });
        self.solve_z(0.0);
        let mut out = vec![0.0; b.len()];
        self.inverse(&mut out, 0, nx * ny, 0, nx);
        self.rhs = out;
    }

    /// Solves `lap phi = factor div u` (the transforms' [`Poisson::scale`] is applied here);
    /// writes phi into the interior of `phi` (ghosts untouched). Allocates nothing. Returns
    /// the volume mean of velocity component `mean_of` over its interior faces `0..n` (read in
    /// the same pass; summed per slab in index order, so independent of the thread count), or
    /// 0 when `mean_of` is `None`.
    pub fn solve_div(
        &mut self,
        grid: &Grid,
        vel: &Velocity,
        factor: f64,
        phi: &mut Field,
        mean_of: Option<usize>,
    ) -> f64 {
        let [nx, _, _] = self.n;
        let st = grid.strides();
        let (sy, sz) = (st[1], st[2]);
        let [fx, fy, fz] = grid.inv_d.map(|d| d * factor * self.scale);
        let (u, v, w) = (&vel.0[0].data[..], &vel.0[1].data[..], &vel.0[2].data[..]);
        self.forward(&|j, k, line: &mut [f64]| {
            let m0 = grid.idx(0, j as isize, k as isize);
            let (u0, uw) = (&u[m0..][..nx], &u[m0 - 1..][..nx]);
            let (v0, vs) = (&v[m0..][..nx], &v[m0 - sy..][..nx]);
            let (w0, wb) = (&w[m0..][..nx], &w[m0 - sz..][..nx]);
            let line = &mut line[..nx];
            for i in 0..nx {
                line[i] = (u0[i] - uw[i]) * fx + (v0[i] - vs[i]) * fy + (w0[i] - wb[i]) * fz;
            }
            match mean_of {
                Some(0) => u0.iter().sum(),
                Some(1) => v0.iter().sum(),
                Some(_) => w0.iter().sum(),
                None => 0.0,
            }
        });
        let mean = self.slab_sums.iter().sum::<f64>() / grid.cells() as f64;
        self.solve_z(0.0);
        self.inverse(&mut phi.data, sz, sz, grid.idx(0, 0, -1), sy);
        if mean_of.is_some() { mean } else { 0.0 }
    }

    /// Loads the right-hand side of [`Poisson::solve_into`]: `src(j, k, line)` writes row
    /// (j, k) of `b` times [`Poisson::scale`] into `line` (x transforms run as rows arrive).
    pub fn load<F: Fn(usize, usize, &mut [f64]) + Sync>(&mut self, src: &F) {
        self.forward(&|j, k, line: &mut [f64]| {
            src(j, k, line);
            0.0
        });
    }

    /// Solves `(lap + shift) x = b` for the `b` of [`Poisson::load`]; row (j, k) of x goes to
    /// `out[first + k * oslab + row0 + j * rstride ..][..n[0]]`. Allocates nothing. The
    /// problem must not be singular (`shift < 0` with every eigenvalue <= 0 ensures it).
    pub fn solve_into(
        &mut self,
        shift: f64,
        out: &mut [f64],
        first: usize,
        oslab: usize,
        row0: usize,
        rstride: usize,
    ) {
        debug_assert!(!self.singular);
        self.solve_z(shift);
        self.inverse(out, first, oslab, row0, rstride);
    }

    /// Forward x (from `src(j, k, line)`) and y transforms, into the transposed layout.
    /// `src` also returns a number per row, summed per slab in row order into `slab_sums`.
    fn forward<F: Fn(usize, usize, &mut [f64]) -> f64 + Sync>(&mut self, src: &F) {
        let [nx, ny, _] = self.n;
        let slab = nx * ny;
        let kc = self.kc;
        let (tx, ty) = (&self.tx, &self.ty);
        self.rhs
            .par_chunks_mut(slab * kc)
            .zip(self.xy.par_iter_mut())
            .zip(self.slab_sums.par_chunks_mut(kc))
            .enumerate()
            .for_each(|(g, ((group, s), sums))| {
                for (kk, (sl, sum)) in group.chunks_mut(slab).zip(sums.iter_mut()).enumerate() {
                    let k = g * kc + kk;
                    let mut acc = 0.0;
                    for j in 0..ny {
                        acc += src(j, k, &mut s.line);
                        tx.forward_scatter(&mut s.line, &mut sl[j..], ny, &mut s.sx);
                    }
                    *sum = acc;
                    if !ty.is_identity() {
                        for line in sl.chunks_mut(ny) {
                            ty.forward(line, &mut s.sy);
                        }
                    }
                }
            });
    }

    /// Inverse y and x transforms; row (j, k) of the result goes to
    /// `out[first + k * oslab + row0 + j * rstride ..][..nx]`.
    fn inverse(
        &mut self,
        out: &mut [f64],
        first: usize,
        oslab: usize,
        row0: usize,
        rstride: usize,
    ) {
        let [nx, ny, _] = self.n;
        let slab = nx * ny;
        let kc = self.kc;
        let (tx, ty) = (&self.tx, &self.ty);
        self.rhs
            .par_chunks_mut(slab * kc)
            .zip(out[first..].par_chunks_mut(oslab * kc))
            .zip(self.xy.par_iter_mut())
            .for_each(|((group, og), s)| {
                for (sl, os) in group.chunks_mut(slab).zip(og.chunks_mut(oslab)) {
                    if !ty.is_identity() {
                        for line in sl.chunks_mut(ny) {
                            ty.inverse(line, &mut s.sy);
                        }
                    }
                    for j in 0..ny {
                        let o = row0 + j * rstride;
                        tx.inverse_gather(&sl[j..], ny, &mut os[o..o + nx], &mut s.sx);
                    }
                }
            });
    }

    /// Copies the solution of [`Poisson::solve`] (natural layout) into the interior of a
    /// cell-centred field (ghosts untouched).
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

    /// The z stage: one tridiagonal solve per (x mode m, y mode j), vectorised over j, of
    /// `(lap + shift) x = b` (`shift` 0 for the pressure, -1/c for a Helmholtz problem).
    pub fn solve_z(&mut self, shift: f64) {
        let [nx, ny, nz] = self.n;
        let ptr = SendPtr(self.rhs.as_mut_ptr());
        let stride = nx * ny;
        let mc = self.mc;
        let (lam_x, lam_y, bz, a) = (&self.lam_x, &self.lam_y, &self.bz, self.a);
        let (z_periodic, singular) = (self.z_periodic, self.singular);
        self.z.par_iter_mut().enumerate().for_each(|(g, s)| {
            // Capture the whole Send wrapper, not its raw-pointer field.
            #[allow(clippy::redundant_locals)]
            let ptr = ptr;
            for m in g * mc..((g + 1) * mc).min(nx) {
                // Rows (k, m) for k = 0..nz, distinct from every other m's. The singular mode
                // (0, 0) is solved on its own.
                let j0 = if singular && m == 0 { 1 } else { 0 };
                let len = ny - j0;
                for j in 0..ny {
                    s.lam[j] = lam_x[m] + lam_y[j] + shift;
                }
                // SAFETY: rows (k, m), k = 0..nz, columns j0..ny, belong to this worker only
                // (workers own disjoint ranges of m), and lie inside `rhs`.
                let rows = tridiag::Rows {
                    ptr: unsafe { ptr.0.add(m * ny + j0) },
                    stride,
                    nz,
                };
                if len > 0 {
                    if z_periodic && nz == 1 {
                        let row = unsafe { std::slice::from_raw_parts_mut(rows.ptr, len) };
                        for (v, l) in row.iter_mut().zip(&s.lam[j0..]) {
                            *v /= l;
                        }
                    } else if z_periodic {
                        unsafe { tridiag::cyclic_rows(rows, &s.lam[j0..], a, &mut s.cp, &mut s.q) };
                    } else {
                        unsafe { tridiag::thomas_rows(rows, &s.lam[j0..], bz, a, &mut s.cp) };
                    }
                }
                if j0 == 1 {
                    // Gather the column of mode (0, 0), solve it pinned, scatter it back.
                    let base = ptr.0;
                    let (d, rest) = s.cp.split_at_mut(nz);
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
}

#[cfg(test)]
mod tests;
