//! Line charts for the offline tools' figures, written as SVG or PNG (by the file's
//! extension) with plotters.
//!
//! Text is laid out with a TrueType font found on the system (`GESTURED_FONT`, or the usual
//! DejaVu / Liberation locations); without one, charts are drawn without text.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

/// One named line.
#[derive(Clone, Debug)]
pub struct Series {
    /// Its legend.
    pub name: String,
    /// (x, y) points, in order.
    pub points: Vec<(f64, f64)>,
}

/// Errors from drawing a chart.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Neither .svg nor .png.
    #[error("{0}: give the plot a .svg or .png name")]
    Format(String),
    /// Nothing to draw.
    #[error("no points to plot")]
    Empty,
    /// The backend failed.
    #[error("drawing failed: {0}")]
    Draw(String),
}

const FONT_PATHS: [&str; 5] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation/LiberationSans-Regular.ttf",
];

/// Registers a system font for plotters once; whether one was found.
fn font_available() -> bool {
    static FOUND: OnceLock<bool> = OnceLock::new();
    *FOUND.get_or_init(|| {
        let env = std::env::var("GESTURED_FONT").ok();
        let candidates = env.iter().map(String::as_str).chain(FONT_PATHS);
        for path in candidates {
            if let Ok(bytes) = std::fs::read(path) {
                // plotters keeps fonts for the life of the process.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// Draws `series` as lines into `path` (.svg or .png), 900 × 500.
pub fn lines(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> Result<(), PlotError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let size = (900, 500);
    match ext.as_str() {
        "svg" => draw(
            SVGBackend::new(path, size).into_drawing_area(),
            title,
            x_label,
            y_label,
            series,
        ),
        "png" => draw(
            BitMapBackend::new(path, size).into_drawing_area(),
            title,
            x_label,
            y_label,
            series,
        ),
        _ => Err(PlotError::Format(path.display().to_string())),
    }
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    let e = |err: &dyn std::fmt::Display| PlotError::Draw(err.to_string());
    let all = series.iter().flat_map(|s| &s.points);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in all.filter(|(x, y)| x.is_finite() && y.is_finite()) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        return Err(PlotError::Empty);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-3);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let text = font_available();
    root.fill(&WHITE).map_err(|err| e(&err))?;
    let mut builder = ChartBuilder::on(&root);
    builder.margin(15).x_label_area_size(40).y_label_area_size(55);
    if text {
        builder.caption(title, ("sans-serif", 18));
    }
    let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(|err| e(&err))?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc(x_label).y_desc(y_label);
    } else {
        mesh.disable_x_mesh().disable_y_mesh().x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|err| e(&err))?;
    for (i, s) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let line = chart
            .draw_series(LineSeries::new(s.points.iter().copied(), color.stroke_width(2)))
            .map_err(|err| e(&err))?;
        if text {
            line.label(s.name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(|err| e(&err))?;
    }
    root.present().map_err(|err| e(&err))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_svg_and_png_and_refuses_other_names() {
        let dir = tempfile::tempdir().unwrap();
        let series = vec![
            Series {
                name: "a".into(),
                points: vec![(0.0, 0.5), (1.0, 0.7), (2.0, 0.9)],
            },
            Series {
                name: "b".into(),
                points: vec![(0.0, 0.4), (2.0, 0.6)],
            },
        ];
        let svg = dir.path().join("c.svg");
        lines(&svg, "t", "x", "y", &series).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.starts_with("<svg") && text.contains("<polyline"), "{text}");
        let png = dir.path().join("c.png");
        lines(&png, "t", "x", "y", &series).unwrap();
        assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
        assert!(matches!(
            lines(&dir.path().join("c.txt"), "t", "x", "y", &series),
            Err(PlotError::Format(_))
        ));
        assert!(matches!(lines(&svg, "t", "x", "y", &[]), Err(PlotError::Empty)));
    }
}
