//! The spreading's schedule over z-slabs: a few chains of consecutive slabs that run in
//! parallel, each slab of a chain after the one before it, with one slab (the *cut*) between
//! chains that runs once both its neighbours have been spread.
//!
//! A marker's stencils reach at most 2 cells beyond its slab (2 below, 1 above: a face's index
//! is that of the cell below it; slabs of `SLAB` = 4 cells), and the spreading writes the grid
//! points of its stencils in place. Two slabs may therefore run at once only when at least one
//! whole slab lies between them (a grid point receives from two consecutive slabs at most,
//! and from three only across a periodic seam whose last slab is short, whose two last slabs
//! are one cut spread by one task). The chains keep that: slab group k is slabs
//! `bounds[k]..bounds[k + 1]`; its *block* (all of it but the last `cut[k]` slabs) is spread in
//! order by one task; its cut (those last slabs: one, or along a periodic z whose last slab is
//! short, the two last slabs of the grid, at least 5 cells) separates the block from the next
//! group's block, and it is spread after the block's last slab and the next block's first one,
//! by whichever of the two tasks gets there second. So every grid point receives its
//! contributions in one order fixed by the plan (within a block in slab order; a block's slab,
//! then the cut beside it), on any number of threads, and the groups are chosen by the
//! markers' counts alone (not the threads), balanced: the same bits on one thread or many.
//!
//! In place of three colours of slabs, one after the other with the slabs of a colour in
//! parallel (docs/ibm.md): the thesis case's 17 slabs of markers, 4,400 to 9,500 markers
//! each, gave two threads colours of 5 or 6 unequal slabs, and the colours' wall time was
//! 1.21 times the slabs' summed time over two.

use std::sync::atomic::{AtomicU8, Ordering};

/// Groups (chains) the spreading is split into, at most: the tasks in parallel. Not the
/// thread count (the plan, hence the bits, must not depend on it); four equal tasks keep two
/// threads busy and leave four threads as many.
pub const CHAINS: usize = 4;

/// The plan: which slabs each chain spreads, and the cuts between chains.
#[derive(Debug)]
pub struct Chains {
    /// Group k holds slabs `bounds[k]..bounds[k + 1]`.
    bounds: Vec<usize>,
    /// Group k's last `cut[k]` slabs are its cut (0: none, the last group between walls).
    cut: Vec<usize>,
    /// Per cut: how many of its two neighbours have been spread in the current pass.
    arrived: Vec<AtomicU8>,
    /// Whether z is periodic: then the last group's cut separates it from the first group
    /// across the seam.
    periodic: bool,
    /// The cells of the last slab (`SLAB` but where the grid's cells are not a multiple of it).
    last_cells: usize,
}

impl Chains {
    /// Room for a plan of the slabs of `cells` z cells (no allocation when it is rebuilt).
    pub fn new(cells: usize, periodic: bool) -> Chains {
        let n = cells.div_ceil(SLAB_CELLS);
        let mut c = Chains {
            bounds: Vec::with_capacity(CHAINS + 1),
            cut: Vec::with_capacity(CHAINS),
            arrived: (0..CHAINS).map(|_| AtomicU8::new(0)).collect(),
            periodic,
            last_cells: cells - SLAB_CELLS * (n - 1),
        };
        c.plan(&vec![0; n + 1]);
        c
    }

    /// Plans the chains for the slabs' marker counts, `starts` their starts in sweep order
    /// (slab s holds `starts[s]..starts[s + 1]`).
    pub fn plan(&mut self, starts: &[usize]) {
        let n = starts.len() - 1;
        self.bounds.clear();
        self.cut.clear();
        // Along a periodic z the last group's cut is the seam's: the last slab, or the last
        // two where the last is short (so that the cut is at least 4 cells thick).
        let seam = if !self.periodic {
            0
        } else if self.last_cells >= SLAB_CELLS {
            1
        } else {
            2
        };
        // Each group needs one slab of block, and its cut; the last group between walls has
        // no cut.
        let need = |groups: usize| {
            if self.periodic {
                groups * 2 + (seam - 1)
            } else {
                groups * 2 - 1
            }
        };
        let groups = (1..=CHAINS).rev().find(|&g| need(g) <= n);
        let Some(groups) = groups else {
            // Too few slabs to separate any two (a periodic z of 7 cells or fewer): one
            // task, every slab in order.
            self.bounds.extend([0, n]);
            self.cut.push(0);
            return;
        };
        // Group k ends where the markers before it come nearest k / groups of them, with
        // room left for the groups after it.
        let total = starts[n] - starts[0];
        self.bounds.push(0);
        for k in 1..groups {
            let lo = self.bounds[k - 1] + 2;
            // Groups k.. need need(groups - k) slabs after this bound.
            let hi = n - need(groups - k);
            let goal = starts[0] as f64 + total as f64 * k as f64 / groups as f64;
            let mut b = lo;
            while b < hi && ((starts[b + 1] as f64 - goal).abs() <= (starts[b] as f64 - goal).abs())
            {
                b += 1;
            }
            self.bounds.push(b);
            self.cut.push(1);
        }
        self.bounds.push(n);
        self.cut.push(seam);
    }

    /// The groups: slab ranges, each with its cut's length.
    #[cfg(test)]
    pub fn groups(&self) -> impl Iterator<Item = (std::ops::Range<usize>, usize)> + '_ {
        self.bounds
            .windows(2)
            .zip(&self.cut)
            .map(|(b, &c)| (b[0]..b[1], c))
    }

    /// Spreads every slab once (`slab(s)`), chains in parallel where `parallel`, in the plan's
    /// order: the same sequence for every grid point either way.
    pub fn run(&self, parallel: bool, slab: &(impl Fn(usize) + Sync)) {
        for a in &self.arrived {
            a.store(0, Ordering::Relaxed);
        }
        let groups = self.cut.len();
        let task = |k: usize| {
            let (start, end) = (self.bounds[k], self.bounds[k + 1] - self.cut[k]);
            // The cut before this block: the previous group's (across the seam, the last's).
            let before = match k {
                0 if self.periodic && self.cut[groups - 1] > 0 => Some(groups - 1),
                0 => None,
                _ => Some(k - 1),
            };
            for s in start..end {
                slab(s);
                if s == start
                    && let Some(c) = before
                {
                    self.arrive(c, slab);
                }
            }
            if self.cut[k] > 0 {
                self.arrive(k, slab);
            }
        };
        if parallel && groups > 1 {
            use rayon::prelude::*;
            (0..groups).into_par_iter().with_max_len(1).for_each(task);
        } else {
            (0..groups).for_each(task);
        }
    }

    /// The slabs in the order one thread spreads them.
    #[cfg(test)]
    pub fn order(&self) -> Vec<usize> {
        let seen = std::sync::Mutex::new(Vec::new());
        self.run(false, &|s| seen.lock().unwrap().push(s));
        seen.into_inner().unwrap()
    }

    /// Whether slabs `a` and `b` are spread one after the other in every run (on any
    /// threads): the same block; or one in a cut and the other in the block before it or the
    /// first slab of the block after it; or the same cut.
    #[cfg(test)]
    pub fn ordered(&self, a: usize, b: usize) -> bool {
        // (group, whether in its cut) of a slab
        let unit = |s: usize| {
            let k = self
                .bounds
                .windows(2)
                .position(|w| w[0] <= s && s < w[1])
                .unwrap();
            (k, s >= self.bounds[k + 1] - self.cut[k])
        };
        let groups = self.cut.len();
        let cut_then = |(k, _): (usize, bool), s: usize| {
            let (j, in_cut) = unit(s);
            let next = (k + 1) % groups;
            !in_cut
                && (j == k || (j == next && s == self.bounds[next] && (next > k || self.periodic)))
        };
        match (unit(a), unit(b)) {
            (x, y) if x == y => true,
            (x @ (_, true), (_, false)) => cut_then(x, b),
            ((_, false), y @ (_, true)) => cut_then(y, a),
            _ => false,
        }
    }

    /// One of cut `c`'s two neighbours is spread; the second spreads the cut.
    fn arrive(&self, c: usize, slab: &impl Fn(usize)) {
        // AcqRel: the second sees the grid points the first wrote.
        if self.arrived[c].fetch_add(1, Ordering::AcqRel) == 1 {
            let end = self.bounds[c + 1];
            for s in end - self.cut[c]..end {
                slab(s);
            }
        }
    }
}

/// z cells per slab (`SLAB` of the forcing).
const SLAB_CELLS: usize = super::SLAB;

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// Every slab is spread exactly once, on one thread and many; the groups tile the slabs;
    /// each group's block has a slab; the cuts are one slab (the seam's one or two); the
    /// groups are as equal in markers as the slabs allow.
    #[test]
    fn every_slab_is_spread_once_in_balanced_chains() {
        for periodic in [false, true] {
            for n in 1usize..40 {
                for last in [1, 3, SLAB_CELLS] {
                    // Counts as uneven as the thesis case's, zero above a third of the slabs.
                    let starts: Vec<usize> = (0..=n)
                        .scan(0, |acc, s| {
                            let v = *acc;
                            *acc += if s < n.div_ceil(3) + 1 {
                                4000 + (s * 2711) % 5000
                            } else {
                                0
                            };
                            Some(v)
                        })
                        .collect();
                    let mut c = Chains::new(SLAB_CELLS * (n - 1) + last, periodic);
                    c.plan(&starts);
                    let mut seq = c.order();
                    let par = Mutex::new(Vec::new());
                    c.run(true, &|s| par.lock().unwrap().push(s));
                    let mut par = par.into_inner().unwrap();
                    seq.sort_unstable();
                    par.sort_unstable();
                    assert_eq!(seq, (0..n).collect::<Vec<_>>(), "n {n} periodic {periodic}");
                    assert_eq!(par, seq, "n {n} periodic {periodic} in parallel");
                    let groups: Vec<_> = c.groups().collect();
                    assert_eq!(groups[0].0.start, 0);
                    assert_eq!(groups.last().unwrap().0.end, n);
                    for (k, (r, cut)) in groups.iter().enumerate() {
                        assert!(r.len() > *cut, "n {n}: group {k} {r:?} has no block");
                        let last_group = k + 1 == groups.len();
                        let want = match (last_group, periodic) {
                            (true, false) => 0,
                            (true, true) => {
                                let seam = 1 + (last < SLAB_CELLS) as usize;
                                if n < 1 + seam { 0 } else { seam }
                            }
                            _ => 1,
                        };
                        assert_eq!(*cut, want, "n {n} periodic {periodic}: group {k}");
                    }
                    if n >= 16 {
                        assert_eq!(groups.len(), CHAINS, "n {n}");
                        // Balanced to a slab: each group within 9,000 markers of a quarter.
                        let quarter = starts[n] as f64 / CHAINS as f64;
                        for (r, _) in &groups {
                            let m = (starts[r.end] - starts[r.start]) as f64;
                            assert!((m - quarter).abs() < 9000.0, "n {n}: {m} against {quarter}");
                        }
                    }
                }
            }
        }
    }
}
