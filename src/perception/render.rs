//! Pictures of perception results. Every picture has a title, axes with units (image pixels,
//! or metres on the ground), a legend for colours that mean classes, and a colour bar for
//! quantities (μ, OOD score, cost):
//!
//! - `labels.png`, `friction.png`, `ood.png`: one map each, aligned with the image;
//! - `overview.png`: the input with the crops, classes over the input, μ and OOD score;
//! - `plan.png`: the ground cost grid with the plan, the best rollout, start and goal;
//! - `overlay.png`: the planned path projected into the camera frame over the classes.
//!
//! Unclassified pixels are a light grey checkerboard, so they cannot be mistaken for any
//! class colour (dark asphalt in particular).

use super::camera::Camera;
use super::TerrainMaps;
use crate::error::{Error, Result};
use crate::planner::costmap::{CostMap, INSCRIBED, MAX_NON_OBSTACLE, UNKNOWN};
use crate::planner::State;
use crate::preprocess::Rgb8;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;
use std::path::Path;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// The two greys of the unclassified checkerboard.
pub const UNCLASSIFIED: [[u8; 3]; 2] = [[205, 205, 205], [235, 235, 235]];
/// Colour of OOD-outlier stripes.
pub const OUTLIER: [u8; 3] = [255, 0, 255];

/// The unclassified checkerboard at pixel (x, y) (4-px squares).
pub fn unclassified(x: usize, y: usize) -> [u8; 3] {
    UNCLASSIFIED[(x / 4 + y / 4) % 2]
}

/// A stable colour per class name (common terrains fixed, others from a palette).
pub fn class_colour(name: &str, index: usize) -> [u8; 3] {
    match name {
        "asphalt" => [45, 45, 60],
        "concrete" => [150, 150, 140],
        "tile" => [190, 90, 60],
        "brick" => [150, 50, 40],
        "gravel" => [140, 130, 110],
        "grass" | "turf" => [60, 160, 60],
        "soil" => [120, 80, 40],
        "mulch" => [90, 50, 30],
        "sand" => [230, 200, 120],
        "ice" => [120, 200, 250],
        "carpet" => [150, 60, 150],
        _ => {
            let c = Palette99::pick(index).to_rgba();
            [c.0, c.1, c.2]
        }
    }
}

/// Viridis-like ramp for t ∈ [0, 1] (5 stops, linear between them).
pub fn ramp(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f32;
    let mut o = [0u8; 3];
    for c in 0..3 {
        o[c] = (STOPS[i][c] + f * (STOPS[i + 1][c] - STOPS[i][c])).round() as u8;
    }
    o
}

/// Colour of a costmap_2d cost: green (free) to brown (252), black lethal/inscribed, grey
/// unknown.
pub fn cost_rgb(c: u8) -> [u8; 3] {
    if (INSCRIBED..UNKNOWN).contains(&c) {
        [20, 20, 20]
    } else if c == UNKNOWN {
        [150, 150, 150]
    } else {
        let t = c as f32 / MAX_NON_OBSTACLE as f32;
        let lerp = |a: f32, b: f32| (a + (b - a) * t) as u8;
        [lerp(170.0, 120.0), lerp(220.0, 72.0), lerp(150.0, 30.0)]
    }
}

fn per_pixel(maps: &TerrainMaps, f: impl Fn(usize, usize) -> [u8; 3]) -> Vec<u8> {
    let (w, h) = (maps.segmentation.width(), maps.segmentation.height());
    let mut out = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            out.extend_from_slice(&f(x, y));
        }
    }
    out
}

/// Class colour per pixel; OOD outliers get magenta diagonal stripes over their class colour.
pub fn labels_rgb(maps: &TerrainMaps) -> Vec<u8> {
    let names = maps.labels.clone().unwrap_or_default();
    // stripes stay visible when the picture is scaled down to ~700 px
    let stripe = (maps.segmentation.width().max(maps.segmentation.height()) / 60).max(8);
    per_pixel(maps, |x, y| match maps.at(x, y) {
        None => unclassified(x, y),
        Some(s) if s.outlier && (x + y) % stripe < stripe / 4 => OUTLIER,
        Some(s) => s.label.map_or(unclassified(x, y), |l| {
            class_colour(names.get(l).map_or("", String::as_str), l)
        }),
    })
}

/// μ per pixel on the ramp over 0 … 1.
pub fn friction_rgb(maps: &TerrainMaps) -> Vec<u8> {
    per_pixel(maps, |x, y| {
        maps.at(x, y)
            .and_then(|s| s.friction)
            .map_or(unclassified(x, y), ramp)
    })
}

/// The OOD colour range: from min(0, lowest score) to max(2 × threshold, highest score).
/// Scores are relative distances and can be negative.
pub fn ood_range(maps: &TerrainMaps, threshold: f64) -> (f32, f32) {
    let scores = maps.segments.iter().filter_map(|s| s.ood);
    let lo = scores.clone().fold(0f32, f32::min);
    let hi = scores.fold((2.0 * threshold) as f32, f32::max);
    (lo, if hi > lo { hi } else { lo + 1.0 })
}

/// OOD score per pixel on the ramp over [`ood_range`].
pub fn ood_rgb(maps: &TerrainMaps, threshold: f64) -> Vec<u8> {
    let (lo, hi) = ood_range(maps, threshold);
    per_pixel(maps, |x, y| {
        maps.at(x, y)
            .and_then(|s| s.ood)
            .map_or(unclassified(x, y), |o| ramp((o - lo) / (hi - lo)))
    })
}

fn perr(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |e| Error::Other(format!("plot {}: {e}", path.display()))
}

/// Fills the backend pixels `rect` of `root` with `f(fx, fy)`, fx/fy the fractions (0 … 1)
/// from the left and top edges.
fn blit(
    root: &Area,
    rect: &(Range<i32>, Range<i32>),
    f: impl Fn(f64, f64) -> [u8; 3],
) -> std::result::Result<(), String> {
    let (xr, yr) = rect;
    let (w, h) = (
        (xr.end - xr.start).max(1) as f64,
        (yr.end - yr.start).max(1) as f64,
    );
    for py in yr.clone() {
        for px in xr.clone() {
            let c = f((px - xr.start) as f64 / w, (py - yr.start) as f64 / h);
            root.draw_pixel((px, py), &RGBColor(c[0], c[1], c[2]))
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// An image panel: a chart with pixel axes (0 at the top-left, as images count) and the
/// raster drawn in its plotting area.
fn image_panel(
    root: &Area,
    area: &Area,
    title: &str,
    rgb: &[u8],
    w: usize,
    h: usize,
) -> std::result::Result<(Range<i32>, Range<i32>), String> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 17))
        .margin(6)
        .x_label_area_size(34)
        .y_label_area_size(46)
        // y runs from −h (the bottom row) to 0 (the top) and prints negated: the ticks fall
        // on round rows counted from the top (0, 100, 200 …), as images count, rather
        // than on round values of h − y (84, 184 … on a 384-px frame).
        .build_cartesian_2d(0f64..w as f64, -(h as f64)..0f64)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (px)")
        .y_desc("y (px, from the top)")
        .x_labels(5)
        .y_labels(5)
        .y_label_formatter(&|v| format!("{:.0}", 0.0 - v))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| e.to_string())?;
    let rect = chart.plotting_area().get_pixel_range();
    blit(root, &rect, |fx, fy| {
        let (x, y) = (
            ((fx * w as f64) as usize).min(w - 1),
            ((fy * h as f64) as usize).min(h - 1),
        );
        let i = (y * w + x) * 3;
        [rgb[i], rgb[i + 1], rgb[i + 2]]
    })?;
    Ok(rect)
}

/// Digits a colour bar's tick labels need over a range of `span`.
fn tick_digits(span: f64) -> usize {
    if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        2
    }
}

/// A vertical colour bar over [lo, hi] titled `label` (lines split at `\n`, drawn above the
/// bar so they cover no tick label), with an optional marked value.
fn colour_bar(
    root: &Area,
    area: &Area,
    label: &str,
    lo: f64,
    hi: f64,
    colour: impl Fn(f64) -> [u8; 3],
    mark: Option<(f64, &str)>,
) -> std::result::Result<(), String> {
    let lines: Vec<&str> = label.split('\n').collect();
    let (xr, yr) = area.get_pixel_range();
    for (k, line) in lines.iter().enumerate() {
        root.draw(&Text::new(
            line.to_string(),
            (xr.start + 6, yr.start + 8 + 15 * k as i32),
            ("sans-serif", 13).into_font(),
        ))
        .map_err(|e| e.to_string())?;
    }
    let mut chart = ChartBuilder::on(area)
        .margin_top(16 + 15 * lines.len() as u32)
        .margin_bottom(40)
        .margin_right(if mark.is_some() { 44 } else { 8 })
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..1f64, lo..hi)
        .map_err(|e| e.to_string())?;
    let n = 100;
    chart
        .draw_series((0..n).map(|i| {
            let (a, b) = (
                lo + (hi - lo) * i as f64 / n as f64,
                lo + (hi - lo) * (i + 1) as f64 / n as f64,
            );
            let c = colour((a + b) / 2.0);
            Rectangle::new([(0.0, a), (1.0, b)], RGBColor(c[0], c[1], c[2]).filled())
        }))
        .map_err(|e| e.to_string())?;
    // the axis after the colours, so no colour covers a tick label
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_formatter(&|v| format!("{v:.*}", tick_digits(hi - lo)))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| e.to_string())?;
    if let Some((v, text)) = mark {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, v), (1.0, v)],
                RED.stroke_width(3),
            )))
            .map_err(|e| e.to_string())?;
        // the label goes beside the bar, in two lines, so the bar stays readable
        let (px, py) = chart.backend_coord(&(1.0, v));
        for (k, line) in text.split('\n').enumerate() {
            root.draw(&Text::new(
                line.to_string(),
                (px + 3, py - 7 + 12 * k as i32),
                ("sans-serif", 11).into_font().color(&RED),
            ))
            .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// A swatch legend: a title, then one coloured square (or the unclassified checkerboard)
/// and a name per entry.
fn swatch_legend(
    root: &Area,
    area: &Area,
    title: &str,
    entries: &[(String, Option<[u8; 3]>)],
) -> std::result::Result<(), String> {
    let (xr, yr) = area.get_pixel_range();
    let (x0, y0) = (xr.start + 8, yr.start + 40);
    root.draw(&Text::new(
        title.to_string(),
        (x0, yr.start + 14),
        ("sans-serif", 15).into_font(),
    ))
    .map_err(|e| e.to_string())?;
    for (i, (name, c)) in entries.iter().enumerate() {
        let y = y0 + 24 * i as i32;
        match c {
            Some(c) => root
                .draw(&Rectangle::new(
                    [(x0, y), (x0 + 18, y + 18)],
                    RGBColor(c[0], c[1], c[2]).filled(),
                ))
                .map_err(|e| e.to_string())?,
            None => blit(root, &(x0..x0 + 18, y..y + 18), |fx, fy| {
                unclassified((fx * 18.0) as usize, (fy * 18.0) as usize)
            })?,
        }
        root.draw(&Rectangle::new(
            [(x0, y), (x0 + 18, y + 18)],
            BLACK.stroke_width(1),
        ))
        .map_err(|e| e.to_string())?;
        root.draw(&Text::new(
            name.clone(),
            (x0 + 26, y + 2),
            ("sans-serif", 14).into_font(),
        ))
        .map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn class_entries(maps: &TerrainMaps) -> Vec<(String, Option<[u8; 3]>)> {
    let names = maps.labels.clone().unwrap_or_default();
    let mut e: Vec<(String, Option<[u8; 3]>)> = names
        .iter()
        .enumerate()
        .map(|(i, n)| (n.clone(), Some(class_colour(n, i))))
        .collect();
    e.push(("OOD outlier (stripes)".into(), Some(OUTLIER)));
    e.push(("unclassified".into(), None));
    e
}

fn panel_size(w: usize, h: usize, long: f64) -> (u32, u32) {
    let s = long / w.max(h) as f64;
    (
        ((w as f64 * s).round() as u32).max(40),
        ((h as f64 * s).round() as u32).max(40),
    )
}

fn save(path: &Path, w: u32, h: u32, buf: &[u8]) -> Result<()> {
    crate::io::write_atomic(path, &crate::plot::png_bytes(w, h, buf)?)
}

/// What one single-map picture shows.
pub enum MapPicture {
    /// Classes, with the class legend.
    Labels,
    /// μ, with its colour bar.
    Friction,
    /// OOD score, with its colour bar and the outlier threshold.
    Ood(f64),
}

/// `labels.png` / `friction.png` / `ood.png`: one map over the image's pixel axes, with its
/// legend or colour bar. Written atomically.
pub fn map_png(path: &Path, maps: &TerrainMaps, what: MapPicture) -> Result<()> {
    crate::plot::ensure_fonts();
    let (iw, ih) = (maps.segmentation.width(), maps.segmentation.height());
    let (pw, ph) = panel_size(iw, ih, 720.0);
    let side = 260u32;
    let (w, h) = (pw + 60 + side, ph + 80);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let (left, right) = root.split_horizontally(pw + 60);
        let e = perr(path);
        match what {
            MapPicture::Labels => {
                image_panel(
                    &root,
                    &left,
                    "terrain class per segment (fused crops)",
                    &labels_rgb(maps),
                    iw,
                    ih,
                )
                .map_err(&e)?;
                swatch_legend(&root, &right, "class", &class_entries(maps)).map_err(&e)?;
            }
            MapPicture::Friction => {
                image_panel(
                    &root,
                    &left,
                    "friction coefficient μ per segment",
                    &friction_rgb(maps),
                    iw,
                    ih,
                )
                .map_err(&e)?;
                let (bar, rest) = right.split_horizontally(110);
                colour_bar(
                    &root,
                    &bar,
                    "friction μ",
                    0.0,
                    1.0,
                    |v| ramp(v as f32),
                    None,
                )
                .map_err(&e)?;
                swatch_legend(&root, &rest, "", &[("unclassified".into(), None)]).map_err(&e)?;
            }
            MapPicture::Ood(p99) => {
                let (lo, hi) = ood_range(maps, p99);
                image_panel(
                    &root,
                    &left,
                    "OOD score per segment (higher: less like training)",
                    &ood_rgb(maps, p99),
                    iw,
                    ih,
                )
                .map_err(&e)?;
                let (bar, rest) = right.split_horizontally(110);
                let text = format!("outlier\n> {p99:.1}");
                colour_bar(
                    &root,
                    &bar,
                    "OOD score",
                    lo as f64,
                    hi as f64,
                    |v| ramp(((v - lo as f64) / (hi - lo) as f64) as f32),
                    Some((p99, &text)),
                )
                .map_err(&e)?;
                swatch_legend(&root, &rest, "", &[("unclassified".into(), None)]).map_err(&e)?;
            }
        }
        root.present().map_err(|x| e(x.to_string()))?;
    }
    save(path, w, h, &buf)
}

/// The overview PNG: input (with the classified crops outlined), terrain classes over the
/// input, friction and OOD score, each with pixel axes; class legend; colour bars for μ and
/// the OOD score (its outlier threshold marked). Written atomically.
pub fn overview_png(
    path: &Path,
    image: &Rgb8,
    maps: &TerrainMaps,
    ood_p99: Option<f64>,
) -> Result<()> {
    crate::plot::ensure_fonts();
    let (iw, ih) = (image.width, image.height);
    let (pw, ph) = panel_size(iw, ih, 440.0);
    let (cell_w, cell_h, bar_w, legend_w) = (pw + 60, ph + 70, 125u32, 230u32);
    let w = 2 * (cell_w + bar_w) + legend_w;
    let h = 2 * cell_h + 30;
    let mut buf = vec![255u8; (w * h * 3) as usize];

    let mut overlay = labels_rgb(maps);
    for (o, i) in overlay.iter_mut().zip(&image.data) {
        *o = ((*o as u16 * 3 + *i as u16 * 2) / 5) as u8;
    }
    let mut framed = image.data.clone();
    // frames about 2 picture pixels wide whatever the scale
    let t = ((2.0 * iw.max(ih) as f64 / pw.max(ph) as f64).ceil() as usize).max(1);
    for s in &maps.segments {
        for q in &s.crops {
            for y in q.y..q.y + q.side {
                for x in q.x..q.x + q.side {
                    let edge = x < q.x + t
                        || y < q.y + t
                        || x + t >= q.x + q.side
                        || y + t >= q.y + q.side;
                    if edge {
                        framed[(y * iw + x) * 3..(y * iw + x) * 3 + 3]
                            .copy_from_slice(&[255, 255, 0]);
                    }
                }
            }
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let e = perr(path);
        root.draw(&Text::new(
            format!(
                "overview: {} segments, {} classified, {} OOD outliers",
                maps.segments.len(),
                maps.classified(),
                maps.outliers()
            ),
            (10, 6),
            ("sans-serif", 18).into_font(),
        ))
        .map_err(|x| e(x.to_string()))?;
        let body = root.margin(30, 0, 0, 0);
        let (grid, legend) = body.split_horizontally(2 * (cell_w + bar_w));
        let rows = grid.split_evenly((2, 2));
        let cell = |k: usize| rows[k].split_horizontally(cell_w);
        let (a, _) = cell(0);
        image_panel(
            &root,
            &a,
            "input; yellow: crops classified",
            &framed,
            iw,
            ih,
        )
        .map_err(&e)?;
        let (a, _) = cell(1);
        image_panel(&root, &a, "terrain class over the input", &overlay, iw, ih).map_err(&e)?;
        let (a, bar) = cell(2);
        image_panel(&root, &a, "friction μ", &friction_rgb(maps), iw, ih).map_err(&e)?;
        colour_bar(
            &root,
            &bar,
            "friction μ",
            0.0,
            1.0,
            |v| ramp(v as f32),
            None,
        )
        .map_err(&e)?;
        let (a, bar) = cell(3);
        match ood_p99 {
            Some(p99) => {
                let (lo, hi) = ood_range(maps, p99);
                image_panel(&root, &a, "OOD score", &ood_rgb(maps, p99), iw, ih).map_err(&e)?;
                let text = format!("outlier\n> {p99:.1}");
                colour_bar(
                    &root,
                    &bar,
                    "OOD score",
                    lo as f64,
                    hi as f64,
                    |v| ramp(((v - lo as f64) / (hi - lo) as f64) as f32),
                    Some((p99, &text)),
                )
                .map_err(&e)?;
            }
            None => {
                let (xr, yr) = a.get_pixel_range();
                root.draw(&Text::new(
                    "OOD score: none stored with the weights",
                    (xr.start + 10, yr.start + 30),
                    ("sans-serif", 15).into_font(),
                ))
                .map_err(|x| e(x.to_string()))?;
            }
        }
        swatch_legend(&root, &legend, "class", &class_entries(maps)).map_err(&e)?;
        root.present().map_err(|x| e(x.to_string()))?;
    }
    save(path, w, h, &buf)
}

/// `plan.png`: the ground cost grid (metres, robot frame) with its cost colour bar, the best
/// sampled rollout, the plan, start and goal, and a legend. Written atomically.
pub fn plan_png(
    path: &Path,
    map: &CostMap,
    plan: &[State],
    best: Option<&[State]>,
    start: State,
    goal: [f32; 2],
) -> Result<()> {
    grid_png(
        path,
        map,
        "plan over the ground cost grid (robot frame)",
        Some((plan, best, start, goal)),
    )
}

/// `costmap_view.png`: the ground cost grid as people read it — metres, robot frame, cost
/// colour bar, unknown and lethal in the legend. (`costmap.png` beside it is the map file's
/// data: one grey byte per cell, the cost, as map_server and `rsnet plan` read it.)
pub fn costmap_png(path: &Path, map: &CostMap) -> Result<()> {
    grid_png(
        path,
        map,
        "ground cost grid (robot frame; costmap.png holds its bytes)",
        None,
    )
}

/// The plan, the best rollout, start and goal drawn over a grid picture.
type PlanLayers<'a> = (&'a [State], Option<&'a [State]>, State, [f32; 2]);

/// The cost grid in metres with its colour bar and legend, and a plan over it when given.
fn grid_png(path: &Path, map: &CostMap, title: &str, plan: Option<PlanLayers>) -> Result<()> {
    crate::plot::ensure_fonts();
    let (mw, mh) = (map.width(), map.height());
    let (pw, ph) = panel_size(mw, mh, 640.0);
    let bar_w = 110u32;
    let (w, h) = (pw + 80 + bar_w, ph + 100);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let [x0, x1, y0, y1] = map.extent();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let e = perr(path);
        let (left, bar) = root.split_horizontally(pw + 80);
        let mut chart = ChartBuilder::on(&left)
            .caption(title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(52)
            .build_cartesian_2d(x0 as f64..x1 as f64, y0 as f64..y1 as f64)
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x forward (m)")
            .y_desc("y left (m)")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        let rect = chart.plotting_area().get_pixel_range();
        blit(&root, &rect, |fx, fy| {
            let ix = ((fx * mw as f64) as usize).min(mw - 1);
            let iy = (((1.0 - fy) * mh as f64) as usize).min(mh - 1);
            cost_rgb(map.get(ix, iy))
        })
        .map_err(&e)?;
        let pts = |s: &[State]| {
            s.iter()
                .map(|p| (p.x as f64, p.y as f64))
                .collect::<Vec<_>>()
        };
        if let Some((plan, best, start, goal)) = plan {
            if let Some(b) = best {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        pts(b),
                        BLUE.stroke_width(2),
                    )))
                    .map_err(|x| e(x.to_string()))?
                    .label("best sampled rollout")
                    .legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2))
                    });
            }
            chart
                .draw_series(std::iter::once(PathElement::new(
                    pts(plan),
                    RED.stroke_width(3),
                )))
                .map_err(|x| e(x.to_string()))?
                .label("plan (optimised controls)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(3)));
            chart
                .draw_series(std::iter::once(Circle::new(
                    (start.x as f64, start.y as f64),
                    6,
                    WHITE.filled().stroke_width(2),
                )))
                .map_err(|x| e(x.to_string()))?
                .label("start")
                .legend(|(x, y)| Circle::new((x + 10, y), 5, WHITE.filled()));
            chart
                .draw_series(std::iter::once(Circle::new(
                    (goal[0] as f64, goal[1] as f64),
                    6,
                    YELLOW.filled(),
                )))
                .map_err(|x| e(x.to_string()))?
                .label("goal")
                .legend(|(x, y)| Circle::new((x + 10, y), 5, YELLOW.filled()));
        }
        let grey = cost_rgb(UNKNOWN);
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(|x| e(x.to_string()))?
            .label("unknown (255)")
            .legend(move |(x, y)| {
                Rectangle::new(
                    [(x, y - 5), (x + 20, y + 5)],
                    RGBColor(grey[0], grey[1], grey[2]).filled(),
                )
            });
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(|x| e(x.to_string()))?
            .label("lethal (253-254)")
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 5), (x + 20, y + 5)], RGBColor(20, 20, 20).filled())
            });
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|x| e(x.to_string()))?;
        colour_bar(
            &root,
            &bar,
            "cost byte\n(costmap_2d)\n0 free … 252",
            0.0,
            MAX_NON_OBSTACLE as f64,
            |v| cost_rgb(v as u8),
            None,
        )
        .map_err(&e)?;
        root.present().map_err(|x| e(x.to_string()))?;
    }
    save(path, w, h, &buf)
}

/// `overlay.png`: the classes over the camera frame with the planned path (on the ground,
/// z = 0) projected into it, pixel axes, legend. Path points behind the camera or out of
/// the frame are left out. Written atomically.
pub fn overlay_png(
    path: &Path,
    image: &Rgb8,
    maps: &TerrainMaps,
    camera: &Camera,
    plan: &[State],
    goal: [f32; 2],
) -> Result<()> {
    crate::plot::ensure_fonts();
    let (iw, ih) = (image.width, image.height);
    let (pw, ph) = panel_size(iw, ih, 900.0);
    let legend_w = 240u32;
    let (w, h) = (pw + 60 + legend_w, ph + 80);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let mut overlay = labels_rgb(maps);
    for (o, i) in overlay.iter_mut().zip(&image.data) {
        *o = ((*o as u16 * 2 + *i as u16 * 3) / 5) as u8;
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let e = perr(path);
        let (left, right) = root.split_horizontally(pw + 60);
        let rect = image_panel(
            &root,
            &left,
            "planned path in the camera frame, over the terrain classes",
            &overlay,
            iw,
            ih,
        )
        .map_err(&e)?;
        let (xr, yr) = rect;
        let to_px = |u: f64, v: f64| {
            (
                xr.start + (u / iw as f64 * (xr.end - xr.start) as f64) as i32,
                yr.start + (v / ih as f64 * (yr.end - yr.start) as f64) as i32,
            )
        };
        // split the path into runs that stay in view
        let mut runs: Vec<Vec<(i32, i32)>> = vec![Vec::new()];
        for s in plan {
            match camera
                .project([s.x as f64, s.y as f64, 0.0])
                .and_then(|(u, v)| camera.contains(u, v).map(|_| (u, v)))
            {
                Some((u, v)) => runs.last_mut().expect("one run").push(to_px(u, v)),
                None => {
                    if !runs.last().expect("one run").is_empty() {
                        runs.push(Vec::new());
                    }
                }
            }
        }
        for r in runs.iter().filter(|r| r.len() > 1) {
            root.draw(&PathElement::new(r.clone(), RED.stroke_width(4)))
                .map_err(|x| e(x.to_string()))?;
        }
        if let Some((u, v)) = camera
            .project([goal[0] as f64, goal[1] as f64, 0.0])
            .filter(|&(u, v)| camera.contains(u, v).is_some())
        {
            root.draw(&Circle::new(to_px(u, v), 8, YELLOW.filled()))
                .map_err(|x| e(x.to_string()))?;
        }
        let mut entries = class_entries(maps);
        entries.insert(0, ("goal (if in view)".into(), Some([255, 255, 0])));
        entries.insert(0, ("planned path (ground)".into(), Some([255, 0, 0])));
        swatch_legend(&root, &right, "legend", &entries).map_err(&e)?;
        root.present().map_err(|x| e(x.to_string()))?;
    }
    save(path, w, h, &buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_ends_and_clamps() {
        assert_eq!(ramp(0.0), [68, 1, 84]);
        assert_eq!(ramp(1.0), [253, 231, 37]);
        assert_eq!(ramp(7.0), ramp(1.0));
        assert_eq!(ramp(f32::NAN), ramp(0.0));
    }

    #[test]
    fn unclassified_is_unlike_every_class_colour() {
        for (i, n) in [
            "asphalt", "concrete", "tile", "gravel", "grass", "soil", "mulch", "sand", "ice", "x",
        ]
        .iter()
        .enumerate()
        {
            let c = class_colour(n, i);
            for u in UNCLASSIFIED {
                let d: i32 = (0..3).map(|k| (c[k] as i32 - u[k] as i32).abs()).sum();
                assert!(d > 60, "{n} {c:?} vs unclassified {u:?}");
            }
        }
    }
}
