//! # ssdf-viz
//!
//! PNG figures: line plots with axes, units and legends. The DejaVu Sans font is embedded
//! (`assets/DejaVuSans.ttf`, licence in `assets/DejaVuSans-LICENSE.txt`), so no system font
//! libraries are needed. Files are written atomically (temporary file, then rename).
//! [`viewer`] writes the interactive 3-D view (one offline HTML file with three.js).

pub mod viewer;

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Errors while drawing or writing a figure.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// Drawing failed.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The output file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// Nothing to plot.
    #[error("nothing to plot in {0}")]
    Empty(String),
}

fn register_font() {
    REGISTER.call_once(|| {
        // The embedded font is valid; a failure here would be a build defect.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One line of a plot.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// RGB colour.
    pub color: (u8, u8, u8),
    /// Dashed (drawn as points) instead of a solid line.
    pub dashed: bool,
}

/// One panel: title, axis labels (with units), series, optional log-scale y.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Lines.
    pub series: Vec<Series>,
}

/// Standard colours.
pub const BLUE: (u8, u8, u8) = (31, 119, 180);
/// Standard colours.
pub const ORANGE: (u8, u8, u8) = (255, 127, 14);
/// Standard colours.
pub const GREEN: (u8, u8, u8) = (44, 160, 44);
/// Standard colours.
pub const RED: (u8, u8, u8) = (214, 39, 40);
/// Standard colours.
pub const PURPLE: (u8, u8, u8) = (148, 103, 189);

/// The figures' palette: one meaning per colour, the same in every PNG and in the 3-D view.
pub mod palette {
    /// The uncertainty-unaware path (RRT-Connect baseline).
    pub const UNAWARE: (u8, u8, u8) = super::RED;
    /// The proposed (chance-constrained) path.
    pub const PROPOSED: (u8, u8, u8) = super::GREEN;
    /// The planner's risk bound.
    pub const BOUND: (u8, u8, u8) = super::PURPLE;
    /// The distance model's μ.
    pub const MODEL: (u8, u8, u8) = super::ORANGE;
    /// The distance model's μ + σ.
    pub const MODEL_PLUS_SIGMA: (u8, u8, u8) = (253, 184, 99);
    /// The distance model's μ − σ.
    pub const MODEL_MINUS_SIGMA: (u8, u8, u8) = (166, 54, 3);
    /// The truth: the true objects, the true distances.
    pub const TRUTH: (u8, u8, u8) = (30, 30, 30);
    /// The sensed spheres.
    pub const SENSED: (u8, u8, u8) = super::BLUE;
    /// The noise-free obstacles (the table).
    pub const TABLE: (u8, u8, u8) = (140, 100, 60);
    /// The robot at the start configuration.
    pub const ROBOT_START: (u8, u8, u8) = (160, 160, 160);
    /// The robot at the goal configuration.
    pub const ROBOT_GOAL: (u8, u8, u8) = (90, 90, 90);

    /// `#rrggbb` of a colour (for the 3-D view).
    pub fn hex(c: (u8, u8, u8)) -> String {
        format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
    }
}

/// How a legend entry is drawn.
#[derive(Clone, Copy)]
enum Swatch {
    Line,
    Dots,
    Fill,
}

/// Width of the legend column to the right of each plot (px).
const LEGEND_W: u32 = 300;

/// Draws legend entries (label, colour, swatch) top-down into `area`, which holds no data.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(String, (u8, u8, u8), Swatch)],
    top: i32,
) -> Result<(), String> {
    let style = ("sans-serif", 14).into_font().color(&BLACK);
    let mut y = top;
    let (w, _) = area.dim_in_pixel();
    for (label, color, swatch) in entries {
        let c = RGBColor(color.0, color.1, color.2);
        match swatch {
            Swatch::Line => area.draw(&PathElement::new(vec![(8, y), (30, y)], c.stroke_width(3))),
            Swatch::Dots => {
                for x in [10, 19, 28] {
                    area.draw(&Circle::new((x, y), 2, c.filled())).map_err(|e| e.to_string())?;
                }
                Ok(())
            }
            Swatch::Fill => area.draw(&Rectangle::new([(8, y - 6), (30, y + 6)], c.mix(0.6).filled())),
        }
        .map_err(|e| e.to_string())?;
        // Long labels wrap onto a second line within the column.
        let max_chars = ((w as usize).saturating_sub(44) / 8).max(10);
        let mut lines = vec![String::new()];
        for word in label.split(' ') {
            let last = lines.last_mut().expect("one line at least");
            if !last.is_empty() && last.chars().count() + 1 + word.chars().count() > max_chars {
                lines.push(word.to_string());
            } else {
                if !last.is_empty() {
                    last.push(' ');
                }
                last.push_str(word);
            }
        }
        for (i, l) in lines.iter().enumerate() {
            area.draw(&Text::new(l.clone(), (38, y - 8 + 17 * i as i32), style.clone())).map_err(|e| e.to_string())?;
        }
        y += 17 * lines.len() as i32 + 8;
    }
    Ok(())
}

fn bounds(p: &Panel) -> Option<((f64, f64), (f64, f64))> {
    let pts = p.series.iter().flat_map(|s| s.points.iter()).filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    let mut any = false;
    for &(x, y) in pts {
        any = true;
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !any {
        return None;
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.08).max(1e-9);
    Some(((x0, x1), (y0 - pad, y1 + pad)))
}

/// A temporary file beside `path` of this writer alone (process and call): concurrent writers
/// of one PNG never share it.
fn unique_temp(path: &Path) -> std::path::PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.{}.partial.png", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed)))
}

/// Draws panels in a grid of `cols` columns into a PNG of `width × height` pixels; each panel's
/// legend in a column to its right. A series with an empty label has no legend entry.
pub fn plot_panels(path: &Path, panels: &[Panel], cols: usize, width: u32, height: u32) -> Result<(), VizError> {
    register_font();
    let p = path.display().to_string();
    let err = |e: String| VizError::Draw { path: p.clone(), message: e };
    if panels.is_empty() || panels.iter().all(|x| bounds(x).is_none()) {
        return Err(VizError::Empty(p.clone()));
    }
    let tmp = unique_temp(path);
    // The output folder must be writable: its own error (not the image encoder's) names it.
    std::fs::File::create(&tmp).map_err(|e| err(e.to_string()))?;
    let drawn = (|| -> Result<(), VizError> {
        let root = BitMapBackend::new(&tmp, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let cols = cols.max(1);
        let rows = panels.len().div_ceil(cols);
        let areas = root.split_evenly((rows, cols));
        for (panel, area) in panels.iter().zip(areas.iter()) {
            let Some(((x0, x1), (y0, y1))) = bounds(panel) else { continue };
            // The legend has its own column: it never covers the data.
            let (aw, _) = area.dim_in_pixel();
            let (plot_area, legend_area) = area.split_horizontally(aw.saturating_sub(LEGEND_W).max(aw / 2));
            let mut chart = ChartBuilder::on(&plot_area)
                .caption(&panel.title, ("sans-serif", 20))
                .margin(12)
                .x_label_area_size(42)
                .y_label_area_size(64)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| err(e.to_string()))?;
            chart
                .configure_mesh()
                .x_desc(&panel.x_label)
                .y_desc(&panel.y_label)
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 15))
                .draw()
                .map_err(|e| err(e.to_string()))?;
            let mut entries = Vec::new();
            for s in &panel.series {
                let c = RGBColor(s.color.0, s.color.1, s.color.2);
                let pts: Vec<(f64, f64)> =
                    s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
                if s.dashed {
                    chart
                        .draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 2, c.filled())))
                        .map_err(|e| err(e.to_string()))?;
                } else {
                    chart.draw_series(LineSeries::new(pts, c.stroke_width(2))).map_err(|e| err(e.to_string()))?;
                }
                if !s.label.is_empty() {
                    entries.push((s.label.clone(), s.color, if s.dashed { Swatch::Dots } else { Swatch::Line }));
                }
            }
            draw_legend(&legend_area, &entries, 48).map_err(err)?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
        Ok(())
    })();
    let result = drawn.and_then(|()| std::fs::rename(&tmp, path).map_err(|e| err(e.to_string())));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_non_blank_png() {
        let dir = std::env::temp_dir().join(format!("ssdf-viz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.png");
        let panel = Panel {
            title: "test".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            series: vec![Series {
                label: "line".into(),
                points: (0..50).map(|i| (i as f64, (i as f64 / 5.0).sin())).collect(),
                color: BLUE,
                dashed: false,
            }],
        };
        plot_panels(&path, &[panel], 1, 400, 300).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 3000, "suspiciously small PNG: {} bytes", bytes.len());
        assert!(plot_panels(&dir.join("e.png"), &[], 1, 100, 100).is_err());
        assert!(!dir.join("e.png").exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}

/// A 2-D shape in a scene view (metres).
#[derive(Clone, Debug)]
pub enum Shape2 {
    /// A circle (a projected sphere).
    Circle {
        /// Centre.
        centre: (f64, f64),
        /// Radius.
        radius: f64,
    },
    /// A closed polygon (a projected box or cylinder).
    Polygon(Vec<(f64, f64)>),
    /// An open polyline (a projected path).
    Polyline(Vec<(f64, f64)>),
}

/// A group of shapes drawn in one style with one legend entry.
#[derive(Clone, Debug)]
pub struct Layer {
    /// Legend label.
    pub label: String,
    /// RGB colour.
    pub color: (u8, u8, u8),
    /// Fill opacity (0 = outline only).
    pub fill_alpha: f64,
    /// Outline and line width (px).
    pub stroke_px: u32,
    /// Shapes.
    pub shapes: Vec<Shape2>,
}

/// One orthographic view.
#[derive(Clone, Debug)]
pub struct View {
    /// Title.
    pub title: String,
    /// Horizontal axis label (with unit).
    pub x_label: String,
    /// Vertical axis label.
    pub y_label: String,
    /// Layers, drawn in order.
    pub layers: Vec<Layer>,
}

/// Draws views side by side with equal axis scales (metres) and axes, and one legend for all
/// of them in a column on the right (the first view's layers).
pub fn plot_views(path: &Path, views: &[View], width: u32, height: u32) -> Result<(), VizError> {
    register_font();
    let p = path.display().to_string();
    let err = |e: String| VizError::Draw { path: p.clone(), message: e };
    if views.is_empty() {
        return Err(VizError::Empty(p.clone()));
    }
    let tmp = unique_temp(path);
    // The output folder must be writable: its own error (not the image encoder's) names it.
    std::fs::File::create(&tmp).map_err(|e| err(e.to_string()))?;
    let drawn = (|| -> Result<(), VizError> {
        let root = BitMapBackend::new(&tmp, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        // The legend has its own column on the right: it never covers the data.
        let (views_area, legend_area) = root.split_horizontally(width.saturating_sub(LEGEND_W).max(width / 2));
        let width = width.saturating_sub(LEGEND_W).max(width / 2);
        let areas = views_area.split_evenly((1, views.len()));
        if let Some(v) = views.first() {
            let entries: Vec<_> = v
                .layers
                .iter()
                .filter(|l| !l.label.is_empty())
                .map(|l| {
                    let line = l.shapes.iter().all(|s| matches!(s, Shape2::Polyline(_)));
                    (l.label.clone(), l.color, if line { Swatch::Line } else { Swatch::Fill })
                })
                .collect();
            draw_legend(&legend_area, &entries, 60).map_err(err)?;
        }
        for (view, area) in views.iter().zip(areas.iter()) {
            let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
            for l in &view.layers {
                for s in &l.shapes {
                    let pts: Vec<(f64, f64)> = match s {
                        Shape2::Circle { centre, radius } => {
                            vec![(centre.0 - radius, centre.1 - radius), (centre.0 + radius, centre.1 + radius)]
                        }
                        Shape2::Polygon(v) | Shape2::Polyline(v) => v.clone(),
                    };
                    for (x, y) in pts {
                        x0 = x0.min(x);
                        x1 = x1.max(x);
                        y0 = y0.min(y);
                        y1 = y1.max(y);
                    }
                }
            }
            if !x0.is_finite() {
                continue;
            }
            // Equal scale: pad the shorter extent (panel aspect ≈ (w/n − 80) : (h − 80)).
            let (pw, ph) = ((width as f64 / views.len() as f64) - 90.0, height as f64 - 90.0);
            let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            let mut hw = 0.5 * (x1 - x0) * 1.05 + 0.05;
            let mut hh = 0.5 * (y1 - y0) * 1.05 + 0.05;
            if hw / hh < pw / ph {
                hw = hh * pw / ph;
            } else {
                hh = hw * ph / pw;
            }
            let mut chart = ChartBuilder::on(area)
                .caption(&view.title, ("sans-serif", 20))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d(cx - hw..cx + hw, cy - hh..cy + hh)
                .map_err(|e| err(e.to_string()))?;
            chart
                .configure_mesh()
                .x_desc(&view.x_label)
                .y_desc(&view.y_label)
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 14))
                .light_line_style(WHITE.mix(0.0))
                .draw()
                .map_err(|e| err(e.to_string()))?;
            let px_per_m = pw / (2.0 * hw);
            for l in &view.layers {
                let c = RGBColor(l.color.0, l.color.1, l.color.2);
                let fill = c.mix(l.fill_alpha);
                for s in &l.shapes {
                    match s {
                        Shape2::Circle { centre, radius } => {
                            let r = ((radius * px_per_m).round() as i32).max(1);
                            let a = if l.fill_alpha > 0.0 {
                                chart.draw_series(std::iter::once(Circle::new(*centre, r, fill.filled())))
                            } else {
                                chart.draw_series(std::iter::once(Circle::new(*centre, r, c.stroke_width(l.stroke_px))))
                            };
                            a.map_err(|e| err(e.to_string()))?
                        }
                        Shape2::Polygon(v) => {
                            let mut closed = v.clone();
                            if let Some(f) = v.first() {
                                closed.push(*f);
                            }
                            if l.fill_alpha > 0.0 {
                                chart
                                    .draw_series(std::iter::once(Polygon::new(v.clone(), fill.filled())))
                                    .map_err(|e| err(e.to_string()))?;
                            }
                            chart
                                .draw_series(std::iter::once(PathElement::new(closed, c.stroke_width(l.stroke_px))))
                                .map_err(|e| err(e.to_string()))?
                        }
                        Shape2::Polyline(v) => chart
                            .draw_series(std::iter::once(PathElement::new(v.clone(), c.stroke_width(l.stroke_px))))
                            .map_err(|e| err(e.to_string()))?,
                    };
                }
            }
        }
        root.present().map_err(|e| err(e.to_string()))?;
        Ok(())
    })();
    let result = drawn.and_then(|()| std::fs::rename(&tmp, path).map_err(|e| err(e.to_string())));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
