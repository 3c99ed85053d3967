//! Bond storage: per-offset constants and the chunked intact-state layout.
//!
//! Particles are grouped into chunks of [`CHUNK`] consecutive compact indices (a fixed size,
//! independent of the thread count). Inside a chunk the bond state is offset-major:
//! `intact[chunk · CHUNK · n_off + o · CHUNK + local]`, one byte per bond (0 broken or absent,
//! 1 intact, 3 intact and unbreakable: a bond of a ghost layer, the clamps' no-fail zone), so that one offset's bonds of consecutive particles are contiguous.

use crate::lattice::Lattice;

/// Particles per chunk.
pub const CHUNK: usize = 1024;

/// Constants of one stencil offset, folded for the kernel.
#[derive(Debug, Clone, Copy)]
pub struct BondConst {
    /// Padded-index distance to the neighbour.
    pub delta: isize,
    /// ξ.
    pub xi: [f64; 3],
    /// |ξ|.
    pub len: f64,
    /// 1 / |ξ|.
    pub inv_len: f64,
    /// Γ dV.
    pub gamma_dv: f64,
    /// (|ξ| (1 + s0))², the squared length beyond which the bond breaks.
    pub break_len2: f64,
    /// n_d² = (ξ_d / |ξ|)², the squared direction cosines (the surface corrections' and the
    /// LPS dilatation weights' direction terms).
    pub dir2: [f64; 3],
}

/// The inverse (Σ_d n_d² / G_d²)^(1/2) of a bond's factor in the energy-method surface
/// corrections, with G_d = (S_d,p + S_d,q) / 2 the mean of the per-direction factors `s`
/// (padded) of the bond's two ends p and q (Madenci & Oterkus 2014, sec. 4.2).
pub(crate) fn inverse_factor(b: &BondConst, s: &[Vec<f64>; 3], p: usize, q: usize) -> f64 {
    (0..3)
        .map(|d| b.dir2[d] / (0.5 * (s[d][p] + s[d][q])).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// A run of consecutive particles inside one chunk.
#[derive(Debug, Clone, Copy)]
pub struct Piece {
    /// Padded index of the first particle.
    pub pad: usize,
    /// Index of the first particle inside its chunk.
    pub local: usize,
    /// Number of particles.
    pub len: usize,
}

/// The segments of the lattice cut at chunk boundaries.
#[derive(Debug, Clone)]
pub struct Layout {
    /// Pieces of all chunks, chunk after chunk.
    pub pieces: Vec<Piece>,
    /// `pieces[piece_start[c]..piece_start[c + 1]]` are chunk c's.
    pub piece_start: Vec<usize>,
    /// Number of chunks.
    pub n_chunks: usize,
    /// Number of stencil offsets.
    pub n_off: usize,
}

impl Layout {
    /// Cuts the lattice's segments into chunk pieces.
    pub fn new(lat: &Lattice, n_off: usize) -> Layout {
        let n_chunks = lat.len().div_ceil(CHUNK);
        let mut pieces = Vec::new();
        let mut piece_start = vec![0];
        let mut seg = 0;
        let mut done = 0; // particles of segment `seg` already placed
        for ch in 0..n_chunks {
            let end = ((ch + 1) * CHUNK).min(lat.len());
            while seg < lat.segments.len() {
                let s = lat.segments[seg];
                let a = s.start + done;
                if a >= end {
                    break;
                }
                let b = (s.start + s.len).min(end);
                pieces.push(Piece {
                    pad: s.pad_start + done,
                    local: a - ch * CHUNK,
                    len: b - a,
                });
                if b == s.start + s.len {
                    seg += 1;
                    done = 0;
                } else {
                    done = b - s.start;
                }
            }
            piece_start.push(pieces.len());
        }
        Layout {
            pieces,
            piece_start,
            n_chunks,
            n_off,
        }
    }

    /// The pieces of chunk `c`.
    pub fn chunk_pieces(&self, c: usize) -> &[Piece] {
        &self.pieces[self.piece_start[c]..self.piece_start[c + 1]]
    }

    /// Length of the intact array.
    pub fn state_len(&self) -> usize {
        self.n_chunks * CHUNK * self.n_off
    }

    /// Index of bond (particle `c`, offset `o`) in the intact array.
    #[inline]
    pub fn state_index(&self, c: usize, o: usize) -> usize {
        (c / CHUNK) * CHUNK * self.n_off + o * CHUNK + c % CHUNK
    }
}
