//! Peridynamic solid with fracture, contact and interface detection (SPEC §2 and the solid's
//! share of §3).
//!
//! Data flows one way: `[solid]` section → [`Solid::new`] (lattice, families, Γ, surface
//! correction, stable dt, all validation) → state → [`Solid::advance`] → outputs that read the
//! state ([`output`]). The coupled loop uses
//! [`Solid::interface_markers`] → (fluid) → [`Solid::set_external_forces`] → [`Solid::advance`].
//!
//! ```
//! use solid_solver::schema::SolidCase;
//! let case = SolidCase::from_toml_str(r#"
//! version = 1
//! [solid]
//! spacing = 1.0
//! [[solid.geometry]]
//! kind = "box"
//! min = [0.0, 0.0, 0.0]
//! max = [4.0, 4.0, 4.0]
//! [solid.material]
//! E = 1.0
//! rho = 1.0
//! s0 = 0.01
//! "#, "doc.toml".as_ref()).unwrap();
//! let mut solid = solid_solver::Solid::new(case.solid.as_ref().unwrap()).unwrap();
//! assert_eq!(solid.len(), 64);
//! let report = solid.advance(2.5 * solid.stable_dt()).unwrap();
//! assert_eq!(report.substeps, 3);
//! let mut markers = Vec::new();
//! solid.interface_markers(&mut markers);
//! assert_eq!(markers.len(), 64 - 8); // all but the 2 x 2 x 2 core
//! ```
#![warn(missing_docs)]

pub mod bench;
pub mod bond;
pub mod contact;
pub mod coupled;
pub mod damping;
pub mod error;
pub mod family;
pub(crate) mod forces;
pub mod geometry;
pub mod image;
pub mod interface;
pub mod lattice;
pub mod markers;
pub mod material;
pub mod model;
pub mod output;
pub mod rk3;
pub mod schema;
pub mod snapshot;
pub mod solid;
pub mod standalone;
pub mod state;
pub mod stress;
pub mod validate;
pub mod verlet;
pub mod view;
pub(crate) mod work;

pub use error::{SetupError, StepError};
pub use model::PmbKernel;
pub use solid::{AdvanceReport, Solid};
