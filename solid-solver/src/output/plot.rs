//! A minimal bar plot as PNG bytes (axes and bars; no text).

/// Renders `values` as bars (scaled to the largest) on a white `w × h` canvas with axes and
/// ten ticks on each axis; returns the PNG file's bytes.
pub fn bars(values: &[f64], w: usize, h: usize) -> Vec<u8> {
    let mut img = vec![255u8; w * h * 3];
    let (left, right, top, bottom) = (50usize, 20usize, 20usize, 40usize);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let mut put = |x: usize, y: usize, c: [u8; 3]| {
        if x < w && y < h {
            img[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&c);
        }
    };
    let vmax = values.iter().cloned().fold(0.0, f64::max);
    let n = values.len().max(1);
    for (b, &v) in values.iter().enumerate() {
        let x0 = left + b * pw / n;
        let x1 = (left + (b + 1) * pw / n).max(x0 + 1);
        let bh = if vmax > 0.0 {
            (v / vmax * ph as f64).round() as usize
        } else {
            0
        };
        for x in x0..x1 {
            for y in (top + ph - bh)..(top + ph) {
                put(x, y, [40, 90, 170]);
            }
        }
    }
    for x in left..left + pw {
        put(x, top + ph, [0, 0, 0]);
    }
    for y in top..top + ph {
        put(left, y, [0, 0, 0]);
    }
    for t in 0..=10 {
        let x = left + t * pw / 10;
        let y = top + ph - t * ph / 10;
        for k in 0..6 {
            put(x, top + ph + k, [0, 0, 0]);
            put(left - k, y, [0, 0, 0]);
        }
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().expect("in-memory PNG header");
        wr.write_image_data(&img).expect("in-memory PNG data");
    }
    out
}
