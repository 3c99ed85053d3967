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

    /// Writes `stem.csv` (bin_lo, bin_hi, count, density) and `stem.png`.
    pub fn write(&self, dir: &Path, stem: &str, quantity: &str) -> std::io::Result<()> {
        let w = self.max / self.counts.len() as f64;
        let d = self.density();
        let mut s = format!(
            "# {quantity}: {} samples, {} outside [0, {}]\nbin_lo,bin_hi,count,density\n",
            self.total(),
            self.outside,
            self.max
        );
        for (b, (&c, &p)) in self.counts.iter().zip(&d).enumerate() {
            let _ = writeln!(s, "{:e},{:e},{c},{p:e}", b as f64 * w, (b + 1) as f64 * w);
        }
        write_atomic(&dir.join(format!("{stem}.csv")), s.as_bytes())?;
        write_atomic(&dir.join(format!("{stem}.png")), &plot::bars(&d, 800, 480))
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
}
