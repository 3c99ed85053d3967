//! What changes as a solid runs: its [`State`], exactly what a checkpoint holds.

/// What changes as a solid runs, and so exactly what a checkpoint holds (`Snapshot`): time and
/// sub-steps, the phase, the motion, every bond's state and the interface detection's
/// progress. Everything else in a [`crate::Solid`] is its model (set up once from the case:
/// lattice, bonds, stiffness, ghosts, loads) or work that the next force evaluation rebuilds
/// (padded mirrors, kernel plans and their stiffness copies, contact lists, forces).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct State {
    /// t.
    pub time: f64,
    /// Sub-steps taken.
    pub substeps: u64,
    /// Held fixed (the coupled run's first phase).
    pub fixed: bool,
    /// Bond breaking on.
    pub fracture: bool,
    /// Directed bonds broken so far (pre-cracks included).
    pub broken_total: u64,
    /// Displacement (compact, SoA).
    pub u: [Vec<f64>; 3],
    /// Velocity.
    pub v: [Vec<f64>; 3],
    /// Acceleration.
    pub a: [Vec<f64>; 3],
    /// Bond states (see [`crate::bond`]).
    pub intact: Vec<u8>,
    /// The interface detection's progress.
    pub iface: InterfaceProgress,
    /// The start of the last [`crate::Solid::advance`] of a moving solid, when the markers
    /// report step means (see [`crate::Solid::track_step_means`]).
    pub step_start: Option<StepStart>,
}

/// Displacement and velocity at the start of the last step, and that step's length: what the
/// step-mean velocity and acceleration of a particle are taken from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepStart {
    /// Displacement at the start of the step.
    pub u: [Vec<f64>; 3],
    /// Velocity at the start of the step.
    pub v: [Vec<f64>; 3],
    /// The step's length; 0 before the first step of a moving solid.
    pub dt: f64,
}

/// What the interface detection has found so far: part of the solid's [`State`]
/// (a checkpoint holds it).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InterfaceProgress {
    /// On the interface now.
    pub on: Vec<bool>,
    /// Crack opening of particles exposed by broken bonds (0 otherwise).
    pub gap: Vec<f64>,
    /// Particles with at least one broken bond (re-checked at every call).
    pub cracked: Vec<usize>,
    /// Bonds broke since the last full detection.
    pub dirty: bool,
}
