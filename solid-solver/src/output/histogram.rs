//! Histograms of bond stretch and von Mises stress accumulated over windows of steps, written
//! as probability densities (CSV) and bar plots (PNG), like the thesis's figures 3.8-3.11.

use super::{plot, write_atomic};
use std::fmt::Write as _;
use std::path::Path;

/// A fixed-range histogram; samples outside [0, max] are counted apart.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Histogram {
    /// Upper end of the range.
    pub max: f64,
    /// Counts per bin.
    pub counts: Vec<u64>,
    /// Samples below 0 or above max.
    pub outside: u64,
}

impl Histogram {
    /// `bins` equal bins over [0, max].
    pub fn new(bins: usize, max: f64) -> Histogram {
        Histogram {
            max,
            counts: vec![0; bins],
            outside: 0,
        }
    }

    /// Adds one sample.
    pub fn add(&mut self, x: f64) {
        let n = self.counts.len();
        if (0.0..=self.max).contains(&x) {
            let b = ((x / self.max * n as f64) as usize).min(n - 1);
            self.counts[b] += 1;
        } else {
            self.outside += 1;
        }
    }

    /// Total samples, inside and outside the range.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum::<u64>() + self.outside
    }

    /// Probability density per bin: count / (total · bin width); integrates to the fraction
    /// of samples inside the range.
    pub fn density(&self) -> Vec<f64> {
        let w = self.max / self.counts.len() as f64;
        let t = self.total().max(1) as f64;
        self.counts.iter().map(|&c| c as f64 / (t * w)).collect()
    }

    /// Clears the counts.
    pub fn clear(&mut self) {
        self.counts.fill(0);
        self.outside = 0;
    }

    /// Writes `stem.csv` (bin_lo, bin_hi, count, density) and `stem.png` (labelled axes, a
    /// legend, and `mark`, a value and its label, as a vertical line).
    pub fn write(
        &self,
        dir: &Path,
        stem: &str,
        quantity: &str,
        mark: Option<(f64, String)>,
    ) -> std::io::Result<()> {
        let w = self.max / self.counts.len() as f64;
        let d = self.density();
        let mut s = format!(
            "# {quantity}: {} samples, {} outside [0, {}]\n",
            self.total(),
            self.outside,
            self.max
        );
        if let Some((v, label)) = &mark {
            let _ = writeln!(s, "# marked: {label} ({v:e})");
        }
        s.push_str("bin_lo,bin_hi,count,density\n");
        for (b, (&c, &p)) in self.counts.iter().zip(&d).enumerate() {
            let _ = writeln!(s, "{:e},{:e},{c},{p:e}", b as f64 * w, (b + 1) as f64 * w);
        }
        write_atomic(&dir.join(format!("{stem}.csv")), s.as_bytes())?;
        let title = format!("{quantity}, {stem}");
        let png = plot::bars(
            &plot::Bars {
                density: &d,
                max: self.max,
                title: &title,
                x_label: quantity,
                mark,
            },
            800,
            480,
        )?;
        write_atomic(&dir.join(format!("{stem}.png")), &png)
    }
}

/// The histograms a run fills per window of steps: the bond stretch over [0, stretch_max]
/// with s0 marked, and the von Mises stress over each of the ranges [0, R] (SPEC §4: 0-200 and
/// 0-1000) with σ_crit = s0 E marked.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Histograms {
    /// Bond stretch.
    pub stretch: Histogram,
    /// Von Mises stress, one per range.
    pub von_mises: Vec<Histogram>,
    /// The critical stretch s0 the solid breaks bonds at.
    pub s0: f64,
    /// σ_crit = s0 E.
    pub sigma_crit: f64,
}

impl Histograms {
    /// Empty histograms of `[solid.output.histograms]` for a solid of critical stretch `s0`
    /// and Young's modulus `e`.
    pub fn new(hs: &crate::schema::Histograms, s0: f64, e: f64) -> Histograms {
        Histograms {
            stretch: Histogram::new(hs.stretch_bins, hs.stretch_max),
            von_mises: hs
                .von_mises_ranges
                .iter()
                .map(|&r| Histogram::new(hs.von_mises_bins, r))
                .collect(),
            s0,
            sigma_crit: s0 * e,
        }
    }

    /// Adds the samples of every particle of `solid`: its bonds' stretches and its von Mises
    /// stress.
    pub fn sample(&mut self, solid: &crate::Solid) {
        let v = solid.view();
        let fields = crate::view::Fields::of(v);
        for c in 0..v.len() {
            let h = &mut self.stretch;
            v.for_each_stretch(c, |x| h.add(x));
            let vm = crate::stress::von_mises(&v.stress(c, &fields));
            for h in &mut self.von_mises {
                h.add(vm);
            }
        }
    }

    /// Writes window `w`'s files into `dir` (`stretch_wNNNN`, `von_mises_0-R_wNNNN`, each
    /// `.csv` and `.png`) and clears the counts.
    pub fn write_window(&mut self, dir: &Path, w: u64) -> std::io::Result<()> {
        self.stretch.write(
            dir,
            &format!("stretch_w{w:04}"),
            "bond stretch",
            Some((self.s0, format!("s0 = {:.4e}", self.s0))),
        )?;
        for h in &self.von_mises {
            h.write(
                dir,
                &format!("von_mises_0-{}_w{w:04}", h.max),
                "von Mises stress",
                Some((
                    self.sigma_crit,
                    format!("σ_crit = s0 E = {:.4e}", self.sigma_crit),
                )),
            )?;
        }
        self.stretch.clear();
        for h in &mut self.von_mises {
            h.clear();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn density_integrates_to_inside_fraction() {
        let mut h = Histogram::new(10, 2.0);
        for i in 0..100 {
            h.add(i as f64 * 0.025); // 0 .. 2.475
        }
        let w = 0.2;
        let integral: f64 = h.density().iter().map(|p| p * w).sum();
        assert_eq!(h.total(), 100);
        assert!((integral - (100 - h.outside) as f64 / 100.0).abs() < 1e-12);
        assert_eq!(h.counts[0], 8);
    }

    /// Decodes a PNG into (width, height, RGB bytes).
    fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
        let d = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut r = d.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    /// A window writes the stretch and both von Mises ranges (SPEC §4: 0-200 and 0-1000) as CSV
    /// and PNG; σ_crit = s0 E is marked where the x axis puts it, the axes carry labels, and
    /// the counts start again.
    #[test]
    fn a_window_writes_both_von_mises_ranges_with_sigma_crit_marked() {
        let dir = std::env::temp_dir().join(format!("fsi-hist-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let spec = crate::schema::Histograms::default();
        let mut h = Histograms::new(&spec, 1e-3, 1e5);
        assert_eq!(h.sigma_crit, 100.0);
        for i in 0..1000 {
            h.stretch.add(i as f64 * 1e-5);
            for v in &mut h.von_mises {
                v.add(i as f64);
            }
        }
        h.write_window(&dir, 3).unwrap();
        let csv = std::fs::read_to_string(dir.join("von_mises_0-200_w0003.csv")).unwrap();
        assert!(
            csv.starts_with("# von Mises stress: 1000 samples, 799 outside [0, 200]"),
            "{csv}"
        );
        assert!(
            csv.contains("# marked: σ_crit = s0 E = 1.0000e2 (1e2)"),
            "{csv}"
        );
        assert_eq!(csv.lines().count(), 3 + 100);
        assert!(dir.join("von_mises_0-1000_w0003.csv").exists());
        assert!(dir.join("stretch_w0003.png").exists());
        // Where the red marker line sits, as a share of the width: σ_crit = 100 is half-way
        // across 0-200, a tenth of the way across 0-1000.
        let red_x = |name: &str| {
            let (w, hgt, rgb) = decode(&dir.join(name));
            assert_eq!((w, hgt), (800, 480));
            let (mut n, mut sx) = (0u64, 0u64);
            let mut dark_left = 0;
            for y in 0..hgt as usize {
                for x in 0..w as usize {
                    let p = &rgb[(y * w as usize + x) * 3..][..3];
                    if p[0] > 200 && p[1] < 60 && p[2] < 60 {
                        n += 1;
                        sx += x as u64;
                    }
                    if x < 70 && p.iter().all(|&c| c < 90) {
                        dark_left += 1;
                    }
                }
            }
            assert!(n > 300, "{name}: {n} red pixels");
            assert!(
                dark_left > 50,
                "{name}: no axis labels ({dark_left} dark pixels)"
            );
            sx as f64 / n as f64 / w as f64
        };
        let (a, b) = (
            red_x("von_mises_0-200_w0003.png"),
            red_x("von_mises_0-1000_w0003.png"),
        );
        assert!(
            (0.45..0.65).contains(&a),
            "0-200: the mark at {a} of the width"
        );
        assert!(
            (0.08..0.25).contains(&b),
            "0-1000: the mark at {b} of the width"
        );
        assert!(h.von_mises.iter().all(|v| v.total() == 0) && h.stretch.total() == 0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
