//! Histogram plots as PNG bytes, drawn with plotters: bars of a probability density with
//! labelled axes, a title, an optional marked value (σ_crit = s0 E on the von Mises plots) and
//! a legend. Text is set in DejaVu Sans, shipped in `solid-solver/assets/` (its licence beside
//! it), so a plot looks the same on every machine.

use plotters::prelude::*;

/// What to draw.
pub struct Bars<'a> {
    /// Probability density per bin.
    pub density: &'a [f64],
    /// The upper end of the range (bins are equal over [0, max]).
    pub max: f64,
    /// The title.
    pub title: &'a str,
    /// The x axis' label.
    pub x_label: &'a str,
    /// A value to mark with a vertical line, and its legend entry.
    pub mark: Option<(f64, String)>,
}

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The font is ours and valid: registering it cannot fail.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Renders `b` on a white `w × h` canvas; returns the PNG file's bytes.
pub fn bars(b: &Bars, w: u32, h: u32) -> std::io::Result<Vec<u8>> {
    register_font();
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    draw(b, &mut rgb, w, h).map_err(|e| std::io::Error::other(format!("plotting: {e}")))?;
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(std::io::Error::other)?;
        wr.write_image_data(&rgb).map_err(std::io::Error::other)?;
    }
    Ok(out)
}

fn draw(b: &Bars, rgb: &mut [u8], w: u32, h: u32) -> Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::with_buffer(rgb, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let n = b.density.len().max(1);
    let width = b.max / n as f64;
    let top = b.density.iter().cloned().fold(0.0, f64::max);
    let y_max = if top > 0.0 { 1.1 * top } else { 1.0 };
    let mut chart = ChartBuilder::on(&root)
        .caption(b.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(0.0..b.max, 0.0..y_max)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(b.x_label)
        .y_desc("probability density")
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()?;
    let colour = RGBColor(40, 90, 170);
    chart
        .draw_series(b.density.iter().enumerate().map(|(i, &p)| {
            Rectangle::new(
                [(i as f64 * width, 0.0), ((i + 1) as f64 * width, p)],
                colour.filled(),
            )
        }))?
        .label("density per bin")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
    if let Some((v, label)) = &b.mark {
        chart
            .draw_series(LineSeries::new(
                [(*v, 0.0), (*v, y_max)],
                RED.stroke_width(2),
            ))?
            .label(label.as_str())
            .legend(|(x, y)| PathElement::new([(x, y), (x + 14, y)], RED.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}
