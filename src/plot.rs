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

/// One chart of a figure: its y axis and its lines.
#[derive(Clone, Debug)]
pub struct Panel {
    /// The y axis's label.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
}

/// Draws `series` as lines into `path` (.svg or .png), 900 × 500.
pub fn lines(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> Result<(), PlotError> {
    let panel = Panel {
        y_label: y_label.to_string(),
        series: series.to_vec(),
    };
    panels(path, title, x_label, &[panel])
}

/// Draws charts one above the other, sharing the x axis's label, into `path` (.svg or
/// .png), 900 wide and 500 for the first chart, 300 for each more.
pub fn panels(path: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<(), PlotError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let size = (900, 500 + 300 * panels.len().saturating_sub(1) as u32);
    match ext.as_str() {
        "svg" => draw(SVGBackend::new(path, size).into_drawing_area(), title, x_label, panels),
        "png" => draw(
            BitMapBackend::new(path, size).into_drawing_area(),
            title,
            x_label,
            panels,
        ),
        _ => Err(PlotError::Format(path.display().to_string())),
    }
}

/// The corner of the plotting area with the fewest points near it, for the legend: it must
/// not hide the lines' last points.
fn emptiest_corner(series: &[Series], (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> SeriesLabelPosition {
    let near = |right: bool, top: bool| {
        series
            .iter()
            .flat_map(|s| &s.points)
            .filter(|&&(x, y)| {
                let fx = (x - x0) / (x1 - x0);
                let fy = (y - y0) / (y1 - y0);
                (if right { fx > 0.6 } else { fx < 0.4 }) && (if top { fy > 0.7 } else { fy < 0.3 })
            })
            .count()
    };
    [
        (SeriesLabelPosition::LowerRight, near(true, false)),
        (SeriesLabelPosition::UpperRight, near(true, true)),
        (SeriesLabelPosition::LowerLeft, near(false, false)),
        (SeriesLabelPosition::UpperLeft, near(false, true)),
    ]
    .into_iter()
    .min_by_key(|&(_, n)| n)
    .map(|(corner, _)| corner)
    .expect("four corners")
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    panels: &[Panel],
) -> Result<(), PlotError> {
    let e = |err: &dyn std::fmt::Display| PlotError::Draw(err.to_string());
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let all = panels
        .iter()
        .flat_map(|p| &p.series)
        .flat_map(|s| &s.points)
        .filter(finite);
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut whole = true;
    for &(x, _) in all {
        (x0, x1) = (x0.min(x), x1.max(x));
        whole &= x.fract() == 0.0;
    }
    if x0 > x1 {
        return Err(PlotError::Empty);
    }
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let text = font_available();
    root.fill(&WHITE).map_err(|err| e(&err))?;
    let (head, body) = if text {
        root.split_vertically(30)
    } else {
        root.split_vertically(0)
    };
    if text {
        head.titled(title, ("sans-serif", 18)).map_err(|err| e(&err))?;
    }
    let first = 500.0 / (500.0 + 300.0 * panels.len().saturating_sub(1) as f64);
    let areas = match panels.len() {
        1 => vec![body],
        n => {
            let height = body.dim_in_pixel().1 as f64;
            let mut breaks = vec![(height * first) as i32];
            breaks.extend(
                (1..n - 1).map(|i| (height * first + i as f64 * height * (1.0 - first) / (n - 1) as f64) as i32),
            );
            body.split_by_breakpoints(Vec::<i32>::new(), breaks)
        }
    };
    for (panel, area) in panels.iter().zip(areas) {
        let points = panel.series.iter().flat_map(|s| &s.points).filter(finite);
        let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
        for &(_, y) in points {
            (y0, y1) = (y0.min(y), y1.max(y));
        }
        if y0 > y1 {
            (y0, y1) = (0.0, 1.0);
        }
        let pad = ((y1 - y0) * 0.05).max(1e-3);
        let (y0, y1) = (y0 - pad, y1 + pad);
        let mut builder = ChartBuilder::on(&area);
        builder.margin(15).x_label_area_size(40).y_label_area_size(55);
        let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(|err| e(&err))?;
        let mut mesh = chart.configure_mesh();
        let whole_ticks = |x: &f64| format!("{x:.0}");
        if text {
            mesh.x_desc(x_label).y_desc(panel.y_label.as_str());
            if whole {
                // Counts read as counts: no "2.0", and no ticks between them.
                let span = (x1 - x0).round() as usize + 1;
                mesh.x_labels(span.min(12)).x_label_formatter(&whole_ticks);
            }
        } else {
            mesh.disable_x_mesh().disable_y_mesh().x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|err| e(&err))?;
        let n = panel.series.len();
        for (i, s) in panel.series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            // Earlier lines wider, and each with marks of its own shape, so that one line
            // lying on another still shows both.
            let width = 2 + 2 * (n - 1 - i) as u32;
            let line = chart
                .draw_series(LineSeries::new(s.points.iter().copied(), color.stroke_width(width)))
                .map_err(|err| e(&err))?;
            if text {
                line.label(s.name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(width)));
            }
            let points = s.points.iter().copied();
            match i % 3 {
                0 => chart
                    .draw_series(points.map(|p| Circle::new(p, 4, color.filled())))
                    .map(|_| ()),
                1 => chart
                    .draw_series(points.map(|p| TriangleMarker::new(p, 5, color.filled())))
                    .map(|_| ()),
                _ => chart
                    .draw_series(points.map(|p| Cross::new(p, 5, color.stroke_width(2))))
                    .map(|_| ()),
            }
            .map_err(|err| e(&err))?;
        }
        if text {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .position(emptiest_corner(&panel.series, (x0, x1), (y0, y1)))
                .draw()
                .map_err(|err| e(&err))?;
        }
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

    #[test]
    fn the_legend_goes_where_the_lines_are_not() {
        // Lines that end low on the right: the legend must not sit at the lower right.
        let falling = [Series {
            name: "v".into(),
            points: (0..10).map(|i| (i as f64, 10.0 - i as f64)).collect(),
        }];
        let corner = emptiest_corner(&falling, (0.0, 9.0), (1.0, 10.0));
        assert!(
            matches!(corner, SeriesLabelPosition::UpperRight | SeriesLabelPosition::LowerLeft),
            "{corner:?}"
        );
        let rising = [Series {
            name: "a".into(),
            points: (0..10).map(|i| (i as f64, i as f64)).collect(),
        }];
        let corner = emptiest_corner(&rising, (0.0, 9.0), (0.0, 9.0));
        assert!(
            matches!(corner, SeriesLabelPosition::LowerRight | SeriesLabelPosition::UpperLeft),
            "{corner:?}"
        );
    }

    #[test]
    fn panels_share_a_figure() {
        let dir = tempfile::tempdir().unwrap();
        let one = |name: &str, y: f64| Series {
            name: name.into(),
            points: vec![(1.0, y), (2.0, y / 2.0)],
        };
        let path = dir.path().join("p.svg");
        let figure = [
            Panel {
                y_label: "mean V".into(),
                series: vec![one("a", -2.0)],
            },
            Panel {
                y_label: "error".into(),
                series: vec![one("a", 0.4)],
            },
        ];
        panels(&path, "t", "examples", &figure).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("height=\"800\""), "two panels: 500 + 300 high");
        if font_available() {
            assert!(text.contains("mean V") && text.contains("error"), "each panel's axis");
        }
    }
}
