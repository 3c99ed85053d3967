//! The plain-old-data records exchanged between the solvers every fluid time step.
//!
//! All types are `#[repr(C)]`, contain only `f64`, `u64` and `u32` fields in the order written,
//! with explicit padding, so their layout is the same in C, C++ or Python (ctypes/numpy).
//! Sizes are checked by tests in this module.

/// Marker flag: the marker receives a fluid force (a fresh crack face whose gap is still below
/// 3 Δf does not; SPEC §3).
pub const MARKER_FORCED: u32 = 1 << 0;
/// Marker flag: the marker lies on a surface created by a crack (A_h = Δs²).
pub const MARKER_CRACK_SURFACE: u32 = 1 << 1;

/// One interface particle of the solid, as a Lagrangian marker of the immersed boundary at t_n.
///
/// Layout (176 bytes, 8-byte aligned): `position[3] velocity[3] acceleration[3] normal[3]
/// tangent[3] binormal[3] area volume` as `f64`, then `id: u64`, `flags: u32`, `_pad: u32`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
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
    /// A_h, the particle's share of the wetted surface.
    pub area: f64,
    /// dV_h, the marker (particle) volume.
    pub volume: f64,
    /// The solid's particle index, echoed back in [`Traction::id`].
    pub id: u64,
    /// Bit set of `MARKER_*` flags.
    pub flags: u32,
    /// Padding to a multiple of 8 bytes; always 0.
    pub _pad: u32,
}

/// The fluid's answer for one marker, in the markers' order.
///
/// Layout (64 bytes): `force[3] traction[3] pressure` as `f64`, then `id: u64`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Traction {
    /// F_h = t_h A_h / dV_h, force per unit volume on the particle (global frame).
    pub force: [f64; 3],
    /// t_h = -p_R n + μ (∇u + ∇uᵀ)|_R · n, traction on the solid (global frame).
    pub traction: [f64; 3],
    /// p_R, the wall pressure extrapolated by the normal probe.
    pub pressure: f64,
    /// The marker's id.
    pub id: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_as_documented() {
        assert_eq!(std::mem::size_of::<Marker>(), 176);
        assert_eq!(std::mem::align_of::<Marker>(), 8);
        assert_eq!(std::mem::size_of::<Traction>(), 64);
    }
}
