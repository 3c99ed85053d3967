//! Tridiagonal solves along z, one per (kx, ky) mode, vectorised over a row of modes
//! (CaNS `solver.f90`'s `gaussel` and `gaussel_periodic`).
//!
//! Row k of mode i: `a x_{k-1} + (bz_k + lam_i) x_k + a x_{k+1} = d_k` with `a = 1 / dz^2`,
//! `bz_k = -2 a` corrected at the two ends for the pressure conditions: `+a` (Neumann), `-a`
//! (Dirichlet). Periodic z couples `x_{-1} = x_{n-1}`, solved by Sherman-Morrison.

/// `nz` rows of `m` values, row k at `ptr + k * stride`: the z column of a row of modes inside
/// the spectral buffer, whose other rows belong to other workers.
#[derive(Clone, Copy)]
pub(crate) struct Rows {
    /// First value of row 0.
    pub ptr: *mut f64,
    /// Distance between rows.
    pub stride: usize,
    /// Rows.
    pub nz: usize,
}

impl Rows {
    /// Row k as a slice of `m` values.
    ///
    /// # Safety
    /// The rows must lie in one live allocation, not overlap each other, and be accessed by
    /// nobody else while the returned slice lives; no two live slices of the same row.
    #[inline(always)]
    unsafe fn row<'a>(self, k: usize, m: usize) -> &'a mut [f64] {
        debug_assert!(k < self.nz);
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(k * self.stride), m) }
    }
}

/// Non-periodic z: Thomas algorithm on the rows, in place. `cp` is scratch of `nz * m`.
///
/// # Safety
/// See [`Rows::row`]: the caller owns every row exclusively for the call.
pub(crate) unsafe fn thomas_rows(rows: Rows, lam: &[f64], bz: &[f64], a: f64, cp: &mut [f64]) {
    let nz = rows.nz;
    let m = lam.len();
    unsafe {
        let d0 = rows.row(0, m);
        let c0 = &mut cp[..m];
        for i in 0..m {
            let inv = 1.0 / (bz[0] + lam[i]);
            c0[i] = a * inv;
            d0[i] *= inv;
        }
        for k in 1..nz {
            let dprev = &*rows.row(k - 1, m);
            let dk = rows.row(k, m);
            let (cpp, cpk) = cp.split_at_mut(k * m);
            let cpp = &cpp[(k - 1) * m..];
            let cpk = &mut cpk[..m];
            let b = bz[k];
            for i in 0..m {
                let inv = 1.0 / (b + lam[i] - a * cpp[i]);
                cpk[i] = a * inv;
                dk[i] = (dk[i] - a * dprev[i]) * inv;
            }
        }
        for k in (0..nz.saturating_sub(1)).rev() {
            let dn = &*rows.row(k + 1, m);
            let dk = rows.row(k, m);
            let cpk = &cp[k * m..(k + 1) * m];
            for i in 0..m {
                dk[i] -= cpk[i] * dn[i];
            }
        }
    }
}

/// Periodic z: cyclic tridiagonal by Sherman-Morrison (`bz = -2a` everywhere), `nz >= 2`.
/// `cp` and `q` are scratch of `nz * m` each.
///
/// # Safety
/// See [`Rows::row`].
pub(crate) unsafe fn cyclic_rows(rows: Rows, lam: &[f64], a: f64, cp: &mut [f64], q: &mut [f64]) {
    let nz = rows.nz;
    let m = lam.len();
    debug_assert!(nz >= 2);
    let b0 = -2.0 * a;
    // A = T' + u v^T with T' = T except b'_0 = b - g, b'_{n-1} = b - a^2 / g, g = -b,
    // u = (g, 0, .., 0, a), v = (1, 0, .., 0, a / g). Solve T' y = d and T' q = u, then
    // x = y - (v.y) / (1 + v.q) q.
    unsafe {
        let d0 = rows.row(0, m);
        for i in 0..m {
            let b = b0 + lam[i];
            let inv = 1.0 / (2.0 * b);
            cp[i] = a * inv;
            d0[i] *= inv;
            q[i] = -b * inv;
        }
        for k in 1..nz {
            let dprev = &*rows.row(k - 1, m);
            let dk = rows.row(k, m);
            let last = k == nz - 1;
            let uk = if last { a } else { 0.0 };
            for i in 0..m {
                let b = b0 + lam[i];
                let bk = if last { b + a * a / b } else { b };
                let inv = 1.0 / (bk - a * cp[(k - 1) * m + i]);
                cp[k * m + i] = a * inv;
                dk[i] = (dk[i] - a * dprev[i]) * inv;
                q[k * m + i] = (uk - a * q[(k - 1) * m + i]) * inv;
            }
        }
        for k in (0..nz - 1).rev() {
            let dn = &*rows.row(k + 1, m);
            let dk = rows.row(k, m);
            for i in 0..m {
                let c = cp[k * m + i];
                dk[i] -= c * dn[i];
                q[k * m + i] -= c * q[(k + 1) * m + i];
            }
        }
        let (d0, dl) = (&*rows.row(0, m), &*rows.row(nz - 1, m));
        // Reuse cp's first row for the per-mode factor.
        for i in 0..m {
            let b = b0 + lam[i];
            let w = -a / b;
            let num = d0[i] + w * dl[i];
            let den = 1.0 + q[i] + w * q[(nz - 1) * m + i];
            cp[i] = num / den;
        }
        for k in 0..nz {
            let dk = rows.row(k, m);
            for i in 0..m {
                dk[i] -= cp[i] * q[k * m + i];
            }
        }
    }
}

/// The singular mode (lam = 0 with Neumann-Neumann or periodic z): pins x_0 = 0 and solves
/// rows 1..nz with the first equation dropped (it is implied by a zero-mean right-hand side).
/// `cp` is scratch of `nz`.
pub fn singular_column(d: &mut [f64], bz: &[f64], a: f64, periodic: bool, cp: &mut [f64]) {
    let nz = d.len();
    d[0] = 0.0;
    // Rows 1..nz-1: a x_{k-1} + b_k x_k + a x_{k+1} = d_k with x_0 = 0 (and x_nz = x_0 = 0
    // when periodic).
    for k in 1..nz {
        let b = if periodic { -2.0 * a } else { bz[k] };
        let (den, prev) = if k > 1 {
            (b - a * cp[k - 1], d[k - 1])
        } else {
            (b, 0.0)
        };
        let inv = 1.0 / den;
        cp[k] = a * inv;
        d[k] = (d[k] - a * prev) * inv;
    }
    for k in (1..nz.saturating_sub(1)).rev() {
        d[k] -= cp[k] * d[k + 1];
    }
}
