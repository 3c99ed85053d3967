//! Incompressible Navier-Stokes on a staggered grid, CaNS's method (SPEC §1).
//!
//! Drive it step by step:
//!
//! ```
//! use fluid_solver::schema::fluid::FluidSection;
//! use fluid_solver::{case, forcing::NoForcing};
//! let section = FluidSection::default(); // a periodic 16^3 box at rest
//! let mut solver = case::solver_from_section(&section, 1).unwrap();
//! let report = solver.step(&mut NoForcing).unwrap();
//! assert!(report.div.unwrap() < 1e-12);
//! ```
#![warn(missing_docs)]

pub mod bench;
pub mod boundary;
pub mod case;
pub mod coupled;
pub mod diagnostics;
pub mod diffusion;
pub mod field;
pub mod forcing;
pub mod grid;
pub mod ibm;
pub mod momentum;
pub mod operators;
pub mod output;
pub mod poisson;
pub mod probe;
pub mod rk3;
pub mod rng;
pub mod schema;
pub mod validate;

pub use rk3::{Solver, StepError, StepReport};
