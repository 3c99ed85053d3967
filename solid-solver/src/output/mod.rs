//! Outputs: VTK particle files, histograms (CSV + PNG) and the broken-bond log. Files are
//! written under a temporary name and renamed, so they are complete or absent.

pub mod histogram;
pub mod plot;
pub mod vtk;

pub use coupler_proto::files::write_atomic;
