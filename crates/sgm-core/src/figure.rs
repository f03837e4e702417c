//! The pieces every figure shares (`sgm-eval --plot`, the community figure, `sgm-sim navigate
//! --plot`): text, titles, axes with ticks in the data's unit at equal scale, and a legend
//! column.
//!
//! Text is the DejaVu Sans subset in `fonts/` (compiled in), laid out and rasterised here with
//! ab_glyph (pure Rust: no system font library, the same pixels on every machine). Plotters
//! draws the lines and shapes but no text: its `ttf` feature needs font-kit and fontconfig, and
//! its `ab_glyph` feature (0.3.7) drops each glyph's left side bearing, which spaces letters
//! unevenly ("me tres"); so axes, ticks and labels are drawn by [`axes`] too.
//!
//! ```text
//! ┌──────────────────────────────────────┬────────────┐
//! │ title (one or two lines)             │            │
//! ├──────────────────────────────────────┤  legend    │
//! │            panel caption             │  ── key    │
//! │   y [m]  ┌───────────────┐           │  ●  key    │
//! │     2.0 ─┤ equal scale   │           │            │
//! │          └─┬─────────────┘           │            │
//! │           0.0    x [m]               │            │
//! └──────────────────────────────────────┴────────────┘
//! ```

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, GlyphId, PxScale, ScaleFont, point};
use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// DejaVu Sans, cut to the characters the figures use (see `fonts/README.md`).
pub const FONT: &[u8] = include_bytes!("../fonts/DejaVuSans-sgm.ttf");

/// A PNG's drawing area.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
/// A chart in data coordinates on a PNG.
pub type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Tick labels.
pub const TICK_SIZE: u32 = 14;
/// Axis names, legend text.
pub const LABEL_SIZE: u32 = 15;
/// A panel's title.
pub const PANEL_TITLE_SIZE: u32 = 17;
/// The figure's title.
pub const TITLE_SIZE: u32 = 20;
/// Width of the legend column.
pub const LEGEND_WIDTH: u32 = 270;

/// The parsed [`FONT`].
fn font() -> &'static FontRef<'static> {
    static FONT_REF: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT_REF.get_or_init(|| {
        // Compiled in and parsed by a test: failing here is a build defect, not an input error.
        FontRef::try_from_slice(FONT).expect("fonts/DejaVuSans-sgm.ttf parses")
    })
}

/// A plotters drawing error as an `anyhow` one (the caller adds the file).
pub fn drawing<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e:?}")
}

/// Where a text's anchor point sits on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    /// The anchor is at the text's start (left, or top).
    Start,
    /// The anchor is at its middle.
    Middle,
    /// The anchor is at its end (right, or bottom).
    End,
}

/// How to draw a piece of text.
#[derive(Debug, Clone, Copy)]
pub struct TextStyle {
    /// Pixels per em.
    pub size: u32,
    /// Its colour.
    pub colour: RGBColor,
    /// Horizontal placement of the anchor.
    pub h: Align,
    /// Vertical placement of the anchor (the line's ascent to descent).
    pub v: Align,
    /// Read bottom to top (a y axis's name).
    pub vertical: bool,
}

impl TextStyle {
    /// Black text of `size` px, anchored at its top left.
    pub fn new(size: u32) -> Self {
        TextStyle {
            size,
            colour: BLACK,
            h: Align::Start,
            v: Align::Start,
            vertical: false,
        }
    }

    /// The same in `colour`.
    pub fn colour(self, colour: RGBColor) -> Self {
        TextStyle { colour, ..self }
    }

    /// The same anchored at (`h`, `v`).
    pub fn anchor(self, h: Align, v: Align) -> Self {
        TextStyle { h, v, ..self }
    }

    /// The same turned to read bottom to top.
    pub fn vertical(self) -> Self {
        TextStyle {
            vertical: true,
            ..self
        }
    }
}

/// `text` laid out along a line at `size` px from `origin`: each glyph with its pen position
/// (advances and kerning summed from the origin, so a glyph's position does not depend on
/// where the sum started rounding), and where the pen ends.
fn layout(text: &str, size: u32, origin: f32) -> (Vec<(GlyphId, f32)>, f32) {
    let scaled = font().as_scaled(PxScale::from(size as f32));
    let mut glyphs = Vec::with_capacity(text.len());
    let mut pen = origin;
    let mut prev = None;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(p) = prev {
            pen += scaled.kern(p, id);
        }
        glyphs.push((id, pen));
        pen += scaled.h_advance(id);
        prev = Some(id);
    }
    (glyphs, pen)
}

/// Width of `text` at `size` px: the sum of its advances and kerning.
pub fn text_width(text: &str, size: u32) -> f32 {
    layout(text, size, 0.0).1
}

/// Draws `text` (one line) on `area` with its anchor at `at` (the area's pixels).
pub fn draw_text(area: &Area<'_>, text: &str, at: (i32, i32), style: TextStyle) -> Result<()> {
    let f = font();
    let scale = PxScale::from(style.size as f32);
    let scaled = f.as_scaled(scale);
    let (ascent, descent) = (scaled.ascent(), scaled.descent());
    let width = text_width(text, style.size);
    let offset = |align, length: f32| match align {
        Align::Start => 0.0,
        Align::Middle => -length / 2.0,
        Align::End => -length,
    };
    // Layout along the line: x from the anchor along the text, y down from the anchor.
    let x0 = offset(style.h, width);
    let y0 = offset(style.v, ascent - descent) + ascent;
    let mut failed = None;
    for (id, pen) in layout(text, style.size, x0).0 {
        let glyph = id.with_scale_and_position(scale, point(pen, y0));
        let Some(outline) = f.outline_glyph(glyph) else {
            continue;
        };
        let bounds = outline.px_bounds();
        outline.draw(|gx, gy, coverage| {
            if coverage <= 0.0 || failed.is_some() {
                return;
            }
            let lx = bounds.min.x as i32 + gx as i32;
            let ly = bounds.min.y as i32 + gy as i32;
            let (px, py) = if style.vertical {
                (at.0 + ly, at.1 - lx)
            } else {
                (at.0 + lx, at.1 + ly)
            };
            let colour = style.colour.mix(coverage.min(1.0) as f64);
            if let Err(e) = area.draw_pixel((px, py), &colour) {
                failed = Some(drawing(e));
            }
        });
    }
    failed.map_or(Ok(()), Err)
}

/// Draws `lines` (the first in [`TITLE_SIZE`], the rest smaller and grey) across the top of
/// `area` and returns the area below them.
pub fn title<'a>(area: &Area<'a>, lines: &[String]) -> Result<Area<'a>> {
    let mut y = 8;
    for (i, line) in lines.iter().enumerate() {
        let style = if i == 0 {
            TextStyle::new(TITLE_SIZE)
        } else {
            TextStyle::new(LABEL_SIZE).colour(RGBColor(80, 80, 80))
        };
        draw_text(area, line, (14, y), style)?;
        y += style.size as i32 + 8;
    }
    Ok(area.split_vertically(y + 4).1)
}

/// Splits `area` into the panels' part (left) and a legend column of [`LEGEND_WIDTH`] (right).
pub fn with_legend_column<'a>(area: &Area<'a>) -> (Area<'a>, Area<'a>) {
    let (w, _) = area.dim_in_pixel();
    area.split_horizontally(w.saturating_sub(LEGEND_WIDTH))
}

/// How a legend entry's key is drawn.
#[derive(Debug, Clone)]
pub enum Key {
    /// A line segment of this colour and width.
    Line(RGBAColor, u32),
    /// A line with dots on it (observed tracks).
    DottedLine(RGBAColor, u32),
    /// A filled dot of this radius.
    Dot(RGBAColor, u32),
    /// A filled square.
    Square(RGBAColor),
    /// A cross.
    Cross(RGBAColor),
    /// Several colours side by side (one per group).
    Swatches(Vec<RGBAColor>),
    /// Line segments of one colour at rising opacity (probability).
    Opacities(RGBAColor),
    /// A white-to-colour ramp (a heatmap's scale).
    Ramp(RGBColor),
    /// No key: a heading or a note.
    None,
}

/// One legend row.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Its key.
    pub key: Key,
    /// Its text.
    pub text: String,
}

impl Entry {
    /// An entry.
    pub fn new(key: Key, text: impl Into<String>) -> Self {
        Entry {
            key,
            text: text.into(),
        }
    }
}

/// Draws `entries` top to bottom into `area` (a legend column), each key left of its text
/// (which may run over several lines, split at `\n`).
pub fn legend(area: &Area<'_>, entries: &[Entry]) -> Result<()> {
    let row = LABEL_SIZE as i32 + 12;
    let (x0, x1, tx) = (10, 44, 54);
    let mut y = 50;
    for entry in entries {
        let c = y + LABEL_SIZE as i32 / 2;
        match &entry.key {
            Key::Line(colour, width) => area
                .draw(&PathElement::new(
                    vec![(x0, c), (x1, c)],
                    colour.stroke_width(*width),
                ))
                .map_err(drawing)?,
            Key::DottedLine(colour, width) => {
                area.draw(&PathElement::new(
                    vec![(x0, c), (x1, c)],
                    colour.stroke_width(*width),
                ))
                .map_err(drawing)?;
                for x in [x0 + 4, (x0 + x1) / 2, x1 - 4] {
                    area.draw(&Circle::new((x, c), 3, colour.filled()))
                        .map_err(drawing)?;
                }
            }
            Key::Dot(colour, r) => area
                .draw(&Circle::new(((x0 + x1) / 2, c), *r, colour.filled()))
                .map_err(drawing)?,
            Key::Square(colour) => {
                let m = (x0 + x1) / 2;
                area.draw(&Rectangle::new(
                    [(m - 6, c - 6), (m + 6, c + 6)],
                    colour.filled(),
                ))
                .map_err(drawing)?
            }
            Key::Cross(colour) => area
                .draw(&Cross::new(((x0 + x1) / 2, c), 7, colour.stroke_width(3)))
                .map_err(drawing)?,
            Key::Swatches(colours) => {
                let n = colours.len().max(1) as i32;
                let w = (x1 - x0) / n;
                for (i, colour) in colours.iter().enumerate() {
                    let a = x0 + i as i32 * w;
                    area.draw(&Rectangle::new(
                        [(a, c - 5), (a + w - 2, c + 5)],
                        colour.filled(),
                    ))
                    .map_err(drawing)?;
                }
            }
            Key::Opacities(colour) => {
                for (i, alpha) in [0.15, 0.45, 1.0].into_iter().enumerate() {
                    let yy = c - 5 + 5 * i as i32;
                    area.draw(&PathElement::new(
                        vec![(x0, yy), (x1, yy)],
                        colour.mix(alpha).stroke_width(2),
                    ))
                    .map_err(drawing)?;
                }
            }
            Key::Ramp(colour) => {
                for x in x0..x1 {
                    let v = (x - x0) as f64 / (x1 - x0 - 1) as f64;
                    area.draw(&Rectangle::new(
                        [(x, c - 6), (x + 1, c + 6)],
                        shade(*colour, v).filled(),
                    ))
                    .map_err(drawing)?;
                }
                area.draw(&Rectangle::new(
                    [(x0, c - 6), (x1, c + 6)],
                    BLACK.stroke_width(1),
                ))
                .map_err(drawing)?;
            }
            Key::None => {}
        }
        let at = if matches!(entry.key, Key::None) {
            x0
        } else {
            tx
        };
        for (i, line) in entry.text.lines().enumerate() {
            let yy = y + i as i32 * (LABEL_SIZE as i32 + 4);
            draw_text(area, line, (at, yy), TextStyle::new(LABEL_SIZE))?;
        }
        let lines = entry.text.lines().count().max(1) as i32;
        y += row + (lines - 1) * (LABEL_SIZE as i32 + 4);
    }
    Ok(())
}

/// `colour` at strength `v` in [0, 1] over white (a heatmap cell).
pub fn shade(colour: RGBColor, v: f64) -> RGBColor {
    let v = v.clamp(0.0, 1.0);
    let mix = |hi: u8| (255.0 - v * (255.0 - hi as f64)).round() as u8;
    RGBColor(mix(colour.0), mix(colour.1), mix(colour.2))
}

/// Axis ranges around `points` with equal scale on both axes for a plotting area `w × h` pixels
/// wide: the data's bounding box with an 8 % margin (at least `min_half` either side), the
/// narrower axis widened about its centre to the area's aspect.
pub fn equal_ranges(
    points: impl IntoIterator<Item = (f64, f64)>,
    (w, h): (u32, u32),
    min_half: f64,
) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in points {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 0.0, 0.0, 0.0);
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut hx = ((x1 - x0) * 0.54).max(min_half);
    let mut hy = ((y1 - y0) * 0.54).max(min_half);
    let aspect = w.max(1) as f64 / h.max(1) as f64;
    if hx / hy < aspect {
        hx = hy * aspect;
    } else {
        hy = hx / aspect;
    }
    ((cx - hx, cx + hx), (cy - hy, cy + hy))
}

/// Space for the x axis's tick labels and name, pixels.
const X_LABEL_AREA: u32 = 46;
/// Space for the y axis's tick labels and name, pixels.
const Y_LABEL_AREA: u32 = 66;
/// Margin around a chart, pixels.
const MARGIN: u32 = 12;

/// Draws `caption` centred across the top of `area` (a panel's title) and returns the area
/// below it.
pub fn caption<'a>(area: &Area<'a>, caption: &str) -> Result<Area<'a>> {
    let (w, _) = area.dim_in_pixel();
    let style = TextStyle::new(PANEL_TITLE_SIZE).anchor(Align::Middle, Align::Start);
    draw_text(area, caption, (w as i32 / 2, 6), style)?;
    Ok(area.split_vertically(PANEL_TITLE_SIZE + 14).1)
}

/// A chart filling `area` with the space [`axes`] needs around it, over `x` × `y`.
pub fn chart<'a, 'b>(area: &'a Area<'b>, x: (f64, f64), y: (f64, f64)) -> Result<Chart<'a, 'b>> {
    ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(drawing)
}

/// A map chart filling `area` (see [`caption`] for a title above it): both axes in `unit` at
/// equal scale (ranges from [`equal_ranges`] over `points`), with ticks, their labels, the names
/// `x [unit]` and `y [unit]`, and a faint grid.
pub fn map_chart<'a, 'b>(
    area: &'a Area<'b>,
    points: impl IntoIterator<Item = (f64, f64)>,
    unit: &str,
    min_half: f64,
) -> Result<Chart<'a, 'b>> {
    let (w, h) = area.dim_in_pixel();
    let plot = (
        w.saturating_sub(2 * MARGIN + Y_LABEL_AREA),
        h.saturating_sub(2 * MARGIN + X_LABEL_AREA),
    );
    let (xr, yr) = equal_ranges(points, plot, min_half);
    let chart = chart(area, xr, yr)?;
    // The same step on both axes, so a grid cell is square.
    let (w, h) = chart.plotting_area().dim_in_pixel();
    let target = (w.min(h) / 90).clamp(3, 8) as usize;
    let step = nice_step((xr.1 - xr.0).min(yr.1 - yr.0), target);
    let x = Axis::numeric(xr, step, format!("x [{unit}]"));
    let y = Axis::numeric(yr, step, format!("y [{unit}]"));
    axes(area, &chart, &x, &y, true)?;
    Ok(chart)
}

/// An axis's ticks (value, label) and name.
#[derive(Debug, Clone)]
pub struct Axis {
    /// Ticks in data coordinates with their labels.
    pub ticks: Vec<(f64, String)>,
    /// The axis's name (with its unit).
    pub name: String,
}

impl Axis {
    /// Ticks at the multiples of `step` inside `range`, labelled with as many decimals as the
    /// step needs.
    pub fn numeric(range: (f64, f64), step: f64, name: String) -> Self {
        let decimals = (-step.log10().floor()).max(0.0) as usize;
        let ticks = ticks(range, step)
            .into_iter()
            .map(|v| {
                let label = format!("{v:.decimals$}");
                // No "-0.0".
                let label = if label
                    .trim_start_matches('-')
                    .chars()
                    .all(|c| c == '0' || c == '.')
                {
                    label.trim_start_matches('-').to_string()
                } else {
                    label
                };
                (v, label.replace('-', "−"))
            })
            .collect();
        Axis { ticks, name }
    }
}

/// The 1-2-5 step that divides `span` into the number of intervals nearest `target`.
pub fn nice_step(span: f64, target: usize) -> f64 {
    let target = target.max(1) as f64;
    let raw = (span / target).max(1e-12);
    let magnitude = 10f64.powf(raw.log10().floor());
    [0.5, 1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * magnitude)
        .min_by(|a, b| {
            let miss = |s: f64| (span / s - target).abs();
            miss(*a).total_cmp(&miss(*b))
        })
        .unwrap_or(magnitude)
}

/// The multiples of `step` inside `range` (ends included).
pub fn ticks(range: (f64, f64), step: f64) -> Vec<f64> {
    let (lo, hi) = (range.0.min(range.1), range.0.max(range.1));
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// Draws `chart`'s frame, the ticks of `x` and `y` with their labels and names, and (with
/// `grid`) faint lines at the ticks, on `area` (the area the chart was built on).
pub fn axes(area: &Area<'_>, chart: &Chart<'_, '_>, x: &Axis, y: &Axis, grid: bool) -> Result<()> {
    let (bx, by) = area.get_base_pixel();
    let local = |p: (f64, f64)| {
        let (px, py) = chart.backend_coord(&p);
        (px - bx, py - by)
    };
    let (xr, yr) = (chart.x_range(), chart.y_range());
    let (left, top) = local((xr.start, yr.end));
    let (right, bottom) = local((xr.end, yr.start));
    let faint = BLACK.mix(0.1);
    let tick = TextStyle::new(TICK_SIZE);
    for (v, label) in &x.ticks {
        let (px, _) = local((*v, yr.start));
        if grid {
            area.draw(&PathElement::new(vec![(px, top), (px, bottom)], faint))
                .map_err(drawing)?;
        }
        area.draw(&PathElement::new(
            vec![(px, bottom), (px, bottom + 5)],
            BLACK,
        ))
        .map_err(drawing)?;
        draw_text(
            area,
            label,
            (px, bottom + 8),
            tick.anchor(Align::Middle, Align::Start),
        )?;
    }
    let mut widest = 0.0f32;
    for (v, label) in &y.ticks {
        let (_, py) = local((xr.start, *v));
        if grid {
            area.draw(&PathElement::new(vec![(left, py), (right, py)], faint))
                .map_err(drawing)?;
        }
        area.draw(&PathElement::new(vec![(left - 5, py), (left, py)], BLACK))
            .map_err(drawing)?;
        draw_text(
            area,
            label,
            (left - 8, py),
            tick.anchor(Align::End, Align::Middle),
        )?;
        widest = widest.max(text_width(label, TICK_SIZE));
    }
    area.draw(&Rectangle::new(
        [(left, top), (right, bottom)],
        BLACK.stroke_width(1),
    ))
    .map_err(drawing)?;
    let name = TextStyle::new(LABEL_SIZE);
    draw_text(
        area,
        &x.name,
        ((left + right) / 2, bottom + 10 + TICK_SIZE as i32 + 6),
        name.anchor(Align::Middle, Align::Start),
    )?;
    let name_x = (left - 14 - widest.ceil() as i32).max(LABEL_SIZE as i32);
    draw_text(
        area,
        &y.name,
        (name_x, (top + bottom) / 2),
        name.anchor(Align::Middle, Align::End).vertical(),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_font_parses_and_covers_the_figures_characters() {
        let font = font();
        // Every character the figures' fixed strings use, and digits for numbers.
        for c in "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 .,:;()[]=+-/%·–—×≤≥≈−πσ₂₀_'→∝…"
            .chars()
        {
            assert_ne!(font.glyph_id(c).0, 0, "the figures' font has no glyph for {c:?}");
        }
        // A character outside the subset maps to the missing glyph.
        assert_eq!(font.glyph_id('漢').0, 0);
    }

    #[test]
    fn equal_ranges_keep_one_scale_on_both_axes() {
        // A wide cloud in a tall area: y widens to the area's aspect, x keeps the data.
        let pts = [(0.0, 0.0), (10.0, 1.0)];
        let ((x0, x1), (y0, y1)) = equal_ranges(pts, (300, 600), 0.5);
        assert!((x0 - -0.4).abs() < 1e-9 && (x1 - 10.4).abs() < 1e-9);
        let scale_x = (x1 - x0) / 300.0;
        let scale_y = (y1 - y0) / 600.0;
        assert!((scale_x - scale_y).abs() < 1e-12);
        assert!(
            (y0 + y1).abs() / 2.0 - 0.5 < 1e-9,
            "y stays centred on the data"
        );
        // One point: the minimum half-width, still square.
        let ((x0, x1), (y0, y1)) = equal_ranges([(2.0, 3.0)], (100, 100), 0.5);
        assert_eq!((x0, x1, y0, y1), (1.5, 2.5, 2.5, 3.5));
        // No finite point: a unit box at the origin rather than infinities.
        let ((x0, x1), _) = equal_ranges([(f64::NAN, 0.0)], (100, 100), 0.5);
        assert_eq!((x0, x1), (-0.5, 0.5));
    }

    /// Renders into an RGB buffer of 400 × 300 (white first).
    fn render(draw: impl Fn(&Area<'_>)) -> Vec<u8> {
        let mut buf = vec![255u8; 400 * 300 * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (400, 300)).into_drawing_area();
            draw(&root);
            root.present().unwrap();
        }
        buf
    }

    #[test]
    fn titles_draw_text() {
        let blank = render(|_| {});
        let titled = render(|root| {
            title(root, &["Window 12".into()]).unwrap();
        });
        let inked = titled.chunks(3).filter(|p| p[0] < 128).count();
        assert!(inked > 100, "the title inked only {inked} pixels");
        assert!(blank.iter().all(|&b| b == 255));
    }

    #[test]
    fn a_map_with_title_caption_and_legend_renders() {
        let drawn = render(|root| {
            let below = title(root, &["A title".into(), "a subtitle".into()]).unwrap();
            let (left, right) = with_legend_column(&below);
            let panel = caption(&left, "panel").unwrap();
            let chart = map_chart(&panel, [(0.0, 0.0), (1.0, 1.0)], "m", 0.5).unwrap();
            // The plotting area is square in pixels and so are the ranges: equal scale.
            let (w, h) = chart.plotting_area().dim_in_pixel();
            let (xr, yr) = (chart.x_range(), chart.y_range());
            let (sx, sy) = (
                (xr.end - xr.start) / w as f64,
                (yr.end - yr.start) / h as f64,
            );
            assert!(
                (sx / sy - 1.0).abs() < 0.005,
                "x {sx} vs y {sy} units per pixel"
            );
            let keys = [
                Key::Line(RED.to_rgba(), 2),
                Key::DottedLine(BLUE.to_rgba(), 3),
                Key::Dot(BLACK.to_rgba(), 5),
                Key::Square(BLACK.to_rgba()),
                Key::Cross(BLACK.to_rgba()),
                Key::Swatches(vec![RED.to_rgba(), GREEN.to_rgba()]),
                Key::Opacities(RED.to_rgba()),
                Key::Ramp(RGBColor(20, 50, 140)),
                Key::None,
            ];
            let entries: Vec<Entry> = keys.into_iter().map(|k| Entry::new(k, "key")).collect();
            legend(&right, &entries).unwrap();
        });
        let inked = drawn.chunks(3).filter(|p| p != &[255, 255, 255]).count();
        assert!(inked > 2000, "only {inked} pixels drawn");
    }

    #[test]
    fn text_is_laid_out_with_bearings_and_kerning() {
        // Each glyph's ink starts at its pen position plus its left side bearing (plotters'
        // own ab_glyph path drops the bearing): "l" at 20 px has a bearing of about 2 px.
        let ink_columns = |s: &str| -> Vec<usize> {
            let buf = render(|root| {
                draw_text(root, s, (10, 10), TextStyle::new(20)).unwrap();
            });
            (0..400)
                .filter(|&x| (0..300).any(|y| buf[(y * 400 + x) * 3] < 200))
                .collect()
        };
        let scaled = font().as_scaled(PxScale::from(20.0));
        let lsb = scaled.h_side_bearing(scaled.glyph_id('l'));
        assert!(lsb > 1.5, "the test needs a visible bearing, not {lsb}");
        let first = ink_columns("l")[0] as f32;
        assert!(
            (first - (10.0 + lsb)).abs() <= 1.0,
            "ink from {first}, bearing {lsb}"
        );
        // The second glyph of "ml" sits at the first's advance (plus kerning) plus its bearing.
        let m = ink_columns("m");
        let ml = ink_columns("ml");
        let l_start = *ml.iter().find(|c| !m.contains(c)).unwrap() as f32;
        let pen = 10.0 + scaled.h_advance(scaled.glyph_id('m'));
        let kern = scaled.kern(scaled.glyph_id('m'), scaled.glyph_id('l'));
        assert!(
            (l_start - (pen + kern + lsb)).abs() <= 1.5,
            "l from {l_start}, pen {pen}"
        );
        // A word spans its advances.
        let metres = ink_columns("metres");
        let span = (metres.last().unwrap() - metres.first().unwrap()) as f32;
        let width = text_width("metres", 20);
        assert!(
            (span - width).abs() < 3.0,
            "ink spans {span} px, advances {width}"
        );
        // Anchors: right-aligned text ends at its anchor.
        let buf = render(|root| {
            let style = TextStyle::new(20).anchor(Align::End, Align::Start);
            draw_text(root, "metres", (200, 10), style).unwrap();
        });
        let last = (0..400)
            .rev()
            .find(|&x| (0..300).any(|y| buf[(y * 400 + x) * 3] < 200))
            .unwrap();
        assert!((197..=201).contains(&last), "ends at {last}");
        // Vertical text is tall, not wide.
        let buf = render(|root| {
            draw_text(root, "metres", (100, 200), TextStyle::new(20).vertical()).unwrap();
        });
        let inked: Vec<(usize, usize)> = (0..400 * 300)
            .filter(|i| buf[i * 3] < 200)
            .map(|i| (i % 400, i / 400))
            .collect();
        let w = inked.iter().map(|p| p.0).max().unwrap() - inked.iter().map(|p| p.0).min().unwrap();
        let h = inked.iter().map(|p| p.1).max().unwrap() - inked.iter().map(|p| p.1).min().unwrap();
        assert!(h > 3 * w, "{w} × {h}");
    }

    #[test]
    fn nice_ticks() {
        assert_eq!(nice_step(10.0, 5), 2.0);
        assert_eq!(nice_step(14.5, 7), 2.0);
        assert_eq!(nice_step(7.0, 5), 2.0);
        assert_eq!(nice_step(0.9, 4), 0.2);
        assert_eq!(nice_step(300.0, 6), 50.0);
        assert_eq!(ticks((-1.1, 3.9), 1.0), vec![-1.0, 0.0, 1.0, 2.0, 3.0]);
        assert_eq!(ticks((0.0, 1.0), 0.5), vec![0.0, 0.5, 1.0]);
        let axis = Axis::numeric((-0.7, 0.7), 0.5, "x [m]".into());
        let labels: Vec<&str> = axis.ticks.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["−0.5", "0.0", "0.5"]);
        let axis = Axis::numeric((-1e-10, 20.0), 10.0, "x [px]".into());
        let labels: Vec<&str> = axis.ticks.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0", "10", "20"]);
    }

    #[test]
    fn shade_runs_from_white_to_the_colour() {
        let c = RGBColor(20, 50, 140);
        assert_eq!(shade(c, 0.0), WHITE);
        assert_eq!(shade(c, 1.0), c);
        assert_eq!(shade(c, 2.0), c);
    }
}
