//! Boundary conditions per face, imposed through the ghost layers (SPEC §1, CaNS's `bchalo`).
//!
//! For a value stored half a cell from the face (a cell centre, or a velocity component
//! tangential to the face) a Dirichlet value `g` sets the ghost to `2 g - f_0`, a Neumann
//! condition sets it to `f_0`. For the normal velocity component the face itself is stored
//! (index `-1` at the lower face, `n - 1` at the upper face, CaNS's convention): a Dirichlet
//! value is written there, a zero-gradient (outflow) condition copies the neighbour.

pub use crate::schema::fluid::FaceBcSpec as FaceBc;

use crate::field::{Field, Velocity};
use crate::grid::{Axis, Grid, Location};

/// What the pressure (and the pressure correction phi) sees at a face.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PressureBc {
    /// Periodic axis.
    Periodic,
    /// Homogeneous Neumann (walls, free-slip, inflow).
    Neumann,
    /// Homogeneous Dirichlet p = 0 at the face (outflow).
    Dirichlet,
}

/// The six face conditions of a case, `faces[axis][0 = lower, 1 = upper]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Boundary {
    /// Per axis, lower and upper face.
    pub faces: [[FaceBc; 2]; 3],
}

/// How one ghost (or boundary face) value is set.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Rule {
    Periodic,
    /// Half-cell Dirichlet: ghost = 2 g - interior.
    CenterDirichlet(f64),
    /// Half-cell Neumann: ghost = interior.
    CenterNeumann,
    /// Normal component, face value prescribed.
    FaceDirichlet(f64),
    /// Normal component, zero gradient across the face.
    FaceNeumann,
    /// Leave the value alone.
    Keep,
}

/// When ghosts are filled in a substep: the lower outflow face of the normal velocity is a
/// copy of its neighbour after the predictor, and is left as the projection corrected it after
/// the projection (so that the divergence of the first cell stays at round-off).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// After the predictor (and the forcing).
    Predicted,
    /// After the projection.
    Projected,
}

/// How a velocity component's ghost (or boundary face) follows its interior after the
/// predictor, as implicit diffusion must build it into its operator (see `diffusion`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VelocityEnd {
    /// Periodic axis.
    Periodic,
    /// Stored half a cell inside: ghost = 2 v - interior.
    CenterDirichlet(f64),
    /// Stored half a cell inside: ghost = interior.
    CenterNeumann,
    /// The boundary face is stored and held at v (the normal component at a wall, a
    /// free-slip face or an inflow).
    FaceDirichlet(f64),
    /// The boundary face (lower side) or the ghost beyond it (upper side) copies its interior
    /// neighbour (the normal component at an outflow).
    FaceNeumann,
}

impl Boundary {
    /// From the case's face conditions.
    pub fn new(faces: [[FaceBc; 2]; 3]) -> Boundary {
        Boundary { faces }
    }

    /// Whether each axis is periodic.
    pub fn periodic(&self) -> [bool; 3] {
        [0, 1, 2].map(|a| self.faces[a][0] == FaceBc::Periodic)
    }

    /// The pressure condition of face `side` of `axis`.
    pub fn pressure(&self, axis: Axis, side: usize) -> PressureBc {
        match self.faces[axis][side] {
            FaceBc::Periodic => PressureBc::Periodic,
            FaceBc::Outflow => PressureBc::Dirichlet,
            _ => PressureBc::Neumann,
        }
    }

    /// The condition component `comp` sees at face `side` (0 lower, 1 upper) of `axis` after
    /// the predictor.
    pub fn velocity_end(&self, comp: Axis, axis: Axis, side: usize) -> VelocityEnd {
        match self.velocity_rule(comp, axis, side, Stage::Predicted) {
            Rule::Periodic => VelocityEnd::Periodic,
            Rule::CenterDirichlet(v) => VelocityEnd::CenterDirichlet(v),
            Rule::CenterNeumann => VelocityEnd::CenterNeumann,
            Rule::FaceDirichlet(v) => VelocityEnd::FaceDirichlet(v),
            Rule::FaceNeumann => VelocityEnd::FaceNeumann,
            Rule::Keep => unreachable!("no face is kept after the predictor"),
        }
    }

    fn velocity_rule(&self, comp: Axis, axis: Axis, side: usize, stage: Stage) -> Rule {
        let normal = comp == axis;
        match self.faces[axis][side] {
            FaceBc::Periodic => Rule::Periodic,
            FaceBc::Wall { velocity } => {
                if normal {
                    Rule::FaceDirichlet(0.0)
                } else {
                    Rule::CenterDirichlet(velocity[comp])
                }
            }
            FaceBc::FreeSlip => {
                if normal {
                    Rule::FaceDirichlet(0.0)
                } else {
                    Rule::CenterNeumann
                }
            }
            FaceBc::Inflow { velocity } => {
                if normal {
                    Rule::FaceDirichlet(velocity[comp])
                } else {
                    Rule::CenterDirichlet(velocity[comp])
                }
            }
            FaceBc::Outflow => {
                if normal {
                    if side == 0 && stage == Stage::Projected {
                        Rule::Keep
                    } else {
                        Rule::FaceNeumann
                    }
                } else {
                    Rule::CenterNeumann
                }
            }
        }
    }

    /// Fills the ghost layers (and Dirichlet boundary faces) of the three velocity components.
    pub fn fill_velocity(&self, grid: &Grid, vel: &mut Velocity, stage: Stage) {
        for (c, f) in vel.0.iter_mut().enumerate() {
            for a in 0..3 {
                let lo = self.velocity_rule(c, a, 0, stage);
                let hi = self.velocity_rule(c, a, 1, stage);
                fill_axis(grid, &mut f.data, a, lo, hi);
            }
        }
    }

    /// Fills the ghost layers of a cell-centred field with the pressure conditions.
    pub fn fill_pressure(&self, grid: &Grid, p: &mut Field) {
        debug_assert_eq!(p.loc, Location::Center);
        for a in 0..3 {
            let r = |s| match self.pressure(a, s) {
                PressureBc::Periodic => Rule::Periodic,
                PressureBc::Neumann => Rule::CenterNeumann,
                PressureBc::Dirichlet => Rule::CenterDirichlet(0.0),
            };
            fill_axis(grid, &mut p.data, a, r(0), r(1));
        }
    }
}

/// Applies `lo` / `hi` along `axis` over the full extent (ghosts included) of the other two
/// axes, so that filling x, then y, then z also fills edges and corners consistently. For y
/// and z the points of one side form contiguous runs (rows, or the whole slab for z), done
/// run by run; x is strided.
fn fill_axis(grid: &Grid, data: &mut [f64], axis: Axis, lo: Rule, hi: Rule) {
    let s = grid.stored();
    let st = grid.strides();
    let n = grid.n[axis] as isize;
    let off = |m: isize| ((m + 1) as usize) * st[axis];
    let (g_lo, f0, f_nm1, g_hi) = (off(-1), off(0), off(n - 1), off(n));
    if axis == 0 {
        for q in 0..s[2] {
            for pp in 0..s[1] {
                let base = pp * st[1] + q * st[2];
                side(data, base, g_lo, f0, f_nm1, 1, lo, false);
                side(data, base, g_hi, f_nm1, f0, 1, hi, true);
            }
        }
    } else {
        // Runs: one per z plane of s[0] points for y; one of a whole slab for z.
        let (count, run) = if axis == 1 { (s[2], s[0]) } else { (1, st[2]) };
        for q in 0..count {
            let base = q * st[2];
            side(data, base, g_lo, f0, f_nm1, run, lo, false);
            side(data, base, g_hi, f_nm1, f0, run, hi, true);
        }
    }
}

/// One side of [`fill_axis`] on a run of `len` points: `ghost` is the ghost layer's offset,
/// `near` the adjacent interior layer, `wrap` the opposite interior layer (periodic source).
/// `upper` selects the upper-side meaning of [`Rule::FaceDirichlet`] (the last face is set
/// too).
#[allow(clippy::too_many_arguments)]
#[inline]
fn side(
    data: &mut [f64],
    base: usize,
    ghost: usize,
    near: usize,
    wrap: usize,
    len: usize,
    rule: Rule,
    upper: bool,
) {
    let g = base + ghost;
    match rule {
        Rule::Periodic => data.copy_within(base + wrap..base + wrap + len, g),
        Rule::CenterNeumann | Rule::FaceNeumann => {
            data.copy_within(base + near..base + near + len, g)
        }
        Rule::CenterDirichlet(v) => {
            let src = base + near;
            for m in 0..len {
                data[g + m] = 2.0 * v - data[src + m];
            }
        }
        Rule::FaceDirichlet(v) => {
            data[g..g + len].fill(v);
            if upper {
                data[base + near..base + near + len].fill(v);
            }
        }
        Rule::Keep => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wall_ghost_gives_the_wall_velocity_at_the_face() {
        let g = Grid::new([3, 3, 4], [1.0; 3], [true, true, false]);
        let b = Boundary::new([
            [FaceBc::Periodic; 2],
            [FaceBc::Periodic; 2],
            [
                FaceBc::Wall { velocity: [0.0; 3] },
                FaceBc::Wall {
                    velocity: [2.0, 0.0, 0.0],
                },
            ],
        ]);
        let mut v = Velocity::zeros(&g);
        for x in v.0[0].data.iter_mut() {
            *x = 0.7;
        }
        b.fill_velocity(&g, &mut v, Stage::Projected);
        let u = &v.0[0];
        assert_eq!(0.5 * (u.at(&g, 1, 1, -1) + u.at(&g, 1, 1, 0)), 0.0);
        assert_eq!(0.5 * (u.at(&g, 1, 1, 4) + u.at(&g, 1, 1, 3)), 2.0);
        // w on the walls
        assert_eq!(v.0[2].at(&g, 0, 0, -1), 0.0);
        assert_eq!(v.0[2].at(&g, 0, 0, 3), 0.0);
    }
}
