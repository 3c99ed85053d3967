//! Per-line transforms that diagonalise the 1D second difference (see `eigenvalues`).
//!
//! Forward then inverse multiplies a line by [`LineTransform::norm`]; the solver folds that
//! factor into the right-hand side.

use super::eigenvalues::Pair;
use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustdct::{DctPlanner, Dst1, TransformType2And3, TransformType4};
use std::sync::Arc;

enum Plan {
    Identity,
    Fft(Arc<dyn RealToComplex<f64>>, Arc<dyn ComplexToReal<f64>>),
    T23(Arc<dyn TransformType2And3<f64>>, bool),
    T4(Arc<dyn TransformType4<f64>>, bool),
    /// Its own inverse.
    S1(Arc<dyn Dst1<f64>>),
}

/// A forward / inverse transform pair of one axis.
pub struct LineTransform {
    n: usize,
    plan: Plan,
}

/// Scratch of one line transform (one per worker chunk, built at set-up).
pub struct LineScratch {
    real: Vec<f64>,
    cplx: Vec<Complex<f64>>,
    cscr: Vec<Complex<f64>>,
    rscr: Vec<f64>,
}

impl LineTransform {
    /// The transform of an axis of `n` cells with the pressure pair `pair`.
    pub fn new(pair: Pair, n: usize) -> LineTransform {
        let plan = if n == 1 && pair == Pair::PP {
            Plan::Identity
        } else {
            match pair {
                Pair::PP => {
                    let mut p = RealFftPlanner::<f64>::new();
                    Plan::Fft(p.plan_fft_forward(n), p.plan_fft_inverse(n))
                }
                Pair::NN => Plan::T23(DctPlanner::new().plan_dct2(n), true),
                Pair::DD => Plan::T23(DctPlanner::new().plan_dst2(n), false),
                Pair::ND => Plan::T4(DctPlanner::new().plan_dct4(n), true),
                Pair::DN => Plan::T4(DctPlanner::new().plan_dst4(n), false),
                Pair::DDf => Plan::S1(DctPlanner::new().plan_dst1(n)),
            }
        };
        LineTransform { n, plan }
    }

    /// Forward then inverse multiplies by this.
    pub fn norm(&self) -> f64 {
        match self.plan {
            Plan::Identity => 1.0,
            Plan::Fft(..) => self.n as f64,
            Plan::S1(_) => (self.n + 1) as f64 / 2.0,
            _ => self.n as f64 / 2.0,
        }
    }

    /// Whether the transform does nothing (a periodic axis of one cell).
    pub fn is_identity(&self) -> bool {
        matches!(self.plan, Plan::Identity)
    }

    /// Scratch for this transform.
    pub fn scratch(&self) -> LineScratch {
        let (c, cs, rs) = match &self.plan {
            Plan::Identity => (0, 0, 0),
            Plan::Fft(f, i) => (
                self.n / 2 + 1,
                f.get_scratch_len().max(i.get_scratch_len()),
                0,
            ),
            Plan::T23(t, _) => (0, 0, t.get_scratch_len()),
            Plan::T4(t, _) => (0, 0, t.get_scratch_len()),
            Plan::S1(t) => (0, 0, t.get_scratch_len()),
        };
        LineScratch {
            real: vec![0.0; self.n],
            cplx: vec![Complex::new(0.0, 0.0); c],
            cscr: vec![Complex::new(0.0, 0.0); cs],
            rscr: vec![0.0; rs],
        }
    }

    /// Forward transform of one line, in place.
    #[inline]
    pub fn forward(&self, line: &mut [f64], s: &mut LineScratch) {
        match &self.plan {
            Plan::Identity => {}
            Plan::Fft(f, _) => {
                s.real.copy_from_slice(line);
                f.process_with_scratch(&mut s.real, &mut s.cplx, &mut s.cscr)
                    .expect("fft sizes set at set-up");
                pack(&s.cplx, line);
            }
            Plan::T23(t, cos) => {
                if *cos {
                    t.process_dct2_with_scratch(line, &mut s.rscr)
                } else {
                    t.process_dst2_with_scratch(line, &mut s.rscr)
                }
            }
            Plan::T4(t, cos) => {
                if *cos {
                    t.process_dct4_with_scratch(line, &mut s.rscr)
                } else {
                    t.process_dst4_with_scratch(line, &mut s.rscr)
                }
            }
            Plan::S1(t) => t.process_dst1_with_scratch(line, &mut s.rscr),
        }
    }

    /// Inverse transform of one line, in place (unnormalised: see [`Self::norm`]).
    #[inline]
    pub fn inverse(&self, line: &mut [f64], s: &mut LineScratch) {
        match &self.plan {
            Plan::Identity => {}
            Plan::Fft(_, i) => {
                unpack(line, &mut s.cplx);
                // The imaginary parts of bins 0 (and n/2) are exactly 0 by construction, so
                // the only error realfft can report (non-zero values there) cannot happen.
                let _ = i.process_with_scratch(&mut s.cplx, line, &mut s.cscr);
            }
            Plan::T23(t, cos) => {
                if *cos {
                    t.process_dct3_with_scratch(line, &mut s.rscr)
                } else {
                    t.process_dst3_with_scratch(line, &mut s.rscr)
                }
            }
            Plan::T4(t, cos) => {
                if *cos {
                    t.process_dct4_with_scratch(line, &mut s.rscr)
                } else {
                    t.process_dst4_with_scratch(line, &mut s.rscr)
                }
            }
            Plan::S1(t) => t.process_dst1_with_scratch(line, &mut s.rscr),
        }
    }
}

impl LineTransform {
    /// Forward transform of `line` (destroyed), coefficient m written to `out[m * stride]`.
    #[inline]
    pub fn forward_scatter(
        &self,
        line: &mut [f64],
        out: &mut [f64],
        stride: usize,
        s: &mut LineScratch,
    ) {
        let n = self.n;
        match &self.plan {
            Plan::Fft(f, _) => {
                f.process_with_scratch(line, &mut s.cplx, &mut s.cscr)
                    .expect("fft sizes set at set-up");
                let c = &s.cplx;
                out[0] = c[0].re;
                for k in 1..n.div_ceil(2) {
                    out[(2 * k - 1) * stride] = c[k].re;
                    out[2 * k * stride] = c[k].im;
                }
                if n.is_multiple_of(2) {
                    out[(n - 1) * stride] = c[n / 2].re;
                }
            }
            _ => {
                self.forward(line, s);
                for m in 0..n {
                    out[m * stride] = line[m];
                }
            }
        }
    }

    /// Inverse transform of the coefficients `src[m * stride]` into `line`.
    #[inline]
    pub fn inverse_gather(
        &self,
        src: &[f64],
        stride: usize,
        line: &mut [f64],
        s: &mut LineScratch,
    ) {
        let n = self.n;
        match &self.plan {
            Plan::Fft(_, i) => {
                let c = &mut s.cplx;
                c[0] = Complex::new(src[0], 0.0);
                for k in 1..n.div_ceil(2) {
                    c[k] = Complex::new(src[(2 * k - 1) * stride], src[2 * k * stride]);
                }
                if n.is_multiple_of(2) {
                    c[n / 2] = Complex::new(src[(n - 1) * stride], 0.0);
                }
                let _ = i.process_with_scratch(c, line, &mut s.cscr);
            }
            _ => {
                for m in 0..n {
                    line[m] = src[m * stride];
                }
                self.inverse(line, s);
            }
        }
    }
}

/// Half-complex packing: `[r0, r1, i1, r2, i2, .., (r_{n/2} if n even)]`.
#[inline]
fn pack(c: &[Complex<f64>], line: &mut [f64]) {
    let n = line.len();
    line[0] = c[0].re;
    for k in 1..n.div_ceil(2) {
        line[2 * k - 1] = c[k].re;
        line[2 * k] = c[k].im;
    }
    if n.is_multiple_of(2) {
        line[n - 1] = c[n / 2].re;
    }
}

#[inline]
fn unpack(line: &[f64], c: &mut [Complex<f64>]) {
    let n = line.len();
    c[0] = Complex::new(line[0], 0.0);
    for k in 1..n.div_ceil(2) {
        c[k] = Complex::new(line[2 * k - 1], line[2 * k]);
    }
    if n.is_multiple_of(2) {
        c[n / 2] = Complex::new(line[n - 1], 0.0);
    }
}
