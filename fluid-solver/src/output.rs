//! VTK XML output that ParaView opens: one ImageData file (`.vti`) per output step, with the
//! velocity interpolated to the cell centres and the pressure as cell data (raw binary,
//! appended), and a `.pvd` collection listing them with their times. Files are written under a
//! temporary name and renamed, so a reader never sees half a file.

use crate::field::{Field, Velocity};
use crate::grid::Grid;
use coupler_proto::files::PvdSeries;
use std::path::PathBuf;

/// Writes a time series `<dir>/<name>_<step>.vti` plus `<dir>/<name>.pvd`.
#[derive(Debug)]
pub struct VtkSeries {
    /// The collection (its entries are part of a checkpoint).
    pub pvd: PvdSeries,
}

/// The cell-centred velocity (3 components interleaved) and pressure as f32, x fastest.
pub fn cell_data(grid: &Grid, vel: &Velocity, p: &Field) -> (Vec<f32>, Vec<f32>) {
    let n = grid.n;
    let mut u = Vec::with_capacity(3 * grid.cells());
    let mut pr = Vec::with_capacity(grid.cells());
    for k in 0..n[2] as isize {
        for j in 0..n[1] as isize {
            for i in 0..n[0] as isize {
                let c = [
                    0.5 * (vel.0[0].at(grid, i, j, k) + vel.0[0].at(grid, i - 1, j, k)),
                    0.5 * (vel.0[1].at(grid, i, j, k) + vel.0[1].at(grid, i, j - 1, k)),
                    0.5 * (vel.0[2].at(grid, i, j, k) + vel.0[2].at(grid, i, j, k - 1)),
                ];
                u.extend(c.iter().map(|&x| x as f32));
                pr.push(p.at(grid, i, j, k) as f32);
            }
        }
    }
    (u, pr)
}

/// The bytes of one `.vti` file.
pub fn vti_bytes(grid: &Grid, vel: &Velocity, p: &Field, time: f64) -> Vec<u8> {
    let (u, pr) = cell_data(grid, vel, p);
    let n = grid.n;
    let d = grid.d;
    let ub = (u.len() * 4) as u64;
    let pb = (pr.len() * 4) as u64;
    let mut out = Vec::with_capacity((ub + pb) as usize + 1024);
    let header = format!(
        "<?xml version=\"1.0\"?>\n\
<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n\
  <ImageData WholeExtent=\"0 {} 0 {} 0 {}\" Origin=\"0 0 0\" Spacing=\"{:e} {:e} {:e}\">\n\
    <FieldData>\n\
      <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{:e}</DataArray>\n\
    </FieldData>\n\
    <Piece Extent=\"0 {} 0 {} 0 {}\">\n\
      <CellData Vectors=\"velocity\" Scalars=\"pressure\">\n\
        <DataArray type=\"Float32\" Name=\"velocity\" NumberOfComponents=\"3\" format=\"appended\" offset=\"0\"/>\n\
        <DataArray type=\"Float32\" Name=\"pressure\" format=\"appended\" offset=\"{}\"/>\n\
      </CellData>\n\
    </Piece>\n\
  </ImageData>\n\
  <AppendedData encoding=\"raw\">\n_",
        n[0],
        n[1],
        n[2],
        d[0],
        d[1],
        d[2],
        time,
        n[0],
        n[1],
        n[2],
        8 + ub
    );
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&ub.to_le_bytes());
    for x in &u {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out.extend_from_slice(&pb.to_le_bytes());
    for x in &pr {
        out.extend_from_slice(&x.to_le_bytes());
    }
    out.extend_from_slice(b"\n  </AppendedData>\n</VTKFile>\n");
    out
}

impl VtkSeries {
    /// A series in `dir` (created if missing), files named `<name>_<step>.vti`.
    pub fn new(dir: impl Into<PathBuf>, name: &str) -> std::io::Result<VtkSeries> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir)?;
        Ok(VtkSeries {
            pvd: PvdSeries::new(&dir, name),
        })
    }

    /// Writes one snapshot and rewrites the `.pvd`; returns the `.vti` path.
    pub fn write(
        &mut self,
        grid: &Grid,
        vel: &Velocity,
        p: &Field,
        time: f64,
        step: u64,
    ) -> std::io::Result<PathBuf> {
        self.pvd
            .write(step, time, "vti", &vti_bytes(grid, vel, p, time))
    }

    /// The `.pvd` path.
    pub fn pvd_path(&self) -> PathBuf {
        self.pvd.pvd_path()
    }
}
