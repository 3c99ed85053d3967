//! Files every program of a run writes the same way: atomically (a reader sees the whole file
//! or the previous one, never half of one), and `.pvd` collections that ParaView opens as a
//! time series.
//!
//! One definition here serves the fluid, the solid, the launcher and the test fakes, so that
//! the naming (`<name>_<step, 8 digits>.<ext>`) and the failure behaviour are the same for all.

use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Digits of the step number in output file names (`fluid_00000120.vti`, `solid_00000120.vtp`).
pub const STEP_DIGITS: usize = 8;

/// The file name of step `step` of the series `name` with extension `ext`.
pub fn step_file_name(name: &str, step: u64, ext: &str) -> String {
    format!("{name}_{step:0width$}.{ext}", width = STEP_DIGITS)
}

/// The temporary name `write_atomic` writes before the rename: `<file>.tmp` beside it.
pub fn temporary_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `bytes` to `path` through a temporary file beside it, flushed to disk, then renamed
/// over `path`. On any failure (a full disk, say) the temporary file is removed and `path` is
/// left as it was.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = temporary_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_data()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// `e` with the file it happened to in its message (same kind): "PATH: No space left on
/// device (os error 28)".
pub fn named(path: &Path, e: std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// A `.pvd` collection `<dir>/<name>.pvd`: the files of a series with their times, rewritten
/// atomically after each new file. Its entries are part of a checkpoint, so that a resumed
/// run's collection lists the files of both halves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PvdSeries {
    dir: PathBuf,
    name: String,
    entries: Vec<(f64, String)>,
}

impl PvdSeries {
    /// An empty series `<dir>/<name>.pvd`.
    pub fn new(dir: &Path, name: &str) -> PvdSeries {
        PvdSeries {
            dir: dir.to_path_buf(),
            name: name.to_string(),
            entries: Vec::new(),
        }
    }

    /// The path of the data file of `step` (extension `ext`).
    pub fn file_path(&self, step: u64, ext: &str) -> PathBuf {
        self.dir.join(step_file_name(&self.name, step, ext))
    }

    /// The `.pvd` path.
    pub fn pvd_path(&self) -> PathBuf {
        self.dir.join(format!("{}.pvd", self.name))
    }

    /// The listed files, with their times, in the order written.
    pub fn entries(&self) -> &[(f64, String)] {
        &self.entries
    }

    /// The entries of another series of the same files (from a checkpoint), keeping this
    /// series' folder.
    pub fn set_entries(&mut self, entries: Vec<(f64, String)>) {
        self.entries = entries;
    }

    /// Writes `bytes` as the data file of `step` at time `time`, then rewrites the `.pvd`.
    /// Returns the data file's path.
    pub fn write(
        &mut self,
        step: u64,
        time: f64,
        ext: &str,
        bytes: &[u8],
    ) -> std::io::Result<PathBuf> {
        let path = self.file_path(step, ext);
        write_atomic(&path, bytes).map_err(|e| named(&path, e))?;
        let file = step_file_name(&self.name, step, ext);
        self.entries.retain(|(_, f)| *f != file);
        self.entries.push((time, file));
        let pvd = self.pvd_path();
        write_atomic(&pvd, self.pvd_text().as_bytes()).map_err(|e| named(&pvd, e))?;
        Ok(path)
    }

    /// The text of the `.pvd` file.
    pub fn pvd_text(&self) -> String {
        let mut s = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" \
             byte_order=\"LittleEndian\">\n  <Collection>\n",
        );
        for (t, f) in &self.entries {
            let _ = writeln!(
                s,
                "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{f}\"/>"
            );
        }
        s.push_str("  </Collection>\n</VTKFile>\n");
        s
    }
}

/// A fresh, empty scratch folder for this crate's unit tests.
#[cfg(test)]
pub(crate) fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fsi-proto-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One array of a VTK XML file with raw appended data (the `.vtp` the solid writes): its
/// number of components and its values, converted to f64.
#[derive(Debug, Clone, PartialEq)]
pub struct VtkArray {
    /// Components per point (3 for a vector).
    pub components: usize,
    /// The values, point after point.
    pub values: Vec<f64>,
}

impl VtkArray {
    /// The `K` components of point `i`.
    pub fn get<const K: usize>(&self, i: usize) -> [f64; K] {
        std::array::from_fn(|k| self.values[i * self.components + k])
    }

    /// The number of points.
    pub fn len(&self) -> usize {
        self.values.len() / self.components.max(1)
    }

    /// Whether the array holds no point.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
}

/// Reads the array `name` ("Points" for the positions) of a VTK XML file whose arrays are raw
/// binary in one appended block (little-endian, UInt64 byte counts, Float32 / Float64 /
/// Int32), as the solid's `.vtp` are. Errors name the file and what is missing.
pub fn read_vtk_array(path: &Path, name: &str) -> Result<VtkArray, String> {
    read_vtk_arrays(path, &[name]).map(|mut a| a.remove(0))
}

/// The arrays `names` of one such file, read once, in the order asked.
pub fn read_vtk_arrays(path: &Path, names: &[&str]) -> Result<Vec<VtkArray>, String> {
    let file = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    names
        .iter()
        .map(|name| vtk_array(path, &file, name))
        .collect()
}

/// The array `name` of the VTK file `file` (read from `path`, which errors name).
fn vtk_array(path: &Path, file: &[u8], name: &str) -> Result<VtkArray, String> {
    let bad = |what: &str| format!("{}: {what}", path.display());
    const MARK: &[u8] = b"<AppendedData encoding=\"raw\">\n_";
    let start = file
        .windows(MARK.len())
        .position(|w| w == MARK)
        .ok_or_else(|| bad("no raw appended data block"))?
        + MARK.len();
    let head = String::from_utf8_lossy(&file[..start]);
    let tag = format!("Name=\"{name}\"");
    let element = head
        .split('<')
        .find(|e| e.starts_with("DataArray") && e.contains(&tag))
        .ok_or_else(|| bad(&format!("no array {name:?}")))?;
    let attr = |key: &str| -> Result<&str, String> {
        let k = format!(" {key}=\"");
        let a = element
            .find(&k)
            .ok_or_else(|| bad(&format!("array {name:?} has no {key}")))?
            + k.len();
        let len = element[a..]
            .find('"')
            .ok_or_else(|| bad(&format!("array {name:?}: unterminated {key}")))?;
        Ok(&element[a..a + len])
    };
    let number = |key: &str| -> Result<usize, String> {
        attr(key)?
            .parse()
            .map_err(|_| bad(&format!("array {name:?}: {key} is not a count")))
    };
    let (offset, components) = (number("offset")?, number("NumberOfComponents")?);
    let at = start + offset;
    let count = file
        .get(at..at + 8)
        .ok_or_else(|| bad(&format!("array {name:?} lies past the end of the file")))?;
    let len = u64::from_le_bytes(count.try_into().expect("8 bytes")) as usize;
    let bytes = file
        .get(at + 8..at + 8 + len)
        .ok_or_else(|| bad(&format!("array {name:?} is cut short")))?;
    let values = match attr("type")? {
        "Float32" => bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")) as f64)
            .collect(),
        "Float64" => bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect(),
        "Int32" => bytes
            .chunks_exact(4)
            .map(|c| i32::from_le_bytes(c.try_into().expect("4 bytes")) as f64)
            .collect(),
        other => return Err(bad(&format!("array {name:?}: type {other} is not read"))),
    };
    Ok(VtkArray { components, values })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let d = scratch("fail");
        let f = d.join("a.csv");
        write_atomic(&f, b"old\n").unwrap();
        // A directory where the temporary file would go makes the create fail.
        std::fs::create_dir_all(temporary_path(&f).join("x")).unwrap();
        assert!(write_atomic(&f, b"new\n").is_err());
        assert_eq!(std::fs::read(&f).unwrap(), b"old\n");
        std::fs::remove_dir_all(temporary_path(&f)).unwrap();
        // A series' failed write names the file.
        let mut series = PvdSeries::new(&d.join("missing"), "solid");
        let e = series.write(3, 0.1, "vtp", b"x").unwrap_err();
        assert!(
            e.to_string().contains("missing/solid_00000003.vtp: "),
            "{e}"
        );
        write_atomic(&f, b"new\n").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"new\n");
        assert!(!temporary_path(&f).exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_series_lists_each_step_once_in_order() {
        let d = scratch("pvd");
        let mut s = PvdSeries::new(&d, "fluid");
        s.write(0, 0.0, "vti", b"a").unwrap();
        s.write(8, 0.5, "vti", b"b").unwrap();
        // A resumed run writes step 8 again: listed once.
        s.write(8, 0.5, "vti", b"b").unwrap();
        let text = std::fs::read_to_string(s.pvd_path()).unwrap();
        assert_eq!(text.matches("fluid_00000008.vti").count(), 1);
        assert!(text.find("fluid_00000000.vti").unwrap() < text.find("fluid_00000008").unwrap());
        assert_eq!(std::fs::read(d.join("fluid_00000008.vti")).unwrap(), b"b");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_vtk_array_reads_back_from_the_appended_block() {
        let d = scratch("vtk");
        let f = d.join("a.vtp");
        let points: Vec<f32> = vec![0.5, 1.0, -2.0, 3.0, 4.25, 5.0];
        let ids: Vec<i32> = vec![7, -1];
        let mut block = Vec::new();
        let mut head =
            String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\">\n<PolyData>\n");
        let _ = writeln!(
            head,
            "<DataArray type=\"Float32\" Name=\"Points\" NumberOfComponents=\"3\" \
             format=\"appended\" offset=\"0\"/>"
        );
        block.extend_from_slice(&24u64.to_le_bytes());
        points
            .iter()
            .for_each(|x| block.extend_from_slice(&x.to_le_bytes()));
        let _ = writeln!(
            head,
            "<DataArray type=\"Int32\" Name=\"id\" NumberOfComponents=\"1\" \
             format=\"appended\" offset=\"{}\"/>",
            block.len()
        );
        block.extend_from_slice(&8u64.to_le_bytes());
        ids.iter()
            .for_each(|x| block.extend_from_slice(&x.to_le_bytes()));
        head.push_str("</PolyData>\n<AppendedData encoding=\"raw\">\n_");
        let mut bytes = head.into_bytes();
        bytes.extend_from_slice(&block);
        bytes.extend_from_slice(b"\n</AppendedData>\n</VTKFile>\n");
        std::fs::write(&f, &bytes).unwrap();
        let p = read_vtk_array(&f, "Points").unwrap();
        assert_eq!((p.components, p.len()), (3, 2));
        assert_eq!(p.get::<3>(1), [3.0, 4.25, 5.0]);
        let id = read_vtk_array(&f, "id").unwrap();
        assert_eq!(id.values, vec![7.0, -1.0]);
        let err = read_vtk_array(&f, "load").unwrap_err();
        assert!(err.contains("no array \"load\""), "{err}");
        std::fs::write(&f, &bytes[..bytes.len() - 32]).unwrap();
        let err = read_vtk_array(&f, "id").unwrap_err();
        assert!(err.contains("cut short"), "{err}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
