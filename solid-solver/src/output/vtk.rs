//! VTK XML PolyData particle files (`.vtp`, points + point data) and a `.pvd` time series
//! that ParaView opens (File > Open > `solid.pvd`, then a Point Gaussian representation).

use super::write_atomic;
use crate::solid::Solid;
use crate::stress::von_mises;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Writes one `.vtp` with the current positions and the fields displacement, velocity, damage,
/// stress (symmetric, xx yy zz xy yz xz), von_mises, interface and id.
pub fn write_vtp(solid: &mut Solid, path: &Path) -> std::io::Result<()> {
    solid.update_interface();
    let n = solid.len();
    let mut s = String::with_capacity(n * 200);
    let _ = write!(
        s,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"0.1\" byte_order=\"LittleEndian\">\n<PolyData>\n<Piece NumberOfPoints=\"{n}\" NumberOfVerts=\"{n}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">\n<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n"
    );
    for c in 0..n {
        let x = solid.position(c);
        let _ = writeln!(s, "{:e} {:e} {:e}", x[0], x[1], x[2]);
    }
    s.push_str(
        "</DataArray>\n</Points>\n<PointData Scalars=\"damage\" Vectors=\"displacement\">\n",
    );
    let vec3 = |s: &mut String, name: &str, f: &dyn Fn(usize) -> [f64; 3]| {
        let _ = writeln!(
            s,
            "<DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"3\" format=\"ascii\">"
        );
        for c in 0..n {
            let v = f(c);
            let _ = writeln!(s, "{:e} {:e} {:e}", v[0], v[1], v[2]);
        }
        s.push_str("</DataArray>\n");
    };
    vec3(&mut s, "displacement", &|c| solid.displacement(c));
    vec3(&mut s, "velocity", &|c| solid.velocity(c));
    let _ = writeln!(
        s,
        "<DataArray type=\"Float64\" Name=\"damage\" format=\"ascii\">"
    );
    for c in 0..n {
        let _ = writeln!(s, "{:e}", solid.damage(c));
    }
    s.push_str("</DataArray>\n<DataArray type=\"Float64\" Name=\"stress\" NumberOfComponents=\"6\" format=\"ascii\">\n");
    let stress: Vec<[f64; 6]> = (0..n).map(|c| solid.stress(c)).collect();
    for t in &stress {
        let _ = writeln!(
            s,
            "{:e} {:e} {:e} {:e} {:e} {:e}",
            t[0], t[1], t[2], t[3], t[4], t[5]
        );
    }
    s.push_str("</DataArray>\n<DataArray type=\"Float64\" Name=\"von_mises\" format=\"ascii\">\n");
    for t in &stress {
        let _ = writeln!(s, "{:e}", von_mises(t));
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int32\" Name=\"interface\" format=\"ascii\">\n");
    for c in 0..n {
        let _ = writeln!(s, "{}", solid.is_interface(c) as i32);
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int64\" Name=\"id\" format=\"ascii\">\n");
    for c in 0..n {
        let _ = writeln!(s, "{c}");
    }
    s.push_str("</DataArray>\n</PointData>\n<Verts>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
    for c in 0..n {
        let _ = writeln!(s, "{c}");
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
    for c in 0..n {
        let _ = writeln!(s, "{}", c + 1);
    }
    s.push_str("</DataArray>\n</Verts>\n</Piece>\n</PolyData>\n</VTKFile>\n");
    write_atomic(path, s.as_bytes())
}

/// A `.pvd` collection, rewritten (atomically) after every new file.
#[derive(Debug, Clone)]
pub struct Series {
    dir: PathBuf,
    stem: String,
    entries: Vec<(f64, String)>,
}

impl Series {
    /// A series `dir/stem.pvd` of files `dir/stem_NNNNNN.vtp`.
    pub fn new(dir: &Path, stem: &str) -> Series {
        Series {
            dir: dir.to_path_buf(),
            stem: stem.into(),
            entries: vec![],
        }
    }

    /// Writes the solid at `step`, time `t`, and updates the `.pvd`.
    pub fn write(&mut self, solid: &mut Solid, step: u64, t: f64) -> std::io::Result<PathBuf> {
        let name = format!("{}_{step:06}.vtp", self.stem);
        let path = self.dir.join(&name);
        write_vtp(solid, &path)?;
        self.entries.push((t, name));
        let mut s = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n<Collection>\n",
        );
        for (t, f) in &self.entries {
            let _ = writeln!(
                s,
                "<DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{f}\"/>"
            );
        }
        s.push_str("</Collection>\n</VTKFile>\n");
        write_atomic(&self.dir.join(format!("{}.pvd", self.stem)), s.as_bytes())?;
        Ok(path)
    }
}
