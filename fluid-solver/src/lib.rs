//! Incompressible Navier-Stokes on a staggered grid, CaNS's method (SPEC §1).
#![warn(missing_docs)]

pub mod field;
pub mod forcing;
pub mod grid;
pub mod ibm;
pub mod probe;
