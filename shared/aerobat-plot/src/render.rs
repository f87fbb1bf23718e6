//! Drawing: a [`Figure`] to SVG text or PNG bytes with `plotters`.
//!
//! Both formats are drawn by the same code. The PNG is drawn at twice its size and
//! averaged down 2x2 (plotters' bitmap lines are not anti-aliased; this smooths them), then
//! encoded by `png`. Text is laid out (both formats) and rasterised (PNG) with DejaVu Sans,
//! registered from the bytes of the `dejavu` crate through plotters' pure-Rust `ab_glyph`
//! path, so no system font, fontconfig or freetype is needed; an SVG viewer renders its
//! text in its own `sans-serif` font.
//!
//! Lines are thinned before drawing without changing what is seen: of consecutive points
//! that fall in the same pixel column only the first, lowest, highest and last are kept.

use crate::figures::{Figure, Panel, PathFigure, TimeFigure};
use crate::series::{range, LineKind, Series};
use crate::PlotError;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::sync::OnceLock;

const FAMILY: &str = "sans-serif";
/// Width of every figure, px.
pub const WIDTH: u32 = 1200;
/// Supersampling factor of the PNG.
const SUPERSAMPLE: u32 = 2;

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        PlotError::Draw(e.to_string())
    }
}

/// Registers DejaVu Sans (regular and bold) as plotters' `sans-serif` family, once. Every
/// drawing calls it first; the error says which face could not be read.
pub fn ensure_font() -> Result<(), PlotError> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| "the embedded DejaVu Sans (regular) font could not be read".to_string())?;
        plotters::style::register_font(FAMILY, FontStyle::Bold, dejavu::sans::bold())
            .map_err(|_| "the embedded DejaVu Sans Bold font could not be read".to_string())?;
        Ok(())
    })
    .clone()
    .map_err(PlotError::Font)
}

/// Size of a figure, px (SVG user units; the PNG has the same pixel size).
pub fn size(fig: &Figure) -> (u32, u32) {
    match fig {
        Figure::Time(t) => {
            let per = match t.panels.len() {
                0..=2 => 320,
                3 => 290,
                _ => 250,
            };
            (WIDTH, 100 + per * t.panels.len().max(1) as u32)
        }
        Figure::Path(p) => {
            let (xr, zr) = path_extent(p);
            let aspect = (zr.1 - zr.0) / (xr.1 - xr.0);
            let plot_w = (WIDTH - 150) as f64;
            let h = (plot_w * aspect + 170.0).clamp(520.0, 1000.0);
            (WIDTH, h.round() as u32)
        }
    }
}

/// The figure as SVG text.
pub fn svg(fig: &Figure) -> Result<String, PlotError> {
    ensure_font()?;
    let (w, h) = size(fig);
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (w, h)).into_drawing_area();
        draw(
            &root,
            fig,
            &Sty {
                k: 1.0,
                segmented: false,
            },
        )?;
        root.present()?;
    }
    Ok(out)
}

/// The figure as PNG bytes (RGB, 8 bit).
pub fn png(fig: &Figure) -> Result<Vec<u8>, PlotError> {
    ensure_font()?;
    let (w, h) = size(fig);
    let (bw, bh) = (w * SUPERSAMPLE, h * SUPERSAMPLE);
    let mut big = vec![255u8; (bw * bh * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut big, (bw, bh)).into_drawing_area();
        draw(
            &root,
            fig,
            &Sty {
                k: SUPERSAMPLE as f64,
                segmented: true,
            },
        )?;
        root.present()?;
    }
    let small = downsample(&big, bw as usize, bh as usize, SUPERSAMPLE as usize);
    let mut bytes = Vec::new();
    {
        let mut enc = ::png::Encoder::new(&mut bytes, w, h);
        enc.set_color(::png::ColorType::Rgb);
        enc.set_depth(::png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| PlotError::Encode(e.to_string()))?;
        wr.write_image_data(&small)
            .map_err(|e| PlotError::Encode(e.to_string()))?;
        wr.finish().map_err(|e| PlotError::Encode(e.to_string()))?;
    }
    Ok(bytes)
}

/// Box filter: each `f x f` block of an RGB image becomes one pixel.
fn downsample(rgb: &[u8], w: usize, h: usize, f: usize) -> Vec<u8> {
    let (ow, oh) = (w / f, h / f);
    let mut out = vec![0u8; ow * oh * 3];
    for y in 0..oh {
        for x in 0..ow {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..f {
                    for dx in 0..f {
                        sum += rgb[((y * f + dy) * w + x * f + dx) * 3 + c] as u32;
                    }
                }
                out[(y * ow + x) * 3 + c] = ((sum + (f * f / 2) as u32) / (f * f) as u32) as u8;
            }
        }
    }
    out
}

/// Sizes at the drawing's scale (1 for SVG, the supersampling factor for PNG).
struct Sty {
    k: f64,
    /// Draw wide polylines segment by segment: plotters' bitmap backend joins wide
    /// polyline segments with unlimited mitres, which spike at the sharp turns of a noisy
    /// signal; separate segments have no joins.
    segmented: bool,
}

impl Sty {
    fn px(&self, v: f64) -> i32 {
        (v * self.k).round() as i32
    }
    fn w(&self, v: f64) -> u32 {
        ((v * self.k).round() as u32).max(1)
    }
    fn font(&self, size: f64) -> TextStyle<'static> {
        TextStyle::from((FAMILY, size * self.k).into_font()).color(&BLACK)
    }
    fn bold(&self, size: f64) -> TextStyle<'static> {
        TextStyle::from((FAMILY, size * self.k).into_font().style(FontStyle::Bold)).color(&BLACK)
    }
}

const BLUE_: RGBColor = RGBColor(31, 119, 180);
const ORANGE_: RGBColor = RGBColor(255, 127, 14);
const RED_: RGBColor = RGBColor(214, 39, 40);
const GREEN_: RGBColor = RGBColor(44, 160, 44);
const GREY_: RGBColor = RGBColor(110, 110, 110);
const ARM_: RGBColor = RGBColor(25, 25, 25);

/// Colour, width (px at scale 1) and dash `(on, off)` of a line kind.
fn look(kind: LineKind) -> (RGBAColor, f64, Option<(f64, f64)>) {
    match kind {
        LineKind::Reference | LineKind::Nominal => (BLACK.mix(1.0), 1.8, Some((9.0, 5.0))),
        LineKind::Truth => (BLUE_.mix(1.0), 1.8, None),
        LineKind::Estimate => (ORANGE_.mix(0.9), 1.2, None),
        LineKind::Command => (RED_.mix(0.9), 1.5, None),
        LineKind::RawCommand => (RED_.mix(0.32), 1.0, None),
        LineKind::Axis(0) => (RED_.mix(0.9), 1.2, None),
        LineKind::Axis(1) => (GREEN_.mix(0.9), 1.2, None),
        LineKind::Axis(_) => (BLUE_.mix(0.9), 1.2, None),
    }
}

/// Tick label: at most 3 decimals, trailing zeros dropped (`1`, `0.25`, `-1200`).
fn tick(v: &f64) -> String {
    if v.abs() < 1e-9 {
        return "0".into();
    }
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// Draws the title in a band on top; returns the area below it.
fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    st: &Sty,
) -> Result<DrawingArea<DB, Shift>, PlotError> {
    let (band, body) = root.split_vertically(st.px(42.0));
    let (w, h) = band.dim_in_pixel();
    band.draw(&Text::new(
        title.to_string(),
        (w as i32 / 2, h as i32 / 2 + st.px(3.0)),
        st.bold(19.0).pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;
    Ok(body)
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, fig: &Figure, st: &Sty) -> Result<(), PlotError> {
    root.fill(&WHITE)?;
    match fig {
        Figure::Time(t) => draw_time(root, t, st),
        Figure::Path(p) => draw_path(root, p, st),
    }
}

/// Keeps, of each run of consecutive points in the same pixel column, the first, lowest,
/// highest and last.
fn thin(points: &[(f64, f64)], col: impl Fn(f64) -> i64) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(points.len().min(8192));
    let mut i = 0;
    while i < points.len() {
        let c = col(points[i].0);
        let mut j = i;
        let (mut lo, mut hi) = (i, i);
        while j + 1 < points.len() && col(points[j + 1].0) == c {
            j += 1;
            if points[j].1 < points[lo].1 {
                lo = j;
            }
            if points[j].1 > points[hi].1 {
                hi = j;
            }
        }
        let mut keep = [i, lo, hi, j];
        keep.sort_unstable();
        let mut last = usize::MAX;
        for k in keep {
            if k != last {
                out.push(points[k]);
                last = k;
            }
        }
        i = j + 1;
    }
    out
}

fn draw_line<DB: DrawingBackend>(chart: &mut Chart<'_, DB>, s: &Series, st: &Sty) -> Result<(), PlotError> {
    let (color, width, dash) = look(s.kind);
    let style = color.stroke_width(st.w(width));
    for seg in &s.segments {
        let pts = thin(seg, |x| chart.backend_coord(&(x, 0.0)).0 as i64);
        if pts.len() == 1 {
            chart.draw_series(std::iter::once(Circle::new(pts[0], st.w(width), style.filled())))?;
            continue;
        }
        match dash {
            Some((on, off)) => {
                chart.draw_series(DashedLineSeries::new(pts, st.px(on), st.px(off), style))?;
            }
            None if st.segmented && style.stroke_width > 1 => {
                chart.draw_series(pts.windows(2).map(|w| PathElement::new(vec![w[0], w[1]], style)))?;
            }
            None => {
                chart.draw_series(LineSeries::new(pts, style))?;
            }
        }
    }
    Ok(())
}

/// One legend row: text and how its sample is drawn.
#[derive(Clone, PartialEq)]
enum Sample {
    Line(LineKind),
    Limit,
    Pose(RGBColor, f64),
}

fn draw_sample<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &Sample,
    (x, y): (i32, i32),
    len: i32,
    st: &Sty,
) -> Result<(), PlotError> {
    match s {
        Sample::Line(kind) => {
            let (color, width, dash) = look(*kind);
            let style = color.stroke_width(st.w(width + 0.4));
            match dash {
                Some((on, off)) => area.draw(&DashedPathElement::new(
                    vec![(x, y), (x + len, y)],
                    st.px(on),
                    st.px(off),
                    style,
                ))?,
                None => area.draw(&PathElement::new(vec![(x, y), (x + len, y)], style))?,
            }
        }
        Sample::Limit => area.draw(&DashedPathElement::new(
            vec![(x, y), (x + len, y)],
            st.px(4.0),
            st.px(4.0),
            GREY_.stroke_width(st.w(1.4)),
        ))?,
        Sample::Pose(color, width) => area.draw(&PathElement::new(
            vec![(x, y), (x + len, y)],
            color.stroke_width(st.w(*width)),
        ))?,
    }
    Ok(())
}

/// Draws a legend box in the corner of the plotting area that covers the fewest data
/// points (pixel positions `occupied`, relative to the plotting area).
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    rows: &[(String, Sample)],
    occupied: &[(i32, i32)],
    st: &Sty,
) -> Result<(), PlotError> {
    if rows.is_empty() {
        return Ok(());
    }
    let font = st.font(14.0);
    let (w, h) = area.dim_in_pixel();
    let (w, h) = (w as i32, h as i32);
    let pad = st.px(8.0);
    let sample = st.px(34.0);
    let row_h = st.px(20.0);
    let mut text_w = 0;
    for (label, _) in rows {
        let (tw, _) = area.estimate_text_size(label, &font)?;
        text_w = text_w.max(tw as i32);
    }
    let bw = pad * 3 + sample + text_w;
    let bh = pad * 2 + row_h * rows.len() as i32 - st.px(4.0);
    let m = st.px(8.0);
    let corners = [(w - bw - m, m), (m, m), (w - bw - m, h - bh - m), (m, h - bh - m)];
    let count = |(x0, y0): (i32, i32)| {
        occupied
            .iter()
            .filter(|(x, y)| *x >= x0 - m && *x <= x0 + bw + m && *y >= y0 - m && *y <= y0 + bh + m)
            .count()
    };
    let (x0, y0) = corners
        .iter()
        .copied()
        .enumerate()
        .min_by_key(|(i, c)| (count(*c), *i))
        .map(|(_, c)| c)
        .unwrap_or(corners[0]);
    area.draw(&Rectangle::new(
        [(x0, y0), (x0 + bw, y0 + bh)],
        WHITE.mix(0.88).filled(),
    ))?;
    area.draw(&Rectangle::new(
        [(x0, y0), (x0 + bw, y0 + bh)],
        RGBColor(150, 150, 150).stroke_width(st.w(1.0)),
    ))?;
    for (i, (label, s)) in rows.iter().enumerate() {
        let yc = y0 + pad + row_h * i as i32 + st.px(8.0);
        draw_sample(area, s, (x0 + pad, yc), sample, st)?;
        area.draw(&Text::new(
            label.clone(),
            (x0 + pad * 2 + sample, yc),
            font.pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    Ok(())
}

fn padded((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let span = hi - lo;
    if !(span.is_finite()) || span <= 1e-12 {
        let c = if lo.is_finite() { lo } else { 0.0 };
        let d = (c.abs() * 0.1).max(0.5);
        return (c - d, c + d);
    }
    (lo - frac * span, hi + frac * span)
}

fn union(a: Option<(f64, f64)>, b: Option<(f64, f64)>) -> Option<(f64, f64)> {
    match (a, b) {
        (Some(a), Some(b)) => Some((a.0.min(b.0), a.1.max(b.1))),
        (a, None) => a,
        (None, b) => b,
    }
}

fn occupied_pixels<DB: DrawingBackend>(chart: &Chart<'_, DB>, series: &[&Series]) -> Vec<(i32, i32)> {
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    let mut out = Vec::new();
    for s in series {
        for seg in &s.segments {
            // sub-sample: enough to see where the lines are
            let step = (seg.len() / 2000).max(1);
            for p in seg.iter().step_by(step) {
                let (x, y) = chart.backend_coord(p);
                out.push((x - xr.start, y - yr.start));
            }
        }
    }
    out
}

/// Height of the legend band under the title of a figure whose panels share one
/// legend, px.
const LEGEND_BAND: f64 = 30.0;

/// One legend for every panel: the rows side by side, centred in `band`.
fn draw_legend_band<DB: DrawingBackend>(
    band: &DrawingArea<DB, Shift>,
    rows: &[(String, Sample)],
    st: &Sty,
) -> Result<(), PlotError> {
    let font = st.font(14.0);
    let (w, h) = band.dim_in_pixel();
    let (sample, gap, inner) = (st.px(30.0), st.px(26.0), st.px(7.0));
    let mut widths = Vec::new();
    for (label, _) in rows {
        widths.push(sample + inner + band.estimate_text_size(label, &font)?.0 as i32);
    }
    let total: i32 = widths.iter().sum::<i32>() + gap * (rows.len() as i32 - 1).max(0);
    let mut x = ((w as i32 - total) / 2).max(st.px(4.0));
    let y = h as i32 / 2;
    for ((label, s), wd) in rows.iter().zip(widths) {
        draw_sample(band, s, (x, y), sample, st)?;
        band.draw(&Text::new(
            label.clone(),
            (x + sample + inner, y),
            font.pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
        x += wd + gap;
    }
    Ok(())
}

fn legend_rows(p: &Panel) -> Vec<(String, Sample)> {
    let mut rows: Vec<(String, Sample)> = Vec::new();
    for s in &p.series {
        if s.is_empty() {
            continue;
        }
        let row = (s.label.clone(), Sample::Line(s.kind));
        if !rows.contains(&row) {
            rows.push(row);
        }
    }
    if !p.limits.is_empty() {
        rows.push(("motor thrust limits".into(), Sample::Limit));
    }
    rows
}

fn draw_time<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &TimeFigure,
    st: &Sty,
) -> Result<(), PlotError> {
    let body = titled(root, &fig.title, st)?;
    let xr = fig
        .panels
        .iter()
        .flat_map(|p| p.series.iter())
        .fold(None, |acc, s| union(acc, s.x_range()))
        .unwrap_or((0.0, 1.0));
    let (x0, x1) = if xr.1 - xr.0 > 1e-9 { xr } else { padded(xr, 0.0) };
    let n = fig.panels.len().max(1);
    let all_rows: Vec<Vec<(String, Sample)>> = fig.panels.iter().map(legend_rows).collect();
    let shared = all_rows.len() > 1 && all_rows.windows(2).all(|w| w[0] == w[1]);
    let body = if shared {
        let (band, rest) = body.split_vertically(st.px(LEGEND_BAND));
        draw_legend_band(&band, &all_rows[0], st)?;
        rest
    } else {
        body
    };
    let areas = body.split_evenly((n, 1));
    let mut prev_rows: Option<Vec<(String, Sample)>> = if shared { all_rows.first().cloned() } else { None };
    for (i, (area, p)) in areas.iter().zip(&fig.panels).enumerate() {
        let last = i + 1 == n;
        let yr = p
            .series
            .iter()
            .fold(None, |acc, s| union(acc, s.y_range()))
            .map(|r| union(Some(r), range(p.limits.iter().map(|l| l.value))).unwrap_or(r))
            .unwrap_or((-1.0, 1.0));
        let (y0, y1) = padded(yr, 0.06);
        let mut chart = ChartBuilder::on(area)
            .margin_left(st.px(12.0))
            .margin_right(st.px(28.0))
            .margin_top(st.px(6.0))
            .margin_bottom(st.px(4.0))
            .x_label_area_size(st.px(if last { 58.0 } else { 30.0 }))
            .y_label_area_size(st.px(92.0))
            .build_cartesian_2d(x0..x1, y0..y1)?;
        {
            let mut mesh = chart.configure_mesh();
            mesh.bold_line_style(RGBColor(215, 215, 215).stroke_width(st.w(1.0)))
                .light_line_style(RGBColor(242, 242, 242).stroke_width(st.w(1.0)))
                .axis_style(RGBColor(60, 60, 60).stroke_width(st.w(1.0)))
                .label_style(st.font(14.0))
                .axis_desc_style(st.font(16.0))
                .x_labels(14)
                .y_labels(7)
                .max_light_lines(1)
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .y_desc(p.y_label.as_str());
            if last {
                mesh.x_desc("time (s)");
            }
            mesh.draw()?;
        }
        for l in &p.limits {
            chart.draw_series(DashedLineSeries::new(
                vec![(x0, l.value), (x1, l.value)],
                st.px(4.0),
                st.px(4.0),
                GREY_.stroke_width(st.w(1.4)),
            ))?;
        }
        for s in &p.series {
            draw_line(&mut chart, s, st)?;
        }
        let px_area = chart.plotting_area().strip_coord_spec();
        let (pxr, pyr) = chart.plotting_area().get_pixel_range();
        for l in &p.limits {
            // inside the band: below an upper limit, above a lower one
            let (_, y) = chart.backend_coord(&(x0, l.value));
            let upper = l.value >= 0.5 * (y0 + y1);
            let (dy, v) = if upper {
                (st.px(3.0), VPos::Top)
            } else {
                (-st.px(3.0), VPos::Bottom)
            };
            let font = st.font(13.0).color(&GREY_).pos(Pos::new(HPos::Right, v));
            let (tw, th) = px_area.estimate_text_size(&l.label, &font)?;
            let (tx, ty) = (pxr.end - pxr.start - st.px(6.0), y - pyr.start + dy);
            let (top, bottom) = if upper {
                (ty, ty + th as i32)
            } else {
                (ty - th as i32, ty)
            };
            px_area.draw(&Rectangle::new(
                [
                    (tx - tw as i32 - st.px(3.0), top - st.px(1.0)),
                    (tx + st.px(3.0), bottom + st.px(1.0)),
                ],
                WHITE.mix(0.85).filled(),
            ))?;
            px_area.draw(&Text::new(l.label.clone(), (tx, ty), font))?;
        }
        let rows = legend_rows(p);
        if prev_rows.as_ref() != Some(&rows) {
            let all: Vec<&Series> = p.series.iter().collect();
            let mut occ = occupied_pixels(&chart, &all);
            for l in &p.limits {
                let (_, y) = chart.backend_coord(&(x0, l.value));
                for x in (pxr.start..pxr.end).step_by(st.px(10.0).max(1) as usize) {
                    occ.push((x - pxr.start, y - pyr.start));
                }
            }
            draw_legend(&px_area, &rows, &occ, st)?;
        }
        prev_rows = Some(rows);
    }
    Ok(())
}

/// Range of x and z the path figure must show (lines and vehicle glyphs).
fn path_extent(p: &PathFigure) -> ((f64, f64), (f64, f64)) {
    let mut xr = p.flown.x_range();
    let mut zr = p.flown.y_range();
    if let Some(r) = &p.reference {
        xr = union(xr, r.x_range());
        zr = union(zr, r.y_range());
    }
    for q in &p.poses {
        let ex = q.arm.0.abs().max(q.thrust.0.abs());
        let ez = q.arm.1.abs().max(q.thrust.1.abs());
        xr = union(xr, Some((q.x - ex, q.x + ex)));
        zr = union(zr, Some((q.z - ez, q.z + ez)));
    }
    let xr = padded(xr.unwrap_or((0.0, 1.0)), 0.05);
    let zr = padded(zr.unwrap_or((0.0, 1.0)), 0.05);
    (xr, zr)
}

fn draw_path<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    p: &PathFigure,
    st: &Sty,
) -> Result<(), PlotError> {
    let body = titled(root, &p.title, st)?;
    let ((x0, x1), (z0, z1)) = path_extent(p);
    let builder = |xr: (f64, f64), zr: (f64, f64)| {
        ChartBuilder::on(&body)
            .margin_left(st.px(12.0))
            .margin_right(st.px(28.0))
            .margin_top(st.px(6.0))
            .margin_bottom(st.px(6.0))
            .x_label_area_size(st.px(58.0))
            .y_label_area_size(st.px(66.0))
            .build_cartesian_2d(xr.0..xr.1, zr.0..zr.1)
    };
    // equal scaling: the same metres per pixel on both axes, the data centred
    let (pw, ph) = builder((x0, x1), (z0, z1))?.plotting_area().dim_in_pixel();
    let m_per_px = ((x1 - x0) / pw.max(1) as f64).max((z1 - z0) / ph.max(1) as f64);
    let (cx, cz) = (0.5 * (x0 + x1), 0.5 * (z0 + z1));
    let (hx, hz) = (0.5 * m_per_px * pw as f64, 0.5 * m_per_px * ph as f64);
    let mut chart = builder((cx - hx, cx + hx), (cz - hz, cz + hz))?;
    chart
        .configure_mesh()
        .bold_line_style(RGBColor(215, 215, 215).stroke_width(st.w(1.0)))
        .light_line_style(RGBColor(242, 242, 242).stroke_width(st.w(1.0)))
        .axis_style(RGBColor(60, 60, 60).stroke_width(st.w(1.0)))
        .label_style(st.font(14.0))
        .axis_desc_style(st.font(16.0))
        .x_labels(12)
        .y_labels(10)
        .max_light_lines(1)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .x_desc("x (m)")
        .y_desc("z (m)")
        .draw()?;
    if cz - hz < 0.0 && cz + hz > 0.0 {
        // the ground
        chart.draw_series(std::iter::once(Rectangle::new(
            [(cx - hx, cz - hz), (cx + hx, 0.0)],
            RGBColor(236, 232, 222).filled(),
        )))?;
        chart.draw_series(LineSeries::new(
            vec![(cx - hx, 0.0), (cx + hx, 0.0)],
            RGBColor(150, 140, 120).stroke_width(st.w(1.0)),
        ))?;
    }
    if let Some(r) = &p.reference {
        draw_line(&mut chart, r, st)?;
    }
    draw_line(&mut chart, &p.flown, st)?;
    let arm_style = ARM_.mix(0.8).stroke_width(st.w(2.2));
    let tick_style = RED_.mix(0.9).stroke_width(st.w(2.0));
    for q in &p.poses {
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(q.x - q.arm.0, q.z - q.arm.1), (q.x + q.arm.0, q.z + q.arm.1)],
            arm_style,
        )))?;
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(q.x, q.z), (q.x + q.thrust.0, q.z + q.thrust.1)],
            tick_style,
        )))?;
        chart.draw_series(std::iter::once(Circle::new((q.x, q.z), st.w(2.6), ARM_.filled())))?;
    }
    let mut rows = Vec::new();
    if let Some(r) = &p.reference {
        rows.push((r.label.clone(), Sample::Line(r.kind)));
    }
    rows.push((p.flown.label.clone(), Sample::Line(p.flown.kind)));
    if !p.poses.is_empty() {
        let scale = if p.glyph_scale >= 0.995 {
            "to scale".to_string()
        } else {
            format!("{:.2}x scale", p.glyph_scale)
        };
        rows.push((
            format!("rotor arm ({scale}), every {} s while moving", p.pose_interval_s),
            Sample::Pose(ARM_, 2.2),
        ));
        rows.push(("body z (thrust) axis".into(), Sample::Pose(RED_, 2.0)));
    }
    let mut lines: Vec<&Series> = vec![&p.flown];
    if let Some(r) = &p.reference {
        lines.push(r);
    }
    let mut occ = occupied_pixels(&chart, &lines);
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    for q in &p.poses {
        for f in [-1.0, -0.5, 0.0, 0.5, 1.0] {
            let (x, y) = chart.backend_coord(&(q.x + f * q.arm.0, q.z + f * q.arm.1));
            occ.push((x - xr.start, y - yr.start));
        }
    }
    let px_area = chart.plotting_area().strip_coord_spec();
    draw_legend(&px_area, &rows, &occ, st)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_the_extremes_of_each_column() {
        // GIVEN 10 points per column over 3 columns, a spike in the middle one
        let pts: Vec<(f64, f64)> = (0..30)
            .map(|i| (i as f64 * 0.1, if i == 15 { 9.0 } else { (i % 10) as f64 * 0.1 }))
            .collect();
        // WHEN thinned by columns of width 1
        let t = thin(&pts, |x| (x + 1e-9).floor() as i64);
        // THEN the spike survives and at most 4 points per column are kept
        assert!(t.contains(&(1.5, 9.0)), "{t:?}");
        assert!(t.len() <= 12 && t.len() >= 6, "{}", t.len());
        assert_eq!(t.first(), pts.first());
        assert_eq!(t.last(), pts.last());
    }

    #[test]
    fn downsampling_averages_blocks() {
        // GIVEN a 2x2 RGB image, one black pixel WHEN averaged down 2x THEN grey-ish
        let img = [0u8, 0, 0, 255, 255, 255, 255, 255, 255, 255, 255, 255];
        assert_eq!(downsample(&img, 2, 2, 2), vec![191, 191, 191]);
    }
}
