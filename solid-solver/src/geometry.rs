//! Shapes to lattice occupancy: boxes, spheres, cylinders, synthetic fibres and image stacks.

use crate::error::SetupError;
use crate::image;
use crate::schema::{Shape, ShapeOp, SolidSection};
use std::path::Path;

/// The occupancy mask of a bounding box of sites.
#[derive(Debug, Clone)]
pub struct Mask {
    /// First site index.
    pub lo: [i64; 3],
    /// Extent.
    pub n: [usize; 3],
    /// Occupancy, x fastest.
    pub cells: Vec<bool>,
}

/// Site centre of index `s`.
fn centre(sec: &SolidSection, s: [i64; 3]) -> [f64; 3] {
    std::array::from_fn(|d| sec.origin[d] + (s[d] as f64 + 0.5) * sec.spacing)
}

/// Site index range `[a, b)` covering the world interval `[lo, hi]`.
fn range(sec: &SolidSection, d: usize, lo: f64, hi: f64) -> (i64, i64) {
    let a = ((lo - sec.origin[d]) / sec.spacing - 0.5).floor() as i64;
    let b = ((hi - sec.origin[d]) / sec.spacing - 0.5).ceil() as i64 + 1;
    (a, b)
}

/// Distance test for a capsule-free finite cylinder.
fn in_cylinder(x: [f64; 3], a: [f64; 3], b: [f64; 3], r: f64) -> bool {
    let ab: [f64; 3] = std::array::from_fn(|d| b[d] - a[d]);
    let ax: [f64; 3] = std::array::from_fn(|d| x[d] - a[d]);
    let l2: f64 = ab.iter().map(|v| v * v).sum();
    let t = (0..3).map(|d| ab[d] * ax[d]).sum::<f64>() / l2;
    if !(0.0..=1.0).contains(&t) {
        return false;
    }
    let r2: f64 = (0..3).map(|d| (ax[d] - t * ab[d]).powi(2)).sum();
    r2 <= r * r
}

/// The synthetic fibres' generator.
pub use coupler_proto::rng::SplitMix64;

/// Builds the occupancy of all shapes, in order; image folders are relative to `base`.
pub fn build_mask(sec: &SolidSection, base: &Path) -> Result<Mask, SetupError> {
    // Load images first: their extent enters the bounding box.
    let mut images = Vec::new();
    for (index, s) in sec.geometry.iter().enumerate() {
        if let Shape::Image {
            folder,
            threshold,
            crop_min,
            crop_max,
            at,
            ..
        } = s
        {
            let stack =
                image::load_stack(index, &base.join(folder), *threshold, *crop_min, *crop_max)?;
            images.push((index, stack, *at));
        }
    }
    let mut lo = [i64::MAX; 3];
    let mut hi = [i64::MIN; 3];
    for s in &sec.geometry {
        let add = !s.subtracts();
        if let (true, Some((a, b))) = (add, s.bounds()) {
            for d in 0..3 {
                let (r0, r1) = range(sec, d, a[d], b[d]);
                lo[d] = lo[d].min(r0);
                hi[d] = hi[d].max(r1);
            }
        }
    }
    for (_, st, at) in &images {
        for d in 0..3 {
            lo[d] = lo[d].min(at[d]);
            hi[d] = hi[d].max(at[d] + st.n[d] as i64);
        }
    }
    if (0..3).any(|d| lo[d] >= hi[d]) {
        return Err(SetupError::NoParticles {
            spacing: sec.spacing,
        });
    }
    let n: [usize; 3] = std::array::from_fn(|d| (hi[d] - lo[d]) as usize);
    let mut cells = vec![false; n[0] * n[1] * n[2]];
    let idx = |s: [i64; 3]| -> usize {
        (((s[2] - lo[2]) as usize * n[1]) + (s[1] - lo[1]) as usize) * n[0]
            + (s[0] - lo[0]) as usize
    };
    // Marks every site of the world box [a, b] that passes `inside` with `value`.
    let paint = |cells: &mut Vec<bool>,
                 a: [f64; 3],
                 b: [f64; 3],
                 value: bool,
                 inside: &dyn Fn([f64; 3]) -> bool|
     -> usize {
        let r: [(i64, i64); 3] = std::array::from_fn(|d| {
            let (r0, r1) = range(sec, d, a[d], b[d]);
            (r0.max(lo[d]), r1.min(hi[d]))
        });
        let mut changed = 0;
        for k in r[2].0..r[2].1 {
            for j in r[1].0..r[1].1 {
                for i in r[0].0..r[0].1 {
                    let s = [i, j, k];
                    if inside(centre(sec, s)) {
                        let c = &mut cells[idx(s)];
                        if *c != value {
                            changed += 1;
                        }
                        *c = value;
                    }
                }
            }
        }
        changed
    };
    let mut img = images.into_iter();
    for s in &sec.geometry {
        match s {
            Shape::Box { min, max, op } => {
                let (a, b) = (*min, *max);
                paint(&mut cells, a, b, *op == ShapeOp::Add, &|x| {
                    (0..3).all(|d| x[d] >= a[d] && x[d] <= b[d])
                });
            }
            Shape::Sphere {
                centre: c,
                radius,
                op,
            } => {
                let (c, r) = (*c, *radius);
                let (a, b) = s.bounds().unwrap();
                paint(&mut cells, a, b, *op == ShapeOp::Add, &|x| {
                    (0..3).map(|d| (x[d] - c[d]).powi(2)).sum::<f64>() <= r * r
                });
            }
            Shape::Cylinder {
                start,
                end,
                radius,
                op,
            } => {
                let (p, q, r) = (*start, *end, *radius);
                let (a, b) = s.bounds().unwrap();
                paint(&mut cells, a, b, *op == ShapeOp::Add, &|x| {
                    in_cylinder(x, p, q, r)
                });
            }
            Shape::Fibres {
                min,
                max,
                diameter,
                length,
                spread_deg,
                solid_fraction,
                seed,
            } => {
                let (bmin, bmax) = (*min, *max);
                let rr: [(i64, i64); 3] = std::array::from_fn(|d| range(sec, d, bmin[d], bmax[d]));
                let in_box = |x: [f64; 3]| (0..3).all(|d| x[d] >= bmin[d] && x[d] <= bmax[d]);
                let mut total = 0usize;
                let mut filled = 0usize;
                for k in rr[2].0..rr[2].1 {
                    for j in rr[1].0..rr[1].1 {
                        for i in rr[0].0..rr[0].1 {
                            let x = centre(sec, [i, j, k]);
                            if in_box(x) {
                                total += 1;
                                filled += cells[idx([i, j, k])] as usize;
                            }
                        }
                    }
                }
                let mut rng = SplitMix64(*seed ^ 0x5EED_F1B5);
                let target = (solid_fraction * total as f64).ceil() as usize;
                let r = 0.5 * diameter;
                let spread = spread_deg.to_radians();
                let mut tries = 0;
                while filled < target && tries < 1_000_000 {
                    tries += 1;
                    let c: [f64; 3] =
                        std::array::from_fn(|d| bmin[d] + rng.uniform() * (bmax[d] - bmin[d]));
                    let phi = std::f64::consts::PI * rng.uniform();
                    let theta = (spread * rng.normal()).clamp(-1.5, 1.5);
                    let dir = [
                        theta.cos() * phi.cos(),
                        theta.cos() * phi.sin(),
                        theta.sin(),
                    ];
                    let p: [f64; 3] = std::array::from_fn(|d| c[d] - 0.5 * length * dir[d]);
                    let q: [f64; 3] = std::array::from_fn(|d| c[d] + 0.5 * length * dir[d]);
                    let a: [f64; 3] = std::array::from_fn(|d| (p[d].min(q[d]) - r).max(bmin[d]));
                    let b: [f64; 3] = std::array::from_fn(|d| (p[d].max(q[d]) + r).min(bmax[d]));
                    filled += paint(&mut cells, a, b, true, &|x| {
                        in_box(x) && in_cylinder(x, p, q, r)
                    });
                }
            }
            Shape::Image { .. } => {
                let (_, st, at) = img.next().expect("one stack per image shape");
                for k in 0..st.n[2] {
                    for j in 0..st.n[1] {
                        for i in 0..st.n[0] {
                            if st.solid[(k * st.n[1] + j) * st.n[0] + i] {
                                cells
                                    [idx([at[0] + i as i64, at[1] + j as i64, at[2] + k as i64])] =
                                    true;
                            }
                        }
                    }
                }
            }
        }
    }
    if !cells.iter().any(|&c| c) {
        return Err(SetupError::NoParticles {
            spacing: sec.spacing,
        });
    }
    Ok(Mask { lo, n, cells })
}
