//! Short-range contact (Macek & Silling 2007) between particles not joined by an intact bond,
//! found with a hashed cell list of cell size r_c:
//!
//! C_h = Σ_l max(k_c ((r_c/|ζ_hl|)^{n_c} − 1), 0) dV (X_h − X_l)/|X_h − X_l|,  k_c = 15 c0, r_c = Δs.
//!
//! The scratch is built at set-up; a step allocates nothing. Each particle gathers over the
//! buckets of its 27 neighbour cells in a fixed order, so the sum does not depend on threads.

use crate::bond::CHUNK;
use crate::solid::Solid;
use rayon::prelude::*;

/// Cell-list scratch.
#[derive(Debug, Clone)]
pub struct CellList {
    /// Bucket of each particle.
    bucket: Vec<u32>,
    /// Particles sorted by bucket (stable: by index inside a bucket).
    order: Vec<u32>,
    /// `order[start[b]..start[b + 1]]` are bucket b's.
    start: Vec<u32>,
    /// Fill cursor of the counting sort.
    cursor: Vec<u32>,
    /// Current positions.
    x: Vec<[f64; 3]>,
    /// Contact force densities.
    f: [Vec<f64>; 3],
    /// The stencil offset of each lattice difference d in [-reach, reach]³ (u16::MAX where
    /// none): the bond of a candidate pair is found in constant time, not by a scan of the
    /// whole stencil.
    offset_of: Vec<u16>,
    /// The largest |d_k| of the stencil.
    reach: i32,
}

/// The index of the lattice difference `d` in an offset table of reach `r`, if inside it.
fn table_index(d: [i32; 3], r: i32) -> Option<usize> {
    if d.iter().any(|&x| x.abs() > r) {
        return None;
    }
    let w = (2 * r + 1) as usize;
    let [x, y, z] = d.map(|x| (x + r) as usize);
    Some((z * w + y) * w + x)
}

fn hash(cell: [i64; 3], mask: u64) -> u32 {
    let h = (cell[0] as u64).wrapping_mul(0x9E37_79B1_85EB_CA87)
        ^ (cell[1] as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (cell[2] as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    ((h ^ (h >> 29)) & mask) as u32
}

impl CellList {
    /// Scratch for `n` particles (a table of the next power of two above 2n buckets) of a
    /// solid with this stencil.
    pub fn new(n: usize, stencil: &[crate::family::Offset]) -> CellList {
        let t = (2 * n).next_power_of_two().max(64);
        let reach = stencil
            .iter()
            .flat_map(|o| o.d.iter().map(|x| x.abs()))
            .max()
            .unwrap_or(0);
        let w = (2 * reach + 1) as usize;
        let mut offset_of = vec![u16::MAX; w * w * w];
        for (k, o) in stencil.iter().enumerate() {
            let i = table_index(o.d, reach).expect("inside its own reach");
            offset_of[i] = u16::try_from(k).expect("a stencil of fewer than 65535 offsets");
        }
        CellList {
            bucket: vec![0; n],
            order: vec![0; n],
            start: vec![0; t + 1],
            cursor: vec![0; t + 1],
            x: vec![[0.0; 3]; n],
            f: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            offset_of,
            reach,
        }
    }
}

/// The stencil offset from site `a` to site `b` in an offset table of reach `reach`, if they
/// are within the stencil.
fn offset_in(table: &[u16], reach: i32, a: [i64; 3], b: [i64; 3]) -> Option<usize> {
    let d = [
        (b[0] - a[0]) as i32,
        (b[1] - a[1]) as i32,
        (b[2] - a[2]) as i32,
    ];
    let o = table[table_index(d, reach)?];
    (o != u16::MAX).then_some(o as usize)
}

impl Solid {
    /// Whether particles `h` and `l` are joined by an intact bond (the stencil offset found
    /// in constant time through an offset table).
    fn bonded(&self, table: &[u16], reach: i32, h: usize, l: usize) -> bool {
        offset_in(table, reach, self.lat.sites[h], self.lat.sites[l])
            .is_some_and(|o| self.is_intact(h, o))
    }

    /// Adds the contact force densities C_h.
    pub(crate) fn add_contact(&mut self) {
        let mut cl = self
            .contact
            .take()
            .expect("contact scratch exists when contact is on");
        let rc = self.terms.contact_radius;
        let kc = self.terms.contact_stiffness;
        let nc = self.terms.contact_exponent;
        let with_bonded = self.terms.contact_bonded;
        let mask = (cl.start.len() - 2) as u64;
        let inv = 1.0 / rc;
        let n = self.len();
        for c in 0..n {
            cl.x[c] = self.position(c);
            let cell = cl.x[c].map(|v| (v * inv).floor() as i64);
            cl.bucket[c] = hash(cell, mask);
        }
        cl.start.fill(0);
        for &b in &cl.bucket {
            cl.start[b as usize + 1] += 1;
        }
        for b in 1..cl.start.len() {
            cl.start[b] += cl.start[b - 1];
        }
        // Stable counting sort.
        cl.cursor.copy_from_slice(&cl.start);
        for c in 0..n {
            let b = cl.bucket[c] as usize;
            cl.order[cl.cursor[b] as usize] = c as u32;
            cl.cursor[b] += 1;
        }
        let dv = self.dv;
        let CellList {
            x,
            order,
            start,
            f,
            offset_of,
            reach,
            ..
        } = &mut cl;
        let (x, order, start, table, reach) = (&*x, &*order, &*start, &**offset_of, *reach);
        let this = &*self;
        let [fx, fy, fz] = f;
        self.pool.install(|| {
            fx.par_chunks_mut(CHUNK)
                .zip(fy.par_chunks_mut(CHUNK))
                .zip(fz.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each(|(ch, ((fx, fy), fz))| {
                    for i in 0..fx.len() {
                        let h = ch * CHUNK + i;
                        let xh = x[h];
                        let cell = xh.map(|v| (v * inv).floor() as i64);
                        let mut buckets = [0u32; 27];
                        let mut nb = 0;
                        for dz in -1..=1 {
                            for dy in -1..=1 {
                                for dxx in -1..=1 {
                                    buckets[nb] =
                                        hash([cell[0] + dxx, cell[1] + dy, cell[2] + dz], mask);
                                    nb += 1;
                                }
                            }
                        }
                        buckets.sort_unstable();
                        let mut acc = [0.0; 3];
                        let mut last = u32::MAX;
                        for &b in &buckets {
                            if b == last {
                                continue;
                            }
                            last = b;
                            for &l in
                                &order[start[b as usize] as usize..start[b as usize + 1] as usize]
                            {
                                let l = l as usize;
                                if l == h {
                                    continue;
                                }
                                let d: [f64; 3] = std::array::from_fn(|k| xh[k] - x[l][k]);
                                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                                if r2 >= rc * rc || r2 == 0.0 {
                                    continue;
                                }
                                if !with_bonded && this.bonded(table, reach, h, l) {
                                    continue;
                                }
                                let r = r2.sqrt();
                                let mag = (kc * ((rc / r).powf(nc) - 1.0)).max(0.0) * dv / r;
                                for k in 0..3 {
                                    acc[k] += mag * d[k];
                                }
                            }
                        }
                        fx[i] = acc[0];
                        fy[i] = acc[1];
                        fz[i] = acc[2];
                    }
                })
        });
        for d in 0..3 {
            for c in 0..n {
                self.force[d][c] += cl.f[d][c];
            }
        }
        self.contact = Some(cl);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_offset_table_finds_what_a_scan_of_the_stencil_finds() {
        use crate::schema::FamilyConvention;
        for (m, family) in [
            (3.0, FamilyConvention::PartialVolume),
            (4.5, FamilyConvention::Lammps),
        ] {
            let stencil = crate::family::stencil(m, 1.0, family);
            let cl = CellList::new(1, &stencil);
            let r = cl.reach + 2;
            let mut found = 0;
            for x in -r..=r {
                for y in -r..=r {
                    for z in -r..=r {
                        let d = [x, y, z];
                        let scan = stencil.iter().position(|o| o.d == d);
                        let looked_up =
                            offset_in(&cl.offset_of, cl.reach, [0; 3], d.map(i64::from));
                        assert_eq!(scan, looked_up, "m = {m}, d = {d:?}");
                        found += scan.is_some() as usize;
                    }
                }
            }
            assert_eq!(found, stencil.len());
        }
    }
}
