//! Image-stack loader: a folder of PNG or TIFF slices, one per z layer in file-name order,
//! white = solid (the thesis turns tomography slices into one particle per white voxel).

use crate::error::SetupError;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

/// A binary voxel stack (x fastest, then y, then z).
#[derive(Debug, Clone)]
pub struct Stack {
    /// Extent in voxels.
    pub n: [usize; 3],
    /// Solid voxels.
    pub solid: Vec<bool>,
}

/// One slice as grey levels in [0, 1], row-major (y rows of x pixels).
struct Slice {
    width: usize,
    height: usize,
    grey: Vec<f64>,
}

fn image_err(index: usize, path: &Path, message: impl Into<String>) -> SetupError {
    SetupError::Image {
        index,
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Mean of the colour channels (alpha ignored), scaled to [0, 1].
fn to_grey(samples: &[f64], channels: usize, max: f64) -> Vec<f64> {
    let colour = if channels == 2 || channels == 4 {
        channels - 1
    } else {
        channels
    };
    samples
        .chunks(channels)
        .map(|px| px[..colour].iter().sum::<f64>() / (colour as f64 * max))
        .collect()
}

fn read_png(index: usize, path: &Path) -> Result<Slice, SetupError> {
    let file = File::open(path).map_err(|e| image_err(index, path, e.to_string()))?;
    let mut dec = png::Decoder::new(BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec
        .read_info()
        .map_err(|e| image_err(index, path, e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| image_err(index, path, "image too large"))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| image_err(index, path, e.to_string()))?;
    let channels = info.color_type.samples();
    let (w, h) = (info.width as usize, info.height as usize);
    let samples: Vec<f64> = match info.bit_depth {
        png::BitDepth::Sixteen => buf[..info.buffer_size()]
            .chunks(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]) as f64)
            .collect(),
        png::BitDepth::Eight => buf[..info.buffer_size()]
            .iter()
            .map(|&b| b as f64)
            .collect(),
        d => {
            return Err(image_err(
                index,
                path,
                format!("unsupported bit depth {d:?} after expansion"),
            ));
        }
    };
    let max = if info.bit_depth == png::BitDepth::Sixteen {
        65535.0
    } else {
        255.0
    };
    Ok(Slice {
        width: w,
        height: h,
        grey: to_grey(&samples, channels, max),
    })
}

fn read_tiff(index: usize, path: &Path) -> Result<Slice, SetupError> {
    use tiff::decoder::{Decoder, DecodingResult};
    let file = File::open(path).map_err(|e| image_err(index, path, e.to_string()))?;
    let mut dec =
        Decoder::new(BufReader::new(file)).map_err(|e| image_err(index, path, e.to_string()))?;
    let (w, h) = dec
        .dimensions()
        .map_err(|e| image_err(index, path, e.to_string()))?;
    let channels = match dec
        .colortype()
        .map_err(|e| image_err(index, path, e.to_string()))?
    {
        tiff::ColorType::Gray(_) => 1,
        tiff::ColorType::GrayA(_) => 2,
        tiff::ColorType::RGB(_) => 3,
        tiff::ColorType::RGBA(_) => 4,
        c => {
            return Err(image_err(
                index,
                path,
                format!("unsupported colour type {c:?}"),
            ));
        }
    };
    let img = dec
        .read_image()
        .map_err(|e| image_err(index, path, e.to_string()))?;
    let (samples, max): (Vec<f64>, f64) = match img {
        DecodingResult::U8(v) => (v.iter().map(|&x| x as f64).collect(), 255.0),
        DecodingResult::U16(v) => (v.iter().map(|&x| x as f64).collect(), 65535.0),
        DecodingResult::U32(v) => (v.iter().map(|&x| x as f64).collect(), u32::MAX as f64),
        DecodingResult::F32(v) => (v.iter().map(|&x| x as f64).collect(), 1.0),
        DecodingResult::F64(v) => (v, 1.0),
        _ => return Err(image_err(index, path, "unsupported sample format")),
    };
    Ok(Slice {
        width: w as usize,
        height: h as usize,
        grey: to_grey(&samples, channels, max),
    })
}

/// The slice files of a folder, sorted by name (`.png`, `.tif`, `.tiff`).
pub fn slice_files(index: usize, folder: &Path) -> Result<Vec<PathBuf>, SetupError> {
    let rd = std::fs::read_dir(folder).map_err(|source| SetupError::ImageFolder {
        index,
        path: folder.to_path_buf(),
        source,
    })?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let ext = p
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("")
                .to_ascii_lowercase();
            matches!(ext.as_str(), "png" | "tif" | "tiff")
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(SetupError::ImageFolder {
            index,
            path: folder.to_path_buf(),
            source: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "no .png, .tif or .tiff slices in it",
            ),
        });
    }
    Ok(files)
}

/// Loads a stack: voxel (i, j, k) is pixel (column i, row j) of the k-th slice, solid when its
/// grey level exceeds `threshold`; `crop_min..crop_max` (voxels, end exclusive) selects a box.
pub fn load_stack(
    index: usize,
    folder: &Path,
    threshold: f64,
    crop_min: Option<[usize; 3]>,
    crop_max: Option<[usize; 3]>,
) -> Result<Stack, SetupError> {
    let files = slice_files(index, folder)?;
    let mut slices = Vec::with_capacity(files.len());
    for f in &files {
        let ext = f
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        let s = if ext == "png" {
            read_png(index, f)?
        } else {
            read_tiff(index, f)?
        };
        if let Some(first) = slices.first() {
            let first: &Slice = first;
            if (first.width, first.height) != (s.width, s.height) {
                return Err(image_err(
                    index,
                    f,
                    format!(
                        "size {}x{} differs from the first slice's {}x{}",
                        s.width, s.height, first.width, first.height
                    ),
                ));
            }
        }
        slices.push(s);
    }
    let full = [slices[0].width, slices[0].height, slices.len()];
    let a = crop_min.unwrap_or([0; 3]);
    let b = crop_max.unwrap_or(full);
    if (0..3).any(|d| b[d] > full[d] || a[d] >= b[d]) {
        return Err(image_err(
            index,
            folder,
            format!("crop box {a:?}..{b:?} does not fit the stack of {full:?} voxels"),
        ));
    }
    let n = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let mut solid = vec![false; n[0] * n[1] * n[2]];
    for k in 0..n[2] {
        let s = &slices[a[2] + k];
        for j in 0..n[1] {
            for i in 0..n[0] {
                solid[(k * n[1] + j) * n[0] + i] =
                    s.grey[(a[1] + j) * s.width + a[0] + i] > threshold;
            }
        }
    }
    Ok(Stack { n, solid })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_png(path: &Path, w: u32, h: u32, px: &[u8]) {
        let f = File::create(path).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().unwrap();
        wr.write_image_data(px).unwrap();
    }

    fn write_tiff(path: &Path, w: u32, h: u32, px: &[u16]) {
        let f = File::create(path).unwrap();
        let mut enc = tiff::encoder::TiffEncoder::new(std::io::BufWriter::new(f)).unwrap();
        enc.write_image::<tiff::encoder::colortype::Gray16>(w, h, px)
            .unwrap();
    }

    #[test]
    fn png_and_tiff_stacks_load_white_as_solid() {
        let dir = std::env::temp_dir().join(format!("solid-img-{}", std::process::id()));
        let (dp, dt) = (dir.join("png"), dir.join("tif"));
        std::fs::create_dir_all(&dp).unwrap();
        std::fs::create_dir_all(&dt).unwrap();
        // 3 x 2 slices; slice k has pixel (k, 1) white.
        for k in 0..3u32 {
            let mut p8 = vec![0u8; 6];
            p8[3 + k as usize] = 255;
            write_png(&dp.join(format!("s{k:03}.png")), 3, 2, &p8);
            let mut p16 = vec![100u16; 6];
            p16[3 + k as usize] = 60000;
            write_tiff(&dt.join(format!("s{k:03}.tif")), 3, 2, &p16);
        }
        for d in [&dp, &dt] {
            let st = load_stack(0, d, 0.5, None, None).unwrap();
            assert_eq!(st.n, [3, 2, 3]);
            let on: Vec<usize> = (0..18).filter(|&q| st.solid[q]).collect();
            assert_eq!(on, vec![3, 6 + 4, 12 + 5]);
            let c = load_stack(0, d, 0.5, Some([1, 1, 1]), Some([3, 2, 3])).unwrap();
            assert_eq!(c.n, [2, 1, 2]);
            assert_eq!(c.solid, vec![true, false, false, true]);
        }
        let missing = load_stack(4, &dir.join("nope"), 0.5, None, None).unwrap_err();
        assert!(
            matches!(missing, SetupError::ImageFolder { index: 4, .. }),
            "{missing}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
