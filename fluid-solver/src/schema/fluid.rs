//! `[fluid]`: the incompressible flow of a case (SPEC §1).
//!
//! ```toml
//! [fluid]
//! re = 500.0                      # or nu = 0.002 (exactly one of the two)
//! threads = 2                     # 0: all cores
//! [fluid.grid]
//! n = [64, 32, 64]
//! l = [1.0, 0.5, 1.0]
//! [fluid.bc]                      # one table per face
//! x_lo = { type = "periodic" }
//! x_hi = { type = "periodic" }
//! y_lo = { type = "periodic" }
//! y_hi = { type = "periodic" }
//! z_lo = { type = "wall" }        # optional velocity = [ux, uy, 0]
//! z_hi = { type = "free-slip" }   # also "inflow" (velocity = [..]) and "outflow"
//! [fluid.drive]
//! type = "bulk-velocity"          # or "pressure-gradient" (gradient = [..]) or "none"
//! axis = "x"
//! velocity = 1.0
//! [fluid.time]
//! cfl = 0.9                       # dt = cfl * min(dx / max|u|, viscous limit)
//! dt_every = 1                    # recompute dt every this many steps
//! dt_min = 1e-9                   # below: the run stops (dt collapse)
//! # dt = 1e-3                     # a fixed dt instead of the CFL rule
//! diffusion = "explicit"          # or "implicit": Crank-Nicolson, no viscous dt limit
//! [fluid.init]
//! type = "laminar"                # "rest", "uniform", "taylor-green", "laminar"
//! [fluid.checks]
//! div_tol = 1e-10                 # max|div u| dx / u_ref above this stops the run
//! ```

use coupler_proto::case::{Problems, Validate, key};
use serde::{Deserialize, Serialize};

/// The `[fluid]` table of a case.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluidSection {
    /// Cell counts and domain lengths.
    pub grid: GridSpec,
    /// Reynolds number U L / nu (nu = 1 / re). Exactly one of `re` and `nu`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub re: Option<f64>,
    /// Kinematic viscosity. Exactly one of `re` and `nu`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nu: Option<f64>,
    /// Boundary condition of each of the six faces.
    pub bc: BcSpec,
    /// How the flow is driven.
    #[serde(default)]
    pub drive: DriveSpec,
    /// Time-step control.
    #[serde(default)]
    pub time: TimeSpec,
    /// Initial velocity field.
    #[serde(default)]
    pub init: InitSpec,
    /// Health checks (run every `run.check_every` steps).
    #[serde(default)]
    pub checks: ChecksSpec,
    /// Worker threads of the fluid solver; 0 means one per core.
    #[serde(default)]
    pub threads: usize,
    /// Immersed bodies (multi-direct forcing), if any.
    #[serde(default)]
    pub ibm: Option<super::ibm::IbmSection>,
}

impl Default for FluidSection {
    /// A fully periodic unit box of 16^3 cells at rest, Re = 100.
    fn default() -> Self {
        FluidSection {
            grid: GridSpec {
                n: [16, 16, 16],
                l: [1.0, 1.0, 1.0],
            },
            re: Some(100.0),
            nu: None,
            bc: BcSpec::periodic(),
            drive: DriveSpec::default(),
            time: TimeSpec::default(),
            init: InitSpec::default(),
            checks: ChecksSpec::default(),
            threads: 0,
            ibm: None,
        }
    }
}

impl FluidSection {
    /// The kinematic viscosity, from `nu` or `1 / re` (call after validation).
    pub fn viscosity(&self) -> f64 {
        match (self.nu, self.re) {
            (Some(nu), _) => nu,
            (None, Some(re)) => 1.0 / re,
            (None, None) => f64::NAN,
        }
    }
}

/// `[fluid.grid]`: a uniform grid of `n` cells over a box `[0, l]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Cell counts per axis.
    pub n: [usize; 3],
    /// Domain lengths per axis.
    pub l: [f64; 3],
}

/// An axis name in a case file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum AxisName {
    /// x (index 0).
    #[default]
    X,
    /// y (index 1).
    Y,
    /// z (index 2).
    Z,
}

impl AxisName {
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            AxisName::X => 0,
            AxisName::Y => 1,
            AxisName::Z => 2,
        }
    }
}

/// The boundary condition of one face.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum FaceBcSpec {
    /// Periodic (both faces of the axis must say so).
    Periodic,
    /// No-slip wall, optionally moving tangentially with `velocity`.
    Wall {
        /// Wall velocity; its normal component must be 0.
        #[serde(default)]
        velocity: [f64; 3],
    },
    /// Zero normal velocity, zero shear.
    FreeSlip,
    /// Prescribed velocity (normal and tangential).
    Inflow {
        /// The inflow velocity.
        velocity: [f64; 3],
    },
    /// Zero-gradient velocity, zero pressure.
    Outflow,
}

/// `[fluid.bc]`: one condition per face.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcSpec {
    /// Face x = 0.
    pub x_lo: FaceBcSpec,
    /// Face x = lx.
    pub x_hi: FaceBcSpec,
    /// Face y = 0.
    pub y_lo: FaceBcSpec,
    /// Face y = ly.
    pub y_hi: FaceBcSpec,
    /// Face z = 0.
    pub z_lo: FaceBcSpec,
    /// Face z = lz.
    pub z_hi: FaceBcSpec,
}

impl BcSpec {
    /// Periodic on every face.
    pub fn periodic() -> BcSpec {
        BcSpec::from_faces([[FaceBcSpec::Periodic; 2]; 3])
    }

    /// From `[axis][lower = 0, upper = 1]`.
    pub fn from_faces(f: [[FaceBcSpec; 2]; 3]) -> BcSpec {
        BcSpec {
            x_lo: f[0][0],
            x_hi: f[0][1],
            y_lo: f[1][0],
            y_hi: f[1][1],
            z_lo: f[2][0],
            z_hi: f[2][1],
        }
    }

    /// As `[axis][lower = 0, upper = 1]`.
    pub fn faces(&self) -> [[FaceBcSpec; 2]; 3] {
        [
            [self.x_lo, self.x_hi],
            [self.y_lo, self.y_hi],
            [self.z_lo, self.z_hi],
        ]
    }
}

/// `[fluid.drive]`: what drives the flow.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum DriveSpec {
    /// Nothing (decaying flows, moving walls, inflow).
    #[default]
    None,
    /// A constant body force `-dp/dx_i = gradient[i]` (the mean pressure drop per length).
    PressureGradient {
        /// The driving force per unit volume along each axis.
        gradient: [f64; 3],
    },
    /// The mean pressure gradient is adjusted every substep so that the bulk velocity along
    /// `axis` (a periodic axis) stays `velocity`.
    BulkVelocity {
        /// The flow direction.
        axis: AxisName,
        /// The bulk (volume-mean) velocity.
        velocity: f64,
    },
}

/// `[fluid.time]`: time-step control.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeSpec {
    /// CFL number: dt = cfl min(dx / max|u|, viscous limit), 0 < cfl <= 1.
    pub cfl: f64,
    /// A fixed time step instead of the CFL rule.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// Largest time step allowed (also the step of a flow at rest without viscosity limit).
    pub dt_max: f64,
    /// Recompute dt every this many steps.
    pub dt_every: u64,
    /// A CFL time step below this stops the run (dt collapse).
    pub dt_min: f64,
    /// How the viscous term is advanced.
    pub diffusion: Diffusion,
}

/// `[fluid.time] diffusion`: how the viscous term is advanced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Diffusion {
    /// With the convection in RK3 (SPEC §1): dt is bounded by the viscous limit too.
    #[default]
    Explicit,
    /// Crank-Nicolson inside each RK3 substep (CaNS's implicit diffusion): dt is bounded by
    /// the convective CFL alone. x and y faces must not be outflows.
    Implicit,
}

impl Default for TimeSpec {
    fn default() -> Self {
        TimeSpec {
            cfl: 0.9,
            dt: None,
            dt_max: 1.0,
            dt_every: 1,
            dt_min: 1e-9,
            diffusion: Diffusion::Explicit,
        }
    }
}

/// `[fluid.init]`: the initial velocity (the pressure starts at 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum InitSpec {
    /// u = 0.
    #[default]
    Rest,
    /// A uniform velocity.
    Uniform {
        /// The velocity.
        velocity: [f64; 3],
    },
    /// The 2D Taylor-Green vortex in the x-y plane on a 2 pi periodic box:
    /// u = a sin x cos y, v = -a cos x sin y.
    TaylorGreen {
        /// Amplitude a.
        #[serde(default = "one")]
        amplitude: f64,
    },
    /// The laminar profile of the walls along `wall_axis` with bulk velocity `velocity` along
    /// `axis` (a parabola; a half parabola when one of the two faces is free-slip), plus
    /// optional random noise of relative amplitude `noise`.
    Laminar {
        /// Flow direction.
        axis: AxisName,
        /// The axis normal to the walls.
        wall_axis: AxisName,
        /// Bulk velocity.
        velocity: f64,
        /// Relative amplitude of a deterministic pseudo-random perturbation.
        #[serde(default)]
        noise: f64,
    },
}

fn one() -> f64 {
    1.0
}

/// `[fluid.checks]`: thresholds of the health checks.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChecksSpec {
    /// Largest allowed max|div u| dx / u_ref after a step.
    pub div_tol: f64,
    /// Reference velocity U of the divergence check.
    pub u_ref: f64,
}

impl Default for ChecksSpec {
    fn default() -> Self {
        ChecksSpec {
            div_tol: 1e-10,
            u_ref: 1.0,
        }
    }
}

fn vec_finite(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Validate for FluidSection {
    fn validate(&self, prefix: &str, p: &mut Problems) {
        let g = &self.grid;
        p.check(
            g.n.iter().all(|&n| (1..=1 << 14).contains(&n)),
            key(prefix, "grid.n"),
            g.n,
            "three cell counts in 1..=16384",
        );
        p.check(
            g.l.iter().all(|&l| l.is_finite() && l > 0.0),
            key(prefix, "grid.l"),
            g.l,
            "three finite lengths > 0",
        );
        match (self.re, self.nu) {
            (Some(re), None) => {
                p.positive(key(prefix, "re"), re);
            }
            (None, Some(nu)) => {
                p.positive(key(prefix, "nu"), nu);
            }
            (Some(_), Some(_)) => p.push(
                key(prefix, "re / nu"),
                "both given",
                "exactly one of re and nu",
            ),
            (None, None) => p.push(
                key(prefix, "re / nu"),
                "both absent",
                "exactly one of re and nu",
            ),
        }
        let faces = self.bc.faces();
        let names = [["x_lo", "x_hi"], ["y_lo", "y_hi"], ["z_lo", "z_hi"]];
        for a in 0..3 {
            let per = [
                faces[a][0] == FaceBcSpec::Periodic,
                faces[a][1] == FaceBcSpec::Periodic,
            ];
            if per[0] != per[1] {
                let s = if per[0] { 1 } else { 0 };
                p.push(
                    key(prefix, &format!("bc.{}.type", names[a][s])),
                    format!("{:?}", kind_name(&faces[a][s])),
                    format!(
                        "\"periodic\", since {} is periodic (periodic faces come in pairs)",
                        names[a][1 - s]
                    ),
                );
            }
            for s in 0..2 {
                let k = key(prefix, &format!("bc.{}.velocity", names[a][s]));
                match faces[a][s] {
                    FaceBcSpec::Wall { velocity }
                        if p.check(vec_finite(&velocity), &k, velocity, "three finite numbers") =>
                    {
                        p.check(
                            velocity[a] == 0.0,
                            &k,
                            velocity,
                            format!(
                                "a tangential wall velocity: component {a} (normal to the face) = 0"
                            ),
                        );
                    }
                    FaceBcSpec::Inflow { velocity } => {
                        p.check(vec_finite(&velocity), &k, velocity, "three finite numbers");
                    }
                    _ => {}
                }
            }
        }
        match self.drive {
            DriveSpec::None => {}
            DriveSpec::PressureGradient { gradient } => {
                p.check(
                    vec_finite(&gradient),
                    key(prefix, "drive.gradient"),
                    gradient,
                    "three finite numbers",
                );
            }
            DriveSpec::BulkVelocity { axis, velocity } => {
                p.check(
                    velocity.is_finite(),
                    key(prefix, "drive.velocity"),
                    velocity,
                    "a finite number",
                );
                let a = axis.index();
                p.check(
                    faces[a][0] == FaceBcSpec::Periodic,
                    key(prefix, "drive.axis"),
                    ["x", "y", "z"][a],
                    "a periodic axis (the bulk velocity is kept along a periodic direction)",
                );
            }
        }
        let t = &self.time;
        p.check(
            t.cfl.is_finite() && t.cfl > 0.0 && t.cfl <= 1.0,
            key(prefix, "time.cfl"),
            t.cfl,
            "a number in (0, 1]",
        );
        if let Some(dt) = t.dt {
            p.positive(key(prefix, "time.dt"), dt);
        }
        p.positive(key(prefix, "time.dt_max"), t.dt_max);
        if t.diffusion == Diffusion::Implicit {
            for (a, name) in ["x", "y"].iter().enumerate() {
                for (s, side) in ["lo", "hi"].iter().enumerate() {
                    p.check(
                        faces[a][s] != FaceBcSpec::Outflow,
                        key(prefix, "time.diffusion"),
                        "implicit",
                        format!(
                            "\"explicit\" with an outflow on {name}_{side} (implicit diffusion takes outflows on z only)"
                        ),
                    );
                }
            }
        }
        p.positive(key(prefix, "time.dt_min"), t.dt_min);
        p.check(
            t.dt_every > 0,
            key(prefix, "time.dt_every"),
            t.dt_every,
            "at least 1",
        );
        match self.init {
            InitSpec::Rest => {}
            InitSpec::Uniform { velocity } => {
                p.check(
                    vec_finite(&velocity),
                    key(prefix, "init.velocity"),
                    velocity,
                    "three finite numbers",
                );
            }
            InitSpec::TaylorGreen { amplitude } => {
                p.check(
                    amplitude.is_finite(),
                    key(prefix, "init.amplitude"),
                    amplitude,
                    "a finite number",
                );
            }
            InitSpec::Laminar {
                axis,
                wall_axis,
                velocity,
                noise,
            } => {
                p.check(
                    velocity.is_finite(),
                    key(prefix, "init.velocity"),
                    velocity,
                    "a finite number",
                );
                p.non_negative(key(prefix, "init.noise"), noise);
                if p.check(
                    axis != wall_axis,
                    key(prefix, "init.wall_axis"),
                    wall_axis,
                    format!("an axis other than init.axis = {axis:?}"),
                ) {
                    let w = wall_axis.index();
                    let walled = |f: &FaceBcSpec| matches!(f, FaceBcSpec::Wall { .. });
                    p.check(
                        walled(&faces[w][0]) || walled(&faces[w][1]),
                        key(prefix, "init.wall_axis"),
                        wall_axis,
                        "an axis with a wall on at least one face",
                    );
                }
            }
        }
        p.positive(key(prefix, "checks.div_tol"), self.checks.div_tol);
        p.positive(key(prefix, "checks.u_ref"), self.checks.u_ref);
        p.check(
            self.threads <= 1024,
            key(prefix, "threads"),
            self.threads,
            "0 (one per core) or a thread count up to 1024",
        );
        if let Some(ibm) = &self.ibm {
            ibm.validate(&key(prefix, "ibm"), p);
        }
    }
}

fn kind_name(f: &FaceBcSpec) -> &'static str {
    match f {
        FaceBcSpec::Periodic => "periodic",
        FaceBcSpec::Wall { .. } => "wall",
        FaceBcSpec::FreeSlip => "free-slip",
        FaceBcSpec::Inflow { .. } => "inflow",
        FaceBcSpec::Outflow => "outflow",
    }
}
