//! Rigid bodies given to the fluid without a solid solver: their markers and their motion.
//!
//! A body produces the same [`Marker`] records the solid solver publishes (position, velocity,
//! acceleration, frame, area, volume, flags), so the forcing and the probes do not know where
//! their markers come from.

use crate::grid::Grid;
use crate::schema::ibm::{BodyKind, BodySection, MotionKind};
use coupler_proto::messages::{MARKER_FORCED, Marker};
use std::path::Path;

/// Why a body could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BodyError {
    /// The marker file could not be read.
    #[error("cannot read marker file {path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A line of the marker file is malformed.
    #[error("{path}:{line}: {message}")]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// The geometry of a rigid body, relative to its reference point.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A sphere of this diameter.
    Sphere {
        /// D.
        diameter: f64,
    },
    /// An infinite cylinder along `axis`.
    Cylinder {
        /// D.
        diameter: f64,
        /// 0, 1, 2.
        axis: usize,
    },
    /// An axis-aligned plane with `normal` into the solid half space.
    Plane {
        /// Coordinate direction into the solid.
        normal: [f64; 3],
    },
    /// Markers from a file: (offset from the reference point, normal into the solid, area,
    /// volume).
    Markers(Vec<MarkerSpec>),
}

/// One marker of a template or file: (position, normal into the solid, area, volume).
pub type MarkerSpec = ([f64; 3], [f64; 3], f64, f64);

/// A prescribed rigid motion (no rotation of the geometry).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// At rest.
    Fixed,
    /// x(t) = x0 + v t.
    Translate([f64; 3]),
    /// x(t) = x0 + A sin(2 pi f t).
    Oscillate {
        /// A.
        amplitude: [f64; 3],
        /// f.
        frequency: f64,
    },
}

impl Motion {
    /// Displacement, velocity and acceleration of the reference point at time `t`.
    pub fn kinematics(&self, t: f64) -> ([f64; 3], [f64; 3], [f64; 3]) {
        match *self {
            Motion::Fixed => ([0.0; 3], [0.0; 3], [0.0; 3]),
            Motion::Translate(v) => (v.map(|v| v * t), v, [0.0; 3]),
            Motion::Oscillate {
                amplitude,
                frequency,
            } => {
                let w = 2.0 * std::f64::consts::PI * frequency;
                let (s, c) = (w * t).sin_cos();
                (
                    amplitude.map(|a| a * s),
                    amplitude.map(|a| a * w * c),
                    amplitude.map(|a| -a * w * w * s),
                )
            }
        }
    }
}

/// A rigid body: shape, reference point at t = 0, motion, and its marker template.
#[derive(Debug, Clone)]
pub struct RigidBody {
    /// Name for output.
    pub name: String,
    /// The shape.
    pub shape: Shape,
    /// Reference point (centre) at t = 0.
    pub center: [f64; 3],
    /// The motion.
    pub motion: Motion,
    /// A velocity added to every marker without moving it (sliding wall).
    pub surface_velocity: [f64; 3],
    /// Markers at t = 0 relative to `center`, on the surface: (offset, n_in, area, volume).
    template: Vec<MarkerSpec>,
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalise(a: [f64; 3]) -> [f64; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    a.map(|x| x / n)
}

/// A unit tangent perpendicular to `n` (and `b = n x t`), deterministic.
pub fn frame(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let helper = if n[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let t = normalise(cross(helper, n));
    (t, cross(n, t))
}

impl RigidBody {
    /// Builds a body from its case entry; `retraction` is in units of dx; `case_dir` resolves
    /// marker files.
    pub fn from_section(
        s: &BodySection,
        index: usize,
        grid: &Grid,
        retraction: f64,
        case_dir: &Path,
    ) -> Result<RigidBody, BodyError> {
        let shape = match s.kind {
            BodyKind::Sphere => Shape::Sphere {
                diameter: s.diameter.unwrap_or(1.0),
            },
            BodyKind::Cylinder => Shape::Cylinder {
                diameter: s.diameter.unwrap_or(1.0),
                axis: match s.axis.as_deref() {
                    Some("x") => 0,
                    Some("y") => 1,
                    _ => 2,
                },
            },
            BodyKind::Plane => Shape::Plane {
                normal: s.normal.unwrap_or([0.0, 0.0, -1.0]),
            },
            BodyKind::File => {
                let path = case_dir.join(s.file.as_deref().unwrap_or(""));
                Shape::Markers(read_marker_file(&path)?)
            }
        };
        let motion = match s.motion {
            MotionKind::Fixed => Motion::Fixed,
            MotionKind::Translate => Motion::Translate(s.velocity.unwrap_or([0.0; 3])),
            MotionKind::Oscillate => Motion::Oscillate {
                amplitude: s.amplitude.unwrap_or([0.0; 3]),
                frequency: s.frequency.unwrap_or(1.0),
            },
        };
        Ok(RigidBody::new(
            s.name.clone().unwrap_or_else(|| format!("body{index}")),
            shape,
            s.center,
            motion,
            s.surface_velocity.unwrap_or([0.0; 3]),
            grid,
            retraction,
        ))
    }

    /// A body with markers spaced about dx on its surface. The markers stay on the surface (the
    /// probes' root); the forcing moves its stencils `retraction * dx` inward (Breugem 2012),
    /// so the marker count and volumes are those of the retracted surface: the areas share the
    /// nominal surface, the volumes the retracted one times dx (a shell one cell thick).
    pub fn new(
        name: String,
        shape: Shape,
        center: [f64; 3],
        motion: Motion,
        surface_velocity: [f64; 3],
        grid: &Grid,
        retraction: f64,
    ) -> RigidBody {
        let dx = grid.d[0];
        let rd = retraction * dx;
        let mut template = Vec::new();
        match &shape {
            Shape::Sphere { diameter } => {
                let dm = (diameter - 2.0 * rd).max(dx);
                let n = ((std::f64::consts::PI * dm * dm / (dx * dx)).round() as usize).max(1);
                let area = std::f64::consts::PI * diameter * diameter / n as f64;
                let volume = std::f64::consts::PI * dm * dm / n as f64 * dx;
                // Fibonacci (golden-angle) points: nearly uniform spacing.
                let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
                for m in 0..n {
                    let z = 1.0 - (2.0 * m as f64 + 1.0) / n as f64;
                    let r = (1.0 - z * z).max(0.0).sqrt();
                    let th = golden * m as f64;
                    let dir = [r * th.cos(), r * th.sin(), z];
                    template.push((
                        dir.map(|c| 0.5 * diameter * c),
                        dir.map(|c| -c),
                        area,
                        volume,
                    ));
                }
            }
            Shape::Cylinder { diameter, axis } => {
                let a = *axis;
                let (b, c) = ((a + 1) % 3, (a + 2) % 3);
                let dm = (diameter - 2.0 * rd).max(dx);
                let nl = grid.n[a];
                let dl = grid.l[a] / nl as f64;
                let nt = ((std::f64::consts::PI * dm / dx).round() as usize).max(3);
                let area = std::f64::consts::PI * diameter / nt as f64 * dl;
                let volume = std::f64::consts::PI * dm / nt as f64 * dl * dx;
                for l in 0..nl {
                    for m in 0..nt {
                        let th = 2.0 * std::f64::consts::PI * (m as f64 + 0.5 * (l % 2) as f64)
                            / nt as f64;
                        let mut dir = [0.0; 3];
                        dir[b] = th.cos();
                        dir[c] = th.sin();
                        let mut off = dir.map(|x| 0.5 * diameter * x);
                        // Along the axis, relative to the centre: cell-centre positions.
                        off[a] = (l as f64 + 0.5) * dl - center[a];
                        template.push((off, dir.map(|x| -x), area, volume));
                    }
                }
            }
            Shape::Plane { normal } => {
                let a = normal.iter().position(|c| c.abs() == 1.0).unwrap_or(2);
                let (b, c) = ((a + 1) % 3, (a + 2) % 3);
                let area = grid.d[b] * grid.d[c];
                for jc in 0..grid.n[c] {
                    for jb in 0..grid.n[b] {
                        let mut off = [0.0; 3];
                        off[b] = (jb as f64 + 0.5) * grid.d[b] - center[b];
                        off[c] = (jc as f64 + 0.5) * grid.d[c] - center[c];
                        template.push((off, *normal, area, area * grid.d[a]));
                    }
                }
            }
            Shape::Markers(list) => {
                for &(x, n, area, volume) in list {
                    let n = normalise(n);
                    template.push((x, n, area, volume));
                }
            }
        }
        RigidBody {
            name,
            shape,
            center,
            motion,
            surface_velocity,
            template,
        }
    }

    /// Number of markers.
    pub fn len(&self) -> usize {
        self.template.len()
    }

    /// True when the body has no markers.
    pub fn is_empty(&self) -> bool {
        self.template.is_empty()
    }

    /// The reference point at time `t`.
    pub fn center_at(&self, t: f64) -> [f64; 3] {
        let (d, _, _) = self.motion.kinematics(t);
        [
            self.center[0] + d[0],
            self.center[1] + d[1],
            self.center[2] + d[2],
        ]
    }

    /// Writes the markers at time `t` into `out` (which must hold [`RigidBody::len`] records);
    /// ids start at `first_id`.
    pub fn markers_at(&self, t: f64, first_id: u64, out: &mut [Marker]) {
        assert_eq!(out.len(), self.template.len());
        let (d, v, a) = self.motion.kinematics(t);
        for (m, (o, &(off, n, area, volume))) in
            out.iter_mut().zip(self.template.iter()).enumerate()
        {
            let (tangent, binormal) = frame(n);
            let position = std::array::from_fn(|c| self.center[c] + d[c] + off[c]);
            *o = Marker {
                position,
                velocity: std::array::from_fn(|c| v[c] + self.surface_velocity[c]),
                acceleration: a,
                normal: n,
                tangent,
                binormal,
                area_vector: n.map(|c| -area * c),
                pressure_point: position,
                area,
                volume,
                surface_offset: 0.0,
                id: first_id + m as u64,
                flags: MARKER_FORCED,
                _pad: 0,
            };
        }
    }

    /// The solid volume per unit length (cylinder, plane: per unit area) or volume (sphere);
    /// `None` for file bodies and planes, whose volume the markers do not define.
    pub fn volume(&self, grid: &Grid) -> Option<f64> {
        match self.shape {
            Shape::Sphere { diameter } => Some(std::f64::consts::PI * diameter.powi(3) / 6.0),
            Shape::Cylinder { diameter, axis } => {
                Some(std::f64::consts::PI * diameter * diameter / 4.0 * grid.l[axis])
            }
            _ => None,
        }
    }

    /// Whether the point `x` lies inside the body at time `t` (with periodic images on periodic
    /// axes); always false for file bodies.
    pub fn contains(&self, grid: &Grid, x: [f64; 3], t: f64) -> bool {
        let c = self.center_at(t);
        let mut r = [0.0; 3];
        for a in 0..3 {
            r[a] = x[a] - c[a];
            if grid.periodic[a] {
                r[a] -= grid.l[a] * (r[a] / grid.l[a]).round();
            }
        }
        match self.shape {
            Shape::Sphere { diameter } => {
                r[0] * r[0] + r[1] * r[1] + r[2] * r[2] < 0.25 * diameter * diameter
            }
            Shape::Cylinder { diameter, axis } => {
                let (b, cc) = ((axis + 1) % 3, (axis + 2) % 3);
                r[b] * r[b] + r[cc] * r[cc] < 0.25 * diameter * diameter
            }
            Shape::Plane { normal } => {
                let a = normal.iter().position(|c| c.abs() == 1.0).unwrap_or(2);
                // Without images: the solid side is the half space the normal points into.
                (x[a] - c[a]) * normal[a] > 0.0
            }
            Shape::Markers(_) => false,
        }
    }
}

/// Reads `x y z nx ny nz area volume` lines (`#` comments, blank lines skipped).
pub fn read_marker_file(path: &Path) -> Result<Vec<MarkerSpec>, BodyError> {
    let text = std::fs::read_to_string(path).map_err(|source| BodyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let err = |message: String| BodyError::Format {
            path: path.to_path_buf(),
            line: ln + 1,
            message,
        };
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|w| {
                w.parse::<f64>()
                    .map_err(|_| err(format!("`{w}` is not a number")))
            })
            .collect::<Result<_, _>>()?;
        if v.len() != 8 {
            return Err(err(format!(
                "{} columns, expected 8: x y z nx ny nz area volume",
                v.len()
            )));
        }
        let n2 = v[3] * v[3] + v[4] * v[4] + v[5] * v[5];
        if n2 <= 0.0 || !v.iter().all(|x| x.is_finite()) || v[6] <= 0.0 || v[7] <= 0.0 {
            return Err(err(
                "expected finite values, a non-zero normal, area > 0 and volume > 0".into(),
            ));
        }
        out.push(([v[0], v[1], v[2]], [v[3], v[4], v[5]], v[6], v[7]));
    }
    if out.is_empty() {
        return Err(BodyError::Format {
            path: path.to_path_buf(),
            line: 0,
            message: "no markers".into(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_markers_cover_the_surface() {
        let g = Grid::new([32; 3], [2.0; 3], [true; 3]);
        let b = RigidBody::new(
            "s".into(),
            Shape::Sphere { diameter: 1.0 },
            [1.0; 3],
            Motion::Fixed,
            [0.0; 3],
            &g,
            0.3,
        );
        let mut m = vec![Marker::default(); b.len()];
        b.markers_at(0.0, 0, &mut m);
        let area: f64 = m.iter().map(|m| m.area).sum();
        assert!((area - std::f64::consts::PI).abs() < 1e-12);
        let r_expect = 0.5;
        for m in &m {
            let r: f64 = (0..3)
                .map(|a| (m.position[a] - 1.0).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!((r - r_expect).abs() < 1e-12);
            // Normal into the solid points to the centre.
            let dot: f64 = (0..3).map(|a| m.normal[a] * (1.0 - m.position[a])).sum();
            assert!((dot - r).abs() < 1e-12);
        }
    }

    #[test]
    fn marker_files_are_read_and_bad_lines_named() {
        let dir = std::env::temp_dir().join(format!("ibm-markers-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.txt");
        std::fs::write(&good, "# x y z nx ny nz area volume\n0.1 0 0  -2 0 0  0.5 0.01\n\n0 0.1 0 0 -1 0 0.5 0.01 # c\n").unwrap();
        let m = read_marker_file(&good).unwrap();
        assert_eq!(m.len(), 2);
        let g = Grid::new([8; 3], [1.0; 3], [true; 3]);
        let b = RigidBody::new(
            "f".into(),
            Shape::Markers(m),
            [0.5; 3],
            Motion::Fixed,
            [0.0; 3],
            &g,
            0.3,
        );
        let mut out = vec![Marker::default(); 2];
        b.markers_at(0.0, 10, &mut out);
        assert_eq!(out[0].normal, [-1.0, 0.0, 0.0]);
        assert_eq!(out[0].position, [0.6, 0.5, 0.5]);
        assert_eq!(out[1].id, 11);
        let bad = dir.join("bad.txt");
        std::fs::write(&bad, "0 0 0 1 0 0 0.5\n").unwrap();
        let e = read_marker_file(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.txt:1: 7 columns, expected 8"), "{e}");
        std::fs::write(&bad, "0 0 0 0 0 0 0.5 0.1\n").unwrap();
        let e = read_marker_file(&bad).unwrap_err().to_string();
        assert!(e.contains("non-zero normal"), "{e}");
    }

    #[test]
    fn oscillation_kinematics_are_consistent() {
        let m = Motion::Oscillate {
            amplitude: [0.1, 0.0, 0.2],
            frequency: 0.7,
        };
        let h = 1e-5;
        let (x1, v, a) = m.kinematics(0.3);
        let (x0, v0, _) = m.kinematics(0.3 - h);
        let (x2, v2, _) = m.kinematics(0.3 + h);
        for c in 0..3 {
            assert!(((x2[c] - x0[c]) / (2.0 * h) - v[c]).abs() < 1e-8);
            assert!(((v2[c] - v0[c]) / (2.0 * h) - a[c]).abs() < 1e-6);
            let _ = x1;
        }
    }
}
