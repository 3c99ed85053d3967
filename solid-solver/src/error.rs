//! Errors of set-up and of time stepping.

use std::path::PathBuf;

/// Why a solid could not be set up from its `[solid]` section.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The geometry selects no lattice site.
    #[error(
        "solid.geometry: the shapes select no particle (spacing {spacing}); expected at least one lattice site inside an added shape"
    )]
    NoParticles {
        /// Δs.
        spacing: f64,
    },
    /// δ = m Δs with m < 1.
    #[error(
        "solid.horizon = {m}: expected m >= 1 (the horizon may not be smaller than the spacing)"
    )]
    HorizonTooSmall {
        /// m.
        m: f64,
    },
    /// The image folder is missing or unreadable.
    #[error("solid.geometry[{index}].folder = {path:?}: cannot read the folder: {source}")]
    ImageFolder {
        /// Shape index.
        index: usize,
        /// The folder.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// An image slice is malformed or of an unsupported kind.
    #[error("solid.geometry[{index}]: image {path:?}: {message}")]
    Image {
        /// Shape index.
        index: usize,
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// The time step asked for exceeds the stability bound.
    #[error(
        "solid.time: dt_s = {dt:e} is unstable: expected dt_s below the peridynamic bound {limit:e} (lower solid.time.cfl to at most {cfl_max:.4})"
    )]
    UnstableDt {
        /// The step that would be used.
        dt: f64,
        /// sqrt(2 ρ / max_h Σ_l c Γ dV / |ξ|).
        limit: f64,
        /// The largest CFL that is stable.
        cfl_max: f64,
    },
    /// Any other inconsistency in the section (key, value, expected).
    #[error("{key} = {value}: expected {expected}")]
    Invalid {
        /// Dotted key.
        key: String,
        /// Value.
        value: String,
        /// What is expected.
        expected: String,
    },
}

/// A failure during time stepping.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// A position or velocity is NaN or infinite.
    #[error(
        "solid step {step}: particle {particle} has a non-finite state (blow-up: lower solid.time.cfl)"
    )]
    NonFinite {
        /// Substep count since start.
        step: u64,
        /// Compact particle index.
        particle: usize,
    },
    /// dt_outer is not positive.
    #[error("advance(dt_outer = {dt}): expected a finite dt_outer > 0")]
    BadDt {
        /// The value given.
        dt: f64,
    },
}
