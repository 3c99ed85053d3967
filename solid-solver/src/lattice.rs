//! The cubic lattice of material particles: sites, the padded 3D index and contiguous rows.
//!
//! Particles sit on sites `X0 = origin + (i + 1/2, j + 1/2, k + 1/2) Δs`. They are numbered in
//! (k, j, i) order, so that each run of occupied sites along x (a [`Segment`]) is contiguous
//! both in the compact numbering and in a padded 3D array. A family is then a fixed list of
//! lattice offsets (a stencil) and the force kernel's inner loop runs over contiguous particles
//! for one offset.

/// A run of consecutive occupied sites along x.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    /// Padded index of the first site.
    pub pad_start: usize,
    /// Compact index of the first particle.
    pub start: usize,
    /// Number of particles.
    pub len: usize,
}

/// The occupied sites of a bounding box, with a padded index for stencil access.
#[derive(Debug, Clone)]
pub struct Lattice {
    /// Δs.
    pub spacing: f64,
    /// Lattice origin.
    pub origin: [f64; 3],
    /// Site index of the bounding box's first site.
    pub lo: [i64; 3],
    /// Bounding box extent in sites.
    pub n: [usize; 3],
    /// Padding width in sites (the largest stencil component).
    pub pad: usize,
    /// Padded extents `n + 2 pad`.
    pub padded: [usize; 3],
    /// Site index of each particle.
    pub sites: Vec<[i64; 3]>,
    /// Padded index of each particle.
    pub pad_of: Vec<usize>,
    /// Rows of consecutive particles.
    pub segments: Vec<Segment>,
}

impl Lattice {
    /// Builds the lattice from an occupancy mask over the box `lo .. lo + n` (x fastest).
    #[track_caller]
    pub fn from_mask(
        spacing: f64,
        origin: [f64; 3],
        lo: [i64; 3],
        n: [usize; 3],
        mask: &[bool],
        pad: usize,
    ) -> Lattice {
        assert_eq!(mask.len(), n[0] * n[1] * n[2], "mask size");
        let padded = [n[0] + 2 * pad, n[1] + 2 * pad, n[2] + 2 * pad];
        let mut sites = Vec::new();
        let mut pad_of = Vec::new();
        let mut segments = Vec::new();
        for k in 0..n[2] {
            for j in 0..n[1] {
                let row = (k * n[1] + j) * n[0];
                let prow = ((k + pad) * padded[1] + (j + pad)) * padded[0] + pad;
                let mut i = 0;
                while i < n[0] {
                    if !mask[row + i] {
                        i += 1;
                        continue;
                    }
                    let s = i;
                    while i < n[0] && mask[row + i] {
                        sites.push([lo[0] + i as i64, lo[1] + j as i64, lo[2] + k as i64]);
                        pad_of.push(prow + i);
                        i += 1;
                    }
                    segments.push(Segment {
                        pad_start: prow + s,
                        start: sites.len() - (i - s),
                        len: i - s,
                    });
                }
            }
        }
        Lattice {
            spacing,
            origin,
            lo,
            n,
            pad,
            padded,
            sites,
            pad_of,
            segments,
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.sites.len()
    }

    /// True when there is no particle.
    pub fn is_empty(&self) -> bool {
        self.sites.is_empty()
    }

    /// The first particle of each z-slab of `max(pad, 1)` planes (the half-stencil kernels'
    /// cut: a slab's pairs reach only the next one), and one past the last particle at the
    /// end: slab s holds particles `first[s]..first[s + 1]` (particles are in lattice order,
    /// z outermost; an empty slab starts where the next one does).
    pub fn z_slab_starts(&self) -> Vec<usize> {
        let (reach, plane) = (self.pad.max(1), self.padded[0] * self.padded[1]);
        let n_slabs = self.n[2].div_ceil(reach);
        let mut first = Vec::with_capacity(n_slabs + 1);
        let mut at = 0;
        for s in 0..n_slabs {
            first.push(at);
            let k_end = (s + 1) * reach;
            while at < self.len() && self.pad_of[at] / plane - self.pad < k_end {
                at += 1;
            }
        }
        first.push(self.len());
        first
    }

    /// Number of padded sites.
    pub fn padded_len(&self) -> usize {
        self.padded[0] * self.padded[1] * self.padded[2]
    }

    /// Padded-index distance of a lattice offset.
    pub fn delta(&self, d: [i32; 3]) -> isize {
        let [px, py, _] = self.padded;
        d[0] as isize + (d[1] as isize + d[2] as isize * py as isize) * px as isize
    }

    /// Reference position X0 of site `s`: origin + (s + 1/2) Δs.
    pub fn position(&self, s: [i64; 3]) -> [f64; 3] {
        std::array::from_fn(|d| self.origin[d] + (s[d] as f64 + 0.5) * self.spacing)
    }

    /// Padded index of a site, if inside the padded box.
    pub fn padded_index(&self, s: [i64; 3]) -> Option<usize> {
        let mut q = [0usize; 3];
        for d in 0..3 {
            let v = s[d] - self.lo[d] + self.pad as i64;
            if v < 0 || v >= self.padded[d] as i64 {
                return None;
            }
            q[d] = v as usize;
        }
        Some((q[2] * self.padded[1] + q[1]) * self.padded[0] + q[0])
    }

    /// Map padded index -> compact index (`u32::MAX` where no particle).
    pub fn occupancy(&self) -> Vec<u32> {
        let mut occ = vec![u32::MAX; self.padded_len()];
        for (c, &p) in self.pad_of.iter().enumerate() {
            occ[p] = c as u32;
        }
        occ
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_are_contiguous_rows() {
        // 4 x 2 x 1 with a hole at i = 1 of the first row.
        let mask = [true, false, true, true, true, true, true, true];
        let l = Lattice::from_mask(1.0, [0.0; 3], [0, 0, 0], [4, 2, 1], &mask, 2);
        assert_eq!(l.len(), 7);
        assert_eq!(l.segments.len(), 3);
        assert_eq!(
            l.segments[1],
            Segment {
                pad_start: l.pad_of[1],
                start: 1,
                len: 2
            }
        );
        for s in &l.segments {
            for i in 0..s.len {
                assert_eq!(l.pad_of[s.start + i], s.pad_start + i);
            }
        }
        assert_eq!(l.padded_index(l.sites[3]), Some(l.pad_of[3]));
        let d = l.delta([1, 1, 0]);
        assert_eq!(l.pad_of[0] as isize + d, l.pad_of[4] as isize);
    }
}
