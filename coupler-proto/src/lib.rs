//! The contract between the three programs of a coupled run.
//!
//! - [`case`]: the schema of `case.toml` and its validation. Each program reads the sections it
//!   needs; every problem is reported with the key, the value and what was expected.
//! - [`messages`]: the `#[repr(C)]` plain-old-data types exchanged every fluid step.
//! - [`coupling`]: the trait the solvers talk to (markers out, tractions in), so that the solvers
//!   never see the transport.
//! - [`transport`]: the two-process transport over iceoryx2 (services, handshake, deadlines).
//! - [`files`]: atomic writes and `.pvd` series, the same for every program.
//! - [`plan`]: each step's dt, phase, outputs and checkpoints, as the launcher plans them.
//! - [`participant`]: what a program of a coupled run implements, and the command loop that
//!   serves it.
//! - [`checkpoint`]: the checkpoint files, their manifest and their checks.
//! - [`reference`]: published results the validations of every program compare against (the
//!   drag of a sphere, the wall effect on a settling sphere).

#![warn(missing_docs)]

pub mod alloc_count;
pub mod case;
pub mod checkpoint;
pub mod cli;
pub mod coupling;
pub mod facts;
pub mod files;
pub mod huge_pages;
pub mod logging;
pub mod messages;
pub mod participant;
pub mod plan;
pub mod reference;
pub mod rng;
pub mod transport;
