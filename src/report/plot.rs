//! The figures of the report, drawn with plotters into PNG files with the font shipped in
//! `assets/DejaVuSans.ttf`.

use super::data::{ChargeMap, Particle, min_max};
use anyhow::{Context, Result, bail};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;
use std::sync::OnceLock;

/// Size of every figure [px].
const SIZE: (u32, u32) = (1000, 700);

const FONT: &str = "sans-serif";
const FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Margin and label-area sizes [px] of the x-y (mm) charts, used to keep their aspect ratio.
const MARGIN: u32 = 12;
const X_LABELS: u32 = 45;
const Y_LABELS: u32 = 70;
/// Height [px] reserved for the caption above an x-y chart.
const CAPTION: u32 = 30;

/// Width [px] of a colour bar with its labels.
const BAR_W: u32 = 120;

/// Line colours of the runs (one per run, cycling).
pub(super) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Dash patterns (dash, gap) [px] of the runs (one per run, cycling); `None` is solid.
const DASHES: [Option<(i32, i32)>; 4] = [None, Some((12, 6)), Some((3, 4)), Some((20, 5))];

/// Sequential colour maps, zero at white.
const REDS: [RGBColor; 4] = [
    RGBColor(255, 255, 255),
    RGBColor(252, 146, 114),
    RGBColor(203, 24, 29),
    RGBColor(103, 0, 13),
];
const BLUES: [RGBColor; 4] = [
    RGBColor(255, 255, 255),
    RGBColor(107, 174, 214),
    RGBColor(33, 113, 181),
    RGBColor(8, 48, 107),
];
/// Diverging colour map, negative blue, zero white, positive red.
const RED_BLUE: [RGBColor; 5] = [
    RGBColor(33, 102, 172),
    RGBColor(103, 169, 207),
    RGBColor(247, 247, 247),
    RGBColor(239, 138, 98),
    RGBColor(178, 24, 43),
];
/// Particle colours by charge: negative blue, zero grey, positive red.
const PARTICLE: [RGBColor; 5] = [
    RGBColor(10, 40, 200),
    RGBColor(120, 140, 210),
    RGBColor(190, 190, 190),
    RGBColor(220, 120, 120),
    RGBColor(210, 10, 10),
];
const NEUTRAL: RGBColor = RGBColor(150, 150, 150);

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// A line of a time-series figure.
pub(super) struct Curve {
    pub label: String,
    /// (time \[s\], value) pairs.
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    /// Index of the run, selecting its dash pattern.
    pub run: usize,
}

/// Width [px] of the legend right of a time-series plot at least (the figure is [`SIZE`] then),
/// and the legend's space for the line sample before a label.
const LEGEND_W: u32 = 240;
const LEGEND_SAMPLE: u32 = 40;
/// Font size of the legend's labels.
const LEGEND_FONT: f64 = 15.0;

/// Draws `curves` against time (x axis "time \[s\]", y axis `y_desc`) into `path`, with a
/// legend right of the plot naming each curve. The figure is [`SIZE`], widened by what the
/// longest label needs beyond [`LEGEND_W`], so that no label is cut.
pub(super) fn time_series(path: &Path, title: &str, y_desc: &str, curves: &[Curve]) -> Result<()> {
    register_font()?;
    let label_font = (FONT, LEGEND_FONT).into_font();
    let mut legend_w = LEGEND_W;
    for curve in curves {
        let (w, _) = label_font.box_size(&curve.label)?;
        legend_w = legend_w.max(LEGEND_SAMPLE + w + 10);
    }
    let size = (SIZE.0 + legend_w - LEGEND_W, SIZE.1);
    render(path, size, |root| {
        let points = || curves.iter().flat_map(|c| c.points.iter());
        let (t0, t1) = padded(min_max(&points().map(|p| p.0).collect::<Vec<_>>()), 0.0);
        let (y0, y1) = padded(min_max(&points().map(|p| p.1).collect::<Vec<_>>()), 0.05);
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 26))
            .margin(15)
            .margin_right(legend_w + 30)
            .x_label_area_size(50)
            .y_label_area_size(100)
            .build_cartesian_2d(t0..t1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc("time [s]")
            .y_desc(y_desc)
            .x_label_formatter(&|v| tick(*v, t1 - t0))
            .y_label_formatter(&|v| tick(*v, y1 - y0))
            .label_style((FONT, 16))
            .axis_desc_style((FONT, 18))
            .draw()?;
        for curve in curves {
            let style = curve.color.stroke_width(2);
            let points = curve.points.iter().copied();
            match DASHES[curve.run % DASHES.len()] {
                None => chart.draw_series(LineSeries::new(points, style))?,
                Some((dash, gap)) => {
                    chart.draw_series(DashedLineSeries::new(points, dash, gap, style))?
                }
            };
        }
        let (x, y) = chart.plotting_area().get_pixel_range();
        let legend = root
            .clone()
            .shrink((x.end + 20, y.start), (legend_w, y.end - y.start));
        for (i, curve) in curves.iter().enumerate() {
            let style = curve.color.stroke_width(2);
            let y = 10 + 22 * i as i32;
            let line = [(0, y), (30, y)];
            match DASHES[curve.run % DASHES.len()] {
                None => legend.draw(&PathElement::new(line, style))?,
                Some((dash, gap)) => {
                    legend.draw(&DashedPathElement::new(line, dash, gap, style))?
                }
            }
            legend.draw(&Text::new(
                curve.label.as_str(),
                (LEGEND_SAMPLE as i32, y - 8),
                (FONT, LEGEND_FONT),
            ))?;
        }
        Ok(())
    })
}

/// Draws the surface charge density of `map` [C/m^2] into `path`: three heat maps side by
/// side, or stacked if that draws them larger (positive charge only, negative only, net),
/// axes in mm, each with its colour bar;
/// sequential colour maps for positive and negative, a diverging one centred at 0 for net.
pub(super) fn charge_density(path: &Path, title: &str, map: &ChargeMap) -> Result<()> {
    render(path, SIZE, |root| {
        let body = root.titled(title, (FONT, 24))?;
        let (w, h) = body.dim_in_pixel();
        let ((x0, x1), (y0, y1)) = map_bounds(map);
        let size = (x1 - x0, y1 - y0);
        let side_by_side = fit_scale((w / 3, h), size) >= fit_scale((w, h / 3), size);
        let panels = body.split_evenly(if side_by_side { (1, 3) } else { (3, 1) });
        let (range, colour) = sequential(&map.positive, &REDS);
        heat_map(&panels[0], "positive", map, &map.positive, range, &colour)?;
        let (range, colour) = sequential(&map.negative, &BLUES);
        heat_map(&panels[1], "negative", map, &map.negative, range, &colour)?;
        let (lo, hi) = min_max(&map.net);
        let m = nonzero(lo.abs().max(hi.abs()));
        let colour = |v: f64| ramp(&RED_BLUE, (v / m + 1.0) / 2.0);
        heat_map(&panels[2], "net", map, &map.net, (-m, m), &colour)
    })
}

/// The colour-bar range and colour function of a sequential map for `values` of one sign:
/// white at 0, darkest at the value of largest magnitude.
fn sequential<'a>(
    values: &[f64],
    stops: &'a [RGBColor],
) -> ((f64, f64), impl Fn(f64) -> RGBColor + 'a) {
    let (lo, hi) = min_max(values);
    let extreme = nonzero(if lo.abs() > hi.abs() { lo } else { hi });
    ((extreme.min(0.0), extreme.max(0.0)), move |v: f64| {
        ramp(stops, v / extreme)
    })
}

/// One heat-map panel: the cells of `map` coloured by `values` [C/m^2] with `colour`, axes
/// in mm with the aspect ratio kept, and a colour bar over `range`.
fn heat_map(
    area: &Area,
    name: &str,
    map: &ChargeMap,
    values: &[f64],
    range: (f64, f64),
    colour: &dyn Fn(f64) -> RGBColor,
) -> Result<()> {
    let (dx, dy) = (map.cell.0 * 1e3, map.cell.1 * 1e3);
    let ((x0, x1), (y0, y1)) = map_bounds(map);
    let (mut chart, bar) = mm_chart(area, name, (x0, x1), (y0, y1))?;
    chart.draw_series((0..values.len()).map(|i| {
        let (x, y) = (map.x[i] * 1e3, map.y[i] * 1e3);
        Rectangle::new(
            [(x - dx / 2.0, y - dy / 2.0), (x + dx / 2.0, y + dy / 2.0)],
            colour(values[i]).filled(),
        )
    }))?;
    chart.draw_series([Rectangle::new([(x0, y0), (x1, y1)], BLACK)])?;
    colour_bar(&bar, range, "charge density [C/m²]", colour)
}

/// Draws the particles of a snapshot into `path` as filled discs at their true size in the
/// x-y plane, over `domain` ((x0, x1), (y0, y1)) \[m\], axes in mm with the aspect ratio kept.
/// Coloured by charge on a diverging map centred on zero (see [`bed_panel`]).
pub(super) fn bed(
    path: &Path,
    title: &str,
    particles: &[Particle],
    domain: ((f64, f64), (f64, f64)),
) -> Result<()> {
    render(path, SIZE, |root| {
        bed_panel(root, title, particles, domain, largest_charge(particles))
    })
}

/// The largest |q| \[C\] of `particles` (0 for a neutral bed).
pub(super) fn largest_charge(particles: &[Particle]) -> f64 {
    particles.iter().map(|p| p.charge.abs()).fold(0.0, f64::max)
}

/// Draws `particles` into `area` as filled discs at their true size over `domain` \[m\], axes
/// in mm with the aspect ratio kept, `caption` above. Coloured by charge: positive red,
/// negative blue, grey at zero, the intensity by q / `q_max` (a diverging map centred on
/// zero), with a colour bar in C; all grey with a "neutral" key if `q_max` is 0.
fn bed_panel(
    area: &Area,
    caption: &str,
    particles: &[Particle],
    domain: ((f64, f64), (f64, f64)),
    q_max: f64,
) -> Result<()> {
    let (x0, x1) = (domain.0.0 * 1e3, domain.0.1 * 1e3);
    let (y0, y1) = (domain.1.0 * 1e3, domain.1.1 * 1e3);
    let (mut chart, bar) = mm_chart(area, caption, (x0, x1), (y0, y1))?;
    let px_per_mm = chart.plotting_area().dim_in_pixel().0 as f64 / (x1 - x0);
    let colour = |q: f64| {
        if q_max > 0.0 {
            ramp(&PARTICLE, (q / q_max + 1.0) / 2.0)
        } else {
            NEUTRAL
        }
    };
    // Seen from the front (the Front wall, z = 0): drawn from the back (largest z) forward, so
    // that in 3D a particle hides those behind it (a quasi-2D bed keeps its order).
    let mut in_view: Vec<&Particle> = particles.iter().collect();
    in_view.sort_by(|a, b| b.z.total_cmp(&a.z));
    chart.draw_series(in_view.into_iter().map(|p| {
        let radius = (p.radius * 1e3 * px_per_mm).round().max(1.0) as i32;
        Circle::new((p.x * 1e3, p.y * 1e3), radius, colour(p.charge).filled())
    }))?;
    chart.draw_series([Rectangle::new([(x0, y0), (x1, y1)], BLACK)])?;
    if q_max > 0.0 {
        colour_bar(&bar, (-q_max, q_max), "particle charge [C]", &colour)
    } else {
        bar.draw(&Circle::new((10, 10), 8, NEUTRAL.filled()))?;
        bar.draw(&Text::new("neutral", (24, 0), (FONT, 16)))?;
        bar.draw(&Text::new("(q = 0)", (24, 20), (FONT, 16)))?;
        Ok(())
    }
}

/// One bed picture of a [`bed_grid`]: its caption and particles.
pub(super) struct Panel {
    pub caption: String,
    pub particles: Vec<Particle>,
}

/// Draws rows of bed pictures into `path` (one row per run, one panel per instant), all over
/// the same `domain` \[m\] and the same charge scale (the largest |q| of all panels), so that
/// the runs can be compared at a glance; `title` above.
pub(super) fn bed_grid(
    path: &Path,
    title: &str,
    rows: &[Vec<Panel>],
    domain: ((f64, f64), (f64, f64)),
) -> Result<()> {
    let columns = rows.iter().map(Vec::len).max().unwrap_or(0).max(1);
    let (w, h) = (domain.0.1 - domain.0.0, domain.1.1 - domain.1.0);
    // Panels about 380 px wide, as tall as the bed's aspect ratio asks (at most 1100 px).
    let panel_w = 380u32;
    let free = free_size((panel_w, 10_000)).0;
    let panel_h = ((free * h / w) as u32 + X_LABELS + 2 * MARGIN + CAPTION).clamp(300, 1100);
    let size = (
        panel_w * columns as u32,
        panel_h * rows.len().max(1) as u32 + 40,
    );
    let q_max = rows
        .iter()
        .flatten()
        .map(|p| largest_charge(&p.particles))
        .fold(0.0, f64::max);
    render(path, size, |root| {
        let body = root.titled(title, (FONT, 26))?;
        let areas = body.split_evenly((rows.len().max(1), columns));
        for (r, row) in rows.iter().enumerate() {
            for (c, panel) in row.iter().enumerate() {
                bed_panel(
                    &areas[r * columns + c],
                    &panel.caption,
                    &panel.particles,
                    domain,
                    q_max,
                )?;
            }
        }
        Ok(())
    })
}

/// What the set-up sketch shows: the column, its walls, the gas grid and the bed.
pub(super) struct SetUp<'a> {
    /// Column width and height \[m\].
    pub column: (f64, f64),
    /// (side, grounded conductor) of every wall.
    pub walls: &'a [(String, bool)],
    /// Gas cells along x and y, if the run has a gas.
    pub gas_cells: Option<(usize, usize)>,
    /// Superficial inlet velocity \[m/s\], if the run has a gas.
    pub inlet_velocity: Option<f64>,
    /// The bed drawn inside (the initial particles).
    pub particles: &'a [Particle],
}

/// Draws the sketch of a set-up into `path`: the column to scale (mm), its walls (thick: a
/// grounded conductor, thin: an insulator; a side without a wall is open, dashed), the gas
/// cells as a light grid, the gas inlet (arrows into the bottom, with v_g) and the outlet at
/// the top, and the particles of the initial bed in grey; a key right of it.
pub(super) fn set_up(path: &Path, title: &str, s: &SetUp) -> Result<()> {
    let (w, h) = (s.column.0 * 1e3, s.column.1 * 1e3);
    let size = (900, 1400);
    render(path, size, |root| {
        let body = root.titled(title, (FONT, 24))?;
        let (mut chart, _) = mm_chart(&body, "", (-0.1 * w, 1.1 * w), (-0.06 * h, 1.06 * h))?;
        if let Some((nx, ny)) = s.gas_cells {
            let grid = RGBColor(200, 215, 235);
            chart.draw_series((0..=nx).map(|i| {
                let x = w * i as f64 / nx as f64;
                PathElement::new([(x, 0.0), (x, h)], grid.stroke_width(1))
            }))?;
            chart.draw_series((0..=ny).map(|j| {
                let y = h * j as f64 / ny as f64;
                PathElement::new([(0.0, y), (w, y)], grid.stroke_width(1))
            }))?;
        }
        let px_per_mm = chart.plotting_area().dim_in_pixel().0 as f64 / (1.2 * w);
        chart.draw_series(s.particles.iter().map(|p| {
            let radius = (p.radius * 1e3 * px_per_mm).round().max(1.0) as i32;
            Circle::new((p.x * 1e3, p.y * 1e3), radius, NEUTRAL.filled())
        }))?;
        let sides = [
            ("Left", [(0.0, 0.0), (0.0, h)]),
            ("Right", [(w, 0.0), (w, h)]),
            ("Bottom", [(0.0, 0.0), (w, 0.0)]),
            ("Top", [(0.0, h), (w, h)]),
        ];
        for (side, line) in sides {
            match s.walls.iter().find(|(name, _)| name == side) {
                Some((_, true)) => {
                    chart.draw_series([PathElement::new(line, BLACK.stroke_width(5))])?
                }
                Some((_, false)) => {
                    chart.draw_series([PathElement::new(line, BLACK.stroke_width(1))])?
                }
                None => chart.draw_series([DashedPathElement::new(
                    line,
                    8,
                    6,
                    BLACK.stroke_width(1),
                )])?,
            };
        }
        let blue = RGBColor(31, 119, 180);
        if let Some(v) = s.inlet_velocity {
            for k in 1..=4 {
                let x = w * k as f64 / 5.0;
                let arrow = [(x, -0.05 * h), (x, -0.005 * h)];
                chart.draw_series([PathElement::new(arrow, blue.stroke_width(3))])?;
                chart.draw_series([Polygon::new(
                    [
                        (x - 0.04 * w, -0.012 * h),
                        (x + 0.04 * w, -0.012 * h),
                        (x, -0.002 * h),
                    ],
                    blue.filled(),
                )])?;
            }
            let label = format!("gas inlet, v_g = {} mm/s", fmt_num(v * 1e3));
            chart.draw_series([Text::new(label, (0.05 * w, -0.025 * h), (FONT, 15))])?;
            let outlet = format!(
                "outlet, p = p0{}",
                if s.walls.iter().any(|(n, _)| n == "Top") {
                    " (behind the top wall)"
                } else {
                    ""
                }
            );
            chart.draw_series([Text::new(outlet, (0.05 * w, 1.045 * h), (FONT, 15))])?;
        }
        let mut key = vec![
            "thick: grounded conducting wall".to_string(),
            "thin: insulating wall".to_string(),
            "dashed: open side".to_string(),
        ];
        if let Some((nx, ny)) = s.gas_cells {
            key.push(format!("grid: {nx} x {ny} gas cells"));
        }
        key.push(format!("grey: {} particles, t = 0", s.particles.len()));
        key.push(format!("column {} x {} mm", fmt_num(w), fmt_num(h)));
        let (px, py) = chart.plotting_area().get_pixel_range();
        let left = (px.end + 30).max(0) as u32;
        let legend = root
            .clone()
            .shrink((left, py.start + 10), (size.0.saturating_sub(left), 200));
        for (i, line) in key.iter().enumerate() {
            legend.draw(&Text::new(line.as_str(), (0, 24 * i as i32), (FONT, 16)))?;
        }
        Ok(())
    })
}

/// The x and y ranges [mm] covered by the cells of `map`.
fn map_bounds(map: &ChargeMap) -> ((f64, f64), (f64, f64)) {
    let (x0, x1) = min_max(&map.x);
    let (y0, y1) = min_max(&map.y);
    let (dx, dy) = (map.cell.0 / 2.0, map.cell.1 / 2.0);
    (
        ((x0 - dx) * 1e3, (x1 + dx) * 1e3),
        ((y0 - dy) * 1e3, (y1 + dy) * 1e3),
    )
}

/// The pixels left for the plot of an [`mm_chart`] in an area of `(w, h)` pixels.
fn free_size((w, h): (u32, u32)) -> (f64, f64) {
    (
        w.saturating_sub(Y_LABELS + 2 * MARGIN + BAR_W) as f64,
        h.saturating_sub(X_LABELS + 2 * MARGIN + CAPTION) as f64,
    )
}

/// Pixels per mm of an [`mm_chart`] of a `(w, h)` mm domain in an area of `dims` pixels.
fn fit_scale(dims: (u32, u32), (w, h): (f64, f64)) -> f64 {
    let (free_w, free_h) = free_size(dims);
    (free_w / w).min(free_h / h)
}

type MmChart<'a> = ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A chart over (x0, x1) x (y0, y1) [mm] with one mm as many pixels along x as along y,
/// with labelled axes, no grid and `caption` above it, and right of it an area `BAR_W` wide
/// as high as the plot for a colour bar; all centred together in `area`.
fn mm_chart<'a>(
    area: &Area<'a>,
    caption: &str,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Result<(MmChart<'a>, Area<'a>)> {
    if !(x1 > x0 && y1 > y0) {
        bail!("empty plot domain x {x0}..{x1} mm, y {y0}..{y1} mm");
    }
    let (free_w, free_h) = free_size(area.dim_in_pixel());
    let scale = fit_scale(area.dim_in_pixel(), (x1 - x0, y1 - y0));
    let pad_x = ((free_w - scale * (x1 - x0)) / 2.0) as u32;
    let pad_y = ((free_h - scale * (y1 - y0)) / 2.0) as u32;
    let mut chart = ChartBuilder::on(&area.margin(pad_y + CAPTION, pad_y, pad_x, pad_x + BAR_W))
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(5)
        .y_labels(8)
        .x_desc("x [mm]")
        .y_desc("y [mm]")
        .x_label_formatter(&|v| tick(*v, x1 - x0))
        .y_label_formatter(&|v| tick(*v, y1 - y0))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()?;
    let (px, py) = chart.plotting_area().get_pixel_range();
    let (ax, ay) = area.get_base_pixel();
    let centre_bottom =
        TextStyle::from((FONT, 20).into_font()).pos(Pos::new(HPos::Center, VPos::Bottom));
    area.draw(&Text::new(
        caption,
        ((px.start + px.end) / 2 - ax, py.start - ay - 8),
        centre_bottom,
    ))?;
    let bar = area.clone().shrink(
        (px.end - ax + MARGIN as i32, py.start - ay),
        (BAR_W, (py.end - py.start) as u32),
    );
    Ok((chart, bar))
}

/// A vertical colour bar of `colour` over `range` filling the height of `area`, its axis
/// labelled `desc`.
fn colour_bar(
    area: &Area,
    (lo, hi): (f64, f64),
    desc: &str,
    colour: &dyn Fn(f64) -> RGBColor,
) -> Result<()> {
    let mut chart = ChartBuilder::on(area)
        .margin_right(12)
        .set_label_area_size(LabelAreaPosition::Right, BAR_W - 32)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .set_tick_mark_size(LabelAreaPosition::Right, 5)
        .y_labels(7)
        .y_desc(desc)
        .y_label_formatter(&|v| tick(*v, hi - lo))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()?;
    const STEPS: usize = 128;
    let step = (hi - lo) / STEPS as f64;
    chart.draw_series((0..STEPS).map(|i| {
        let v = lo + i as f64 * step;
        Rectangle::new([(0.0, v), (1.0, v + step)], colour(v + step / 2.0).filled())
    }))?;
    chart.draw_series([Rectangle::new([(0.0, lo), (1.0, hi)], BLACK)])?;
    Ok(())
}

/// Renders a figure of `size` pixels on a white background with `draw`, writing `X.tmp.png`
/// and then renaming it to `path` (`X.png`), so `path` is never seen half-written.
fn render(path: &Path, size: (u32, u32), draw: impl FnOnce(&Area) -> Result<()>) -> Result<()> {
    register_font()?;
    let tmp = path.with_extension("tmp.png");
    let drawn = (|| -> Result<()> {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
        Ok(())
    })();
    match drawn {
        Ok(()) => std::fs::rename(&tmp, path)
            .with_context(|| format!("renaming {} to {}", tmp.display(), path.display())),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e.context(format!("drawing {}", path.display())))
        }
    }
}

/// Registers the embedded font as [`FONT`] (once per process), so that text can be drawn and
/// measured.
fn register_font() -> Result<()> {
    static FONT_REGISTERED: OnceLock<bool> = OnceLock::new();
    if !*FONT_REGISTERED
        .get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok())
    {
        bail!("the embedded font assets/DejaVuSans.ttf is not a valid font");
    }
    Ok(())
}

/// The colour at `t` in [0, 1] (clamped) of the piecewise-linear colour map `stops`.
fn ramp(stops: &[RGBColor], t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let pos = t * (stops.len() - 1) as f64;
    let i = (pos.floor() as usize).min(stops.len() - 2);
    let f = pos - i as f64;
    let (a, b) = (stops[i], stops[i + 1]);
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// `(lo, hi)` widened by `pad` of its span on each side; a single value `v` becomes
/// `v` ± 10 % (± 0.5 for 0), an empty range (no finite values) `(0, 1)`.
fn padded((lo, hi): (f64, f64), pad: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        (0.0, 1.0)
    } else if hi > lo {
        (lo - pad * (hi - lo), hi + pad * (hi - lo))
    } else {
        let half = if lo == 0.0 { 0.5 } else { lo.abs() * 0.1 };
        (lo - half, hi + half)
    }
}

/// `v`, or 1 if `v` is zero or not finite (a scale for an all-zero map).
fn nonzero(v: f64) -> f64 {
    if v != 0.0 && v.is_finite() { v } else { 1.0 }
}

/// An axis tick label: `v` as [`fmt_num`], with values negligible against the axis `span`
/// shown as 0.
fn tick(v: f64, span: f64) -> String {
    fmt_num(if v.abs() < span.abs() * 1e-9 { 0.0 } else { v })
}

/// `v` with 4 significant digits and trailing zeros dropped: plain for 1e-3 <= |v| < 1e5,
/// else scientific (`2.5e-9`).
pub(super) fn fmt_num(v: f64) -> String {
    fn trim(s: &str) -> &str {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.')
        } else {
            s
        }
    }
    let a = v.abs();
    if v == 0.0 || !v.is_finite() {
        format!("{}", if v == 0.0 { 0.0 } else { v })
    } else if (1e-3..1e5).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
        trim(&format!("{v:.decimals$}")).to_string()
    } else {
        let s = format!("{v:.3e}");
        let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
        format!("{}e{exponent}", trim(mantissa))
    }
}
