//! VTK XML PolyData particle files (`.vtp`, points + point data, raw binary appended) and a
//! `.pvd` time series that ParaView opens (File > Open > `solid.pvd`, then a Point Gaussian
//! representation).

use super::write_atomic;
use crate::solid::Solid;
use crate::stress::von_mises;
use coupler_proto::files::PvdSeries;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One point-data (or points, or verts) array of a `.vtp`: its XML attributes and its
/// little-endian bytes.
struct Array {
    name: &'static str,
    vtk_type: &'static str,
    components: usize,
    bytes: Vec<u8>,
}

impl Array {
    /// `components` values a particle, written as Float32 (ParaView's working precision).
    fn f32s<const K: usize>(name: &'static str, n: usize, f: impl Fn(usize) -> [f64; K]) -> Array {
        let mut bytes = Vec::with_capacity(n * K * 4);
        for c in 0..n {
            for x in f(c) {
                bytes.extend_from_slice(&(x as f32).to_le_bytes());
            }
        }
        Array {
            name,
            vtk_type: "Float32",
            components: K,
            bytes,
        }
    }

    fn i32s(name: &'static str, n: usize, f: impl Fn(usize) -> i32) -> Array {
        let mut bytes = Vec::with_capacity(n * 4);
        for c in 0..n {
            bytes.extend_from_slice(&f(c).to_le_bytes());
        }
        Array {
            name,
            vtk_type: "Int32",
            components: 1,
            bytes,
        }
    }

    /// The `<DataArray .../>` element pointing at `offset` in the appended block.
    fn element(&self, offset: usize) -> String {
        format!(
            "<DataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"appended\" offset=\"{offset}\"/>\n",
            self.vtk_type, self.name, self.components
        )
    }
}

/// The bytes of one `.vtp` with the current positions and the fields displacement, velocity,
/// damage, stress (symmetric, xx yy zz xy yz xz), von_mises, load (the fluid's force on the
/// particle over the last step, F_h dV: its share of the forcing plus, on a moving particle,
/// the inertia of the fluid its volume holds; 0 in a standalone run), max_stretch (the largest
/// stretch of its intact bonds; they break at s0), interface and id. Every array is raw binary
/// (Float32 and Int32) in one appended block, each preceded by its UInt64 byte count: 100 bytes
/// a particle, against about 280 in ASCII, and no text formatting. The interface flags are
/// those of the last detection ([`write_vtp`] and [`Series::write`] detect first).
pub fn vtp_bytes(solid: &Solid) -> Vec<u8> {
    let n = solid.len();
    assert!(n < i32::MAX as usize, "{n} particles do not fit Int32 ids");
    let stress = solid.stresses();
    let points = Array::f32s("Points", n, |c| solid.position(c));
    let data = [
        Array::f32s("displacement", n, |c| solid.displacement(c)),
        Array::f32s("velocity", n, |c| solid.velocity(c)),
        Array::f32s("damage", n, |c| [solid.damage(c)]),
        Array::f32s("stress", n, |c| stress[c]),
        Array::f32s("von_mises", n, |c| [von_mises(&stress[c])]),
        Array::f32s("load", n, |c| solid.fluid_force(c)),
        Array::f32s("max_stretch", n, |c| [solid.max_stretch(c)]),
        Array::i32s("interface", n, |c| solid.is_interface(c) as i32),
        Array::i32s("id", n, |c| c as i32),
    ];
    let verts = [
        Array::i32s("connectivity", n, |c| c as i32),
        Array::i32s("offsets", n, |c| c as i32 + 1),
    ];
    // One pass: each array's element points at the end of the appended block so far, and
    // the array (its UInt64 byte count, then its bytes) goes onto the block.
    let mut xml = String::with_capacity(2048);
    let mut block = Vec::with_capacity(n * 100 + 16 * 8);
    let mut append = |xml: &mut String, a: &Array| {
        xml.push_str(&a.element(block.len()));
        block.extend_from_slice(&(a.bytes.len() as u64).to_le_bytes());
        block.extend_from_slice(&a.bytes);
    };
    let _ = write!(
        xml,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n<PolyData>\n<Piece NumberOfPoints=\"{n}\" NumberOfVerts=\"{n}\" NumberOfLines=\"0\" NumberOfStrips=\"0\" NumberOfPolys=\"0\">\n<Points>\n"
    );
    append(&mut xml, &points);
    xml.push_str("</Points>\n<PointData Scalars=\"damage\" Vectors=\"displacement\">\n");
    for a in &data {
        append(&mut xml, a);
    }
    xml.push_str("</PointData>\n<Verts>\n");
    for a in &verts {
        append(&mut xml, a);
    }
    xml.push_str("</Verts>\n</Piece>\n</PolyData>\n<AppendedData encoding=\"raw\">\n_");
    let mut out = Vec::with_capacity(xml.len() + block.len() + 32);
    out.extend_from_slice(xml.as_bytes());
    out.extend_from_slice(&block);
    out.extend_from_slice(b"\n</AppendedData>\n</VTKFile>\n");
    out
}

/// Writes [`vtp_bytes`] to `path` (under a temporary name, then renamed).
pub fn write_vtp(solid: &mut Solid, path: &Path) -> std::io::Result<()> {
    solid.update_interface();
    let bytes = vtp_bytes(solid);
    write_atomic(path, &bytes)
}

/// A `.pvd` collection of `.vtp` files, rewritten (atomically) after every new file.
#[derive(Debug, Clone)]
pub struct Series {
    /// The collection (its entries are part of a checkpoint).
    pub pvd: PvdSeries,
}

impl Series {
    /// A series `dir/stem.pvd` of files `dir/stem_NNNNNNNN.vtp`.
    pub fn new(dir: &Path, stem: &str) -> Series {
        Series {
            pvd: PvdSeries::new(dir, stem),
        }
    }

    /// Writes the solid at `step`, time `t`, and updates the `.pvd`.
    pub fn write(&mut self, solid: &mut Solid, step: u64, t: f64) -> std::io::Result<PathBuf> {
        solid.update_interface();
        self.pvd.write(step, t, "vtp", &vtp_bytes(solid))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reads the appended array `name` of a `.vtp` back as (type, components, bytes).
    fn read_array<'a>(file: &'a [u8], name: &str) -> (String, usize, &'a [u8]) {
        let text = String::from_utf8_lossy(file);
        let start = text
            .find("<AppendedData encoding=\"raw\">\n_")
            .expect("appended block")
            + "<AppendedData encoding=\"raw\">\n_".len();
        let tag = format!("Name=\"{name}\"");
        let line = text
            .lines()
            .find(|l| l.starts_with("<DataArray") && l.contains(&tag))
            .unwrap_or_else(|| panic!("no array {name}"));
        let attr = |key: &str| -> String {
            let k = format!("{key}=\"");
            let a = line.find(&k).unwrap() + k.len();
            line[a..a + line[a..].find('"').unwrap()].to_string()
        };
        let offset: usize = attr("offset").parse().unwrap();
        let at = start + offset;
        let len = u64::from_le_bytes(file[at..at + 8].try_into().unwrap()) as usize;
        (
            attr("type"),
            attr("NumberOfComponents").parse().unwrap(),
            &file[at + 8..at + 8 + len],
        )
    }

    fn f32s(b: &[u8]) -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    fn i32s(b: &[u8]) -> Vec<i32> {
        b.chunks_exact(4)
            .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    fn narrow<const K: usize>(v: [f64; K]) -> [f32; K] {
        v.map(|x| x as f32)
    }

    #[test]
    fn binary_vtp_reads_back_every_field() {
        let case = crate::schema::SolidCase::from_toml_str(
            "version = 1\n[solid]\nspacing = 1.0\n\
             [[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = [5.0, 4.0, 4.0]\n\
             [solid.material]\nE = 1.0\nrho = 1.0\ns0 = 0.01\n",
            "vtp.toml".as_ref(),
        )
        .unwrap();
        let mut solid = Solid::new(case.solid.as_ref().unwrap()).unwrap();
        let n = solid.len();
        for c in 0..n {
            let x = solid.reference_position(c);
            solid.set_state(c, [1e-3 * x[0], -2e-3 * x[1], 0.0], [0.1, 0.2 * x[2], 0.3]);
        }
        let tractions: Vec<coupler_proto::messages::Traction> = (0..n as u64)
            .step_by(3)
            .map(|id| coupler_proto::messages::Traction {
                force: [0.5 + id as f64, -1.0, 0.25 * id as f64],
                traction: [0.0; 3],
                pressure: 0.0,
                id,
            })
            .collect();
        solid.set_external_forces(&tractions);
        solid.update_interface();
        let file = vtp_bytes(&solid);
        assert!(file.ends_with(b"</VTKFile>\n"));
        let (ty, k, b) = read_array(&file, "Points");
        assert_eq!((ty.as_str(), k), ("Float32", 3));
        let points = f32s(b);
        assert_eq!(points.len(), 3 * n);
        let velocity = f32s(read_array(&file, "velocity").2);
        let displacement = f32s(read_array(&file, "displacement").2);
        for c in 0..n {
            assert_eq!(points[3 * c..3 * c + 3], narrow(solid.position(c)));
            assert_eq!(velocity[3 * c..3 * c + 3], narrow(solid.velocity(c)));
            assert_eq!(
                displacement[3 * c..3 * c + 3],
                narrow(solid.displacement(c))
            );
        }
        let (ty, k, b) = read_array(&file, "stress");
        assert_eq!((ty.as_str(), k, b.len()), ("Float32", 6, 6 * 4 * n));
        let vm = f32s(read_array(&file, "von_mises").2);
        let stress = f32s(b);
        for c in 0..n {
            assert_eq!(stress[6 * c..6 * c + 6], narrow(solid.stress(c)));
            assert_eq!(vm[c], von_mises(&solid.stress(c)) as f32);
        }
        let load = f32s(read_array(&file, "load").2);
        for c in 0..n {
            assert_eq!(load[3 * c..3 * c + 3], narrow(solid.fluid_force(c)));
        }
        assert!(load.iter().any(|&f| f != 0.0), "the load array is all zero");
        let stretch = f32s(read_array(&file, "max_stretch").2);
        for c in 0..n {
            assert_eq!(stretch[c], solid.max_stretch(c) as f32);
        }
        let (ty, _, b) = read_array(&file, "interface");
        assert_eq!((ty.as_str(), b.len()), ("Int32", 4 * n));
        let interface = i32s(b);
        assert!(interface.contains(&0) && interface.contains(&1));
        for (c, &i) in interface.iter().enumerate() {
            assert_eq!(i, solid.is_interface(c) as i32);
        }
        let offsets = i32s(read_array(&file, "offsets").2);
        assert_eq!(offsets.len(), n);
        assert_eq!(offsets.last(), Some(&(n as i32)));
        // 100 bytes a particle plus the XML header.
        assert!(
            file.len() < 100 * n + 2048,
            "{} bytes for {n} particles",
            file.len()
        );
    }
}
