//! The plain-old-data records exchanged between the solvers every fluid time step.
//!
//! All types are `#[repr(C)]`, contain only `f64`, `u64` and `u32` fields in the order written,
//! with explicit padding, so their layout is the same in C, C++ or Python (ctypes/numpy).
//! Sizes are checked by tests in this module. The layouts are documented field by field in
//! `docs/coupling.md` and in [`crate::transport`], complete enough for a peer written in C, C++ or
//! Python (iceoryx2 has bindings for all three).

use iceoryx2::prelude::ZeroCopySend;

/// The coupling protocol version. Every message carries it in [`Header::protocol`]; a program
/// that meets another version refuses to go on.
pub const PROTOCOL_VERSION: u32 = 5;

/// Marker flag: the marker receives a fluid force (a fresh crack face whose gap is still below
/// 3 Δf does not; SPEC §3).
pub const MARKER_FORCED: u32 = 1 << 0;
/// Marker flag: the marker lies on a surface created by a crack.
pub const MARKER_CRACK_SURFACE: u32 = 1 << 1;

/// One interface particle of the solid, as a Lagrangian marker of the immersed boundary at t_n.
///
/// Layout (232 bytes, 8-byte aligned): `position[3] velocity[3] acceleration[3] normal[3]
/// tangent[3] binormal[3] area_vector[3] pressure_point[3] area volume surface_offset` as
/// `f64`, then `id: u64`, `flags: u32`, `_pad: u32`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("fsi.Marker")]
pub struct Marker {
    /// X_h, current position.
    pub position: [f64; 3],
    /// V_h, velocity.
    pub velocity: [f64; 3],
    /// dV_h/dt, acceleration (used by the normal probe's pressure extrapolation).
    pub acceleration: [f64; 3],
    /// n_in, the unit normal pointing *into* the solid.
    pub normal: [f64; 3],
    /// t, a unit tangent.
    pub tangent: [f64; 3],
    /// b = n_in × t.
    pub binormal: [f64; 3],
    /// The outward vector area of the marker's share of the surface, on which the pressure acts
    /// (over a closed body these add up to zero, so a uniform pressure gives no force): A_h n for
    /// a marker on a smooth surface, the sum of its exposed lattice faces for a particle.
    pub area_vector: [f64; 3],
    /// Where the pressure on `area_vector` acts: the centroid of a particle's exposed faces, the
    /// surface point for a marker on a smooth surface (X_h + surface_offset n).
    pub pressure_point: [f64; 3],
    /// A_h, the particle's share of the wetted surface (the A_h of a body add up to its area).
    pub area: f64,
    /// dV_h, the volume the forcing spreads the marker's force over: a shell of the fluid's
    /// spacing, A_h Δf (SPEC §3), so the forcing does not depend on Δs / Δf.
    pub volume: f64,
    /// Distance from X_h to the body's material surface along the outward normal -n_in:
    /// 0 for markers on the surface (rigid bodies), Δs / 2 for lattice particles. The fluid
    /// places its forcing (and the probes' root) relative to that surface.
    pub surface_offset: f64,
    /// The solid's particle index, echoed back in [`Traction::id`].
    pub id: u64,
    /// Bit set of `MARKER_*` flags.
    pub flags: u32,
    /// Padding to a multiple of 8 bytes; always 0.
    pub _pad: u32,
}

/// The fluid's answer for one marker, in the markers' order.
///
/// Layout (64 bytes): `force[3] traction[3] pressure` as `f64`, then `id: u64`. The solid turns
/// `force` into a force per unit volume by dividing by its particle's volume.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("fsi.Traction")]
pub struct Traction {
    /// The fluid's force on the marker's share of the surface (global frame; zero for a marker
    /// that is not `MARKER_FORCED`): the pressure at the pressure point on the vector area plus
    /// the viscous traction on the area, -p_c a_h + (t_h + p_R n) A_h (= t_h A_h where
    /// a_h = A_h n and the pressure point is the root).
    pub force: [f64; 3],
    /// t_h = -p_R n + μ (∇u + ∇uᵀ)|_R · n, traction on the solid (global frame).
    pub traction: [f64; 3],
    /// p_R, the wall pressure extrapolated by the normal probe.
    pub pressure: f64,
    /// The marker's id.
    pub id: u64,
}

/// What a message is, in [`Header::kind`].
pub mod kind {
    /// Interface markers, solid -> fluid.
    pub const MARKERS: u32 = 1;
    /// Tractions, fluid -> solid.
    pub const TRACTIONS: u32 = 2;
    /// A command, launcher -> solver.
    pub const CONTROL: u32 = 3;
    /// A report, solver -> launcher.
    pub const STATUS: u32 = 4;
    /// Markers, solid -> fluid, on the markers service: those of the last markers message
    /// again, bit for bit (a solid held fixed). No records; the header's count is theirs.
    pub const MARKERS_AGAIN: u32 = 5;
}

/// The header in front of every message: the user header of the marker and traction samples,
/// and the first field of [`Control`] and [`Status`].
///
/// Layout (56 bytes, 8-byte aligned): `protocol: u32, kind: u32, run_id: u64, step: u64,
/// iteration: u64, time: f64, dt: f64, count: u64`. `protocol` stays the first field in every
/// version, so that any peer can read it and refuse a mismatch.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("fsi.Header")]
pub struct Header {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol: u32,
    /// One of [`kind`].
    pub kind: u32,
    /// The run id (also in every service name); a message of another run is an error.
    pub run_id: u64,
    /// The coupled step n this message belongs to (t_n -> t_{n+1}).
    pub step: u64,
    /// The coupling iteration inside step n: always 0 in the explicit scheme (room for implicit
    /// coupling later).
    pub iteration: u64,
    /// t_n, the time at the start of step n.
    pub time: f64,
    /// dt = t_{n+1} - t_n of step n (0 where it does not apply).
    pub dt: f64,
    /// The number of payload records (markers, tractions); 0 for control and status.
    pub count: u64,
}

impl Header {
    /// A header of this build's protocol version.
    pub fn new(kind: u32, run_id: u64, step: u64, time: f64, dt: f64, count: u64) -> Header {
        Header {
            protocol: PROTOCOL_VERSION,
            kind,
            run_id,
            step,
            iteration: 0,
            time,
            dt,
            count,
        }
    }
}

/// The commands of [`Control::command`].
pub mod command {
    /// Take coupled step `header.step` from `header.time` with `header.dt`.
    pub const STEP: u32 = 1;
    /// Write output number `output_index` of the state at `header.time` (after the step
    /// `header.step - 1`); both solvers are at the same time.
    pub const OUTPUT: u32 = 2;
    /// Write a checkpoint of the state at `header.time`.
    pub const CHECKPOINT: u32 = 3;
    /// Stop: finish, close the files and exit with status 0.
    pub const STOP: u32 = 4;
}

/// Flags of [`Control::flags`].
pub mod control_flags {
    /// The solid is held fixed and rigid during this step (n < N_fix).
    pub const SOLID_FIXED: u32 = 1 << 0;
    /// Bond breaking is enabled during this step (n >= N_frac).
    pub const FRACTURE: u32 = 1 << 1;
}

/// A command from the launcher to one solver.
///
/// Layout (72 bytes): `header: Header` (kind CONTROL), `command: u32, flags: u32,
/// output_index: u64`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("fsi.Control")]
pub struct Control {
    /// step, time, dt of the command.
    pub header: Header,
    /// One of [`command`].
    pub command: u32,
    /// Bit set of [`control_flags`].
    pub flags: u32,
    /// The output or checkpoint number (OUTPUT, CHECKPOINT).
    pub output_index: u64,
}

/// The reports of [`Status::report`].
pub mod report {
    /// Set up and connected: the first message of a solver (the start-up handshake).
    pub const READY: u32 = 1;
    /// The command `answers` of `header.step` is done.
    pub const DONE: u32 = 2;
    /// The solver failed; `message` says why. It exits non-zero afterwards.
    pub const FAILED: u32 = 3;
    /// The solver has waited a quarter of the step deadline for its peer's data of
    /// `header.step` (`message` says which): sent once per wait, so that the launcher, when
    /// neither solver answers, names the one the other waits for.
    pub const WAITING: u32 = 4;
}

/// Which program sent a [`Status`] (`Status::role`).
pub mod role {
    /// The fluid solver.
    pub const FLUID: u32 = 1;
    /// The solid solver.
    pub const SOLID: u32 = 2;
}

/// Bytes of [`Status::message`].
pub const MESSAGE_LEN: usize = 256;

/// A report from a solver to the launcher.
///
/// Layout (448 bytes): `header: Header` (kind STATUS), `report: u32, role: u32, answers: u32,
/// _pad: u32`, then `dt_limit, compute_s, wait_s` as `f64`, `substeps, markers, broken_bonds` as
/// `u64`, `health: [f64; 4]`, `load: [f64; 3]`, `dt_convective, dt_viscous` as `f64`, `message: [u8; 256]` (UTF-8, zero padded).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("fsi.Status")]
pub struct Status {
    /// The step the report belongs to; `protocol` is the sender's version.
    pub header: Header,
    /// One of [`report`].
    pub report: u32,
    /// One of [`role`].
    pub role: u32,
    /// The [`command`] a DONE answers (0 for READY, FAILED).
    pub answers: u32,
    /// Always 0.
    pub _pad: u32,
    /// The sender's stability limit for the next dt (fluid: the CFL bound; solid: dt_s);
    /// infinity when it has none.
    pub dt_limit: f64,
    /// Wall seconds the solver spent computing for this command (waits excluded).
    pub compute_s: f64,
    /// Wall seconds the solver spent waiting for its peer during this command.
    pub wait_s: f64,
    /// Solid sub-steps R taken in this step (0 for the fluid).
    pub substeps: u64,
    /// Interface markers of this step (sent by the solid, received by the fluid).
    pub markers: u64,
    /// Broken bonds so far (solid; 0 for the fluid).
    pub broken_bonds: u64,
    /// Health figures: fluid `[max |u|, div_max, cfl, 0]`, solid `[max |u_s|, max damage,
    /// kinetic energy, 0]`.
    pub health: [f64; 4],
    /// The fluid's load on the solid in this step (global frame): the solid reports the force
    /// it received, the sum of the tractions' forces (Σ F_h dV); the fluid its own forcing
    /// integral on the markers, -Σ_r gamma_r Σ_h F_h dV_h / dt (0 when not known).
    pub load: [f64; 3],
    /// Fluid: its convective stability bound at CFL 1, 1 / max_i(max|u_i| / dx_i) (infinity
    /// at rest or when not known), from which the launcher takes a CFL per phase.
    pub dt_convective: f64,
    /// Fluid: its other bounds, min(viscous limit, `fluid.time.dt_max`) (infinity when not
    /// known).
    pub dt_viscous: f64,
    /// Why a FAILED report failed (UTF-8, zero padded).
    pub message: [u8; MESSAGE_LEN],
}

impl Default for Status {
    fn default() -> Self {
        Status {
            header: Header::default(),
            report: 0,
            role: 0,
            answers: 0,
            _pad: 0,
            dt_limit: f64::INFINITY,
            compute_s: 0.0,
            wait_s: 0.0,
            substeps: 0,
            markers: 0,
            broken_bonds: 0,
            health: [0.0; 4],
            load: [0.0; 3],
            dt_convective: f64::INFINITY,
            dt_viscous: f64::INFINITY,
            message: [0; MESSAGE_LEN],
        }
    }
}

impl Status {
    /// Stores `text` in `message`, cut at a character boundary to fit.
    pub fn set_message(&mut self, text: &str) {
        self.message = [0; MESSAGE_LEN];
        let mut n = text.len().min(MESSAGE_LEN);
        while !text.is_char_boundary(n) {
            n -= 1;
        }
        self.message[..n].copy_from_slice(&text.as_bytes()[..n]);
    }

    /// The message as text.
    pub fn message_text(&self) -> String {
        let n = self
            .message
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(MESSAGE_LEN);
        String::from_utf8_lossy(&self.message[..n]).into_owned()
    }
}

/// The name of a role for messages.
pub fn role_name(role: u32) -> &'static str {
    match role {
        role::FLUID => "fluid",
        role::SOLID => "solid",
        _ => "unknown",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_as_documented() {
        assert_eq!(std::mem::size_of::<Marker>(), 232);
        assert_eq!(std::mem::offset_of!(Marker, area_vector), 144);
        assert_eq!(std::mem::offset_of!(Marker, pressure_point), 168);
        assert_eq!(std::mem::offset_of!(Marker, surface_offset), 208);
        assert_eq!(std::mem::offset_of!(Marker, id), 216);
        assert_eq!(std::mem::align_of::<Marker>(), 8);
        assert_eq!(std::mem::size_of::<Traction>(), 64);
        assert_eq!(std::mem::size_of::<Header>(), 56);
        assert_eq!(std::mem::size_of::<Control>(), 72);
        assert_eq!(std::mem::size_of::<Status>(), 448);
        assert_eq!(std::mem::offset_of!(Header, protocol), 0);
        assert_eq!(std::mem::offset_of!(Header, run_id), 8);
        assert_eq!(std::mem::offset_of!(Header, count), 48);
        assert_eq!(std::mem::offset_of!(Control, command), 56);
        assert_eq!(std::mem::offset_of!(Status, dt_limit), 72);
        assert_eq!(std::mem::offset_of!(Status, health), 120);
        assert_eq!(std::mem::offset_of!(Status, load), 152);
        assert_eq!(std::mem::offset_of!(Status, dt_convective), 176);
        assert_eq!(std::mem::offset_of!(Status, dt_viscous), 184);
        assert_eq!(std::mem::offset_of!(Status, message), 192);
        assert_eq!(std::mem::offset_of!(Traction, id), 56);
    }

    #[test]
    fn status_message_round_trips_and_is_cut_at_a_char_boundary() {
        let mut s = Status::default();
        s.set_message("added-mass instability");
        assert_eq!(s.message_text(), "added-mass instability");
        let long = "é".repeat(200);
        s.set_message(&long);
        assert_eq!(s.message_text().len(), 256);
    }
}
