//! PNG plots of a cost map with rollouts and paths (paper Fig. 10 style): the map in metres
//! with a title and axes, green free space to brown costly terrain (a colour bar gives the
//! costmap_2d scale), black lethal, grey unknown; thin black sampled rollouts, thick coloured
//! paths, start and goal markers, and a legend naming every mark. Text uses the embedded font
//! ([`crate::plot::ensure_fonts`]), so it renders on machines without system fonts.

use super::costmap::{CostMap, INSCRIBED, MAX_NON_OBSTACLE, UNKNOWN};
use super::dynamics::State;
use crate::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// A path to draw: poses, colour, width and its legend entry.
pub struct PathSpec<'a> {
    /// The poses, in order.
    pub poses: &'a [State],
    /// Line colour.
    pub rgb: [u8; 3],
    /// Line width in pixels.
    pub width: u32,
    /// Legend text.
    pub label: String,
}

/// What to draw over the map.
pub struct Scene<'a> {
    /// The picture's title.
    pub title: String,
    /// Sampled rollouts (thin black lines) and their legend text.
    pub rollouts: &'a [Vec<State>],
    /// Legend text of the rollouts (unused when there are none).
    pub rollout_label: String,
    /// Thick paths, drawn in order (later on top).
    pub paths: &'a [PathSpec<'a>],
    /// Start pose (white dot with a heading tick).
    pub start: Option<State>,
    /// Goal position (yellow dot).
    pub goal: Option<[f32; 2]>,
    /// A warning printed in red under the legend (e.g. the plan ends short of the goal).
    pub warning: Option<String>,
}

/// The colour of a cost cell: green (0, free) to brown (252), black lethal/inscribed, grey
/// unknown.
pub fn cell_rgb(c: u8) -> [u8; 3] {
    if (INSCRIBED..UNKNOWN).contains(&c) {
        [20, 20, 20]
    } else if c == UNKNOWN {
        [150, 150, 150]
    } else {
        let t = c.min(MAX_NON_OBSTACLE) as f32 / MAX_NON_OBSTACLE as f32;
        let lerp = |a: f32, b: f32| (a + (b - a) * t) as u8;
        [lerp(170.0, 120.0), lerp(220.0, 72.0), lerp(150.0, 30.0)]
    }
}

const TOP: u32 = 44;
const BOTTOM: u32 = 52;
const LEFT: u32 = 70;
const PANEL: u32 = 300;
const PAD: u32 = 14;

/// Renders the map and `scene` to a PNG whose map area is at most `max_px` pixels on its long
/// side (cells are square on the picture), written atomically.
pub fn render(map: &CostMap, scene: &Scene, max_px: u32, out: &Path) -> Result<()> {
    crate::plot::ensure_fonts();
    let (mw, mh) = (map.width() as f32, map.height() as f32);
    // At least 360 px on the long side so text fits beside small maps.
    let scale = (max_px.max(360) as f32 / mw.max(mh)).max(0.5);
    let (pw, ph) = ((mw * scale).round() as u32, (mh * scale).round() as u32);
    let w = LEFT + pw + PAD + PANEL;
    let h = TOP + ph.max(330) + BOTTOM;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let perr = |e: String| Error::Other(format!("plot {}: {e}", out.display()));
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let (left, panel) = root.split_horizontally(LEFT + pw + PAD);
        draw_map_chart(map, scene, &left, (pw, ph)).map_err(perr)?;
        draw_panel(scene, &panel, ph.max(330)).map_err(perr)?;
        root.present().map_err(|e| perr(e.to_string()))?;
    }
    crate::io::write_atomic(out, &crate::plot::png_bytes(w, h, &buf)?)
}

type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;

/// The map, in metres, with rollouts, paths, start and goal.
fn draw_map_chart(
    map: &CostMap,
    scene: &Scene,
    area: &Area,
    (pw, ph): (u32, u32),
) -> std::result::Result<(), String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let [x0, x1, y0, y1] = map.extent();
    let (aw, ah) = area.dim_in_pixel();
    // LEFT includes the 8-px margin that keeps the rotated "y (m)" inside the picture.
    let mut chart = ChartBuilder::on(area)
        .caption(&scene.title, ("sans-serif", 18))
        .margin_top(TOP.saturating_sub(30))
        .margin_left(8)
        .margin_right(PAD + aw.saturating_sub(LEFT + pw + PAD))
        .margin_bottom(ah.saturating_sub(TOP + ph + BOTTOM))
        .x_label_area_size(BOTTOM - 4)
        .y_label_area_size(LEFT - 8)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .x_label_formatter(&|v| format!("{v:.1}"))
        .y_label_formatter(&|v| format!("{v:.1}"))
        .axis_desc_style(("sans-serif", 14))
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|x| e(&x))?;
    // The cells, one picture pixel at a time (plotting area pixels → metres → cell).
    let plot = chart.plotting_area();
    let (rx, ry) = plot.get_pixel_range();
    let (fw, fh) = ((rx.end - rx.start) as f32, (ry.end - ry.start) as f32);
    let root = plot.strip_coord_spec();
    let (ox, oy) = root.get_base_pixel();
    for py in ry.clone() {
        let ym = y1 - (py - ry.start) as f32 / fh * (y1 - y0);
        for px in rx.clone() {
            let xm = x0 + (px - rx.start) as f32 / fw * (x1 - x0);
            let res = map.resolution();
            let [mox, moy] = map.origin();
            let ix = (((xm - mox) / res) as usize).min(map.width() - 1);
            let iy = (((ym - moy) / res) as usize).min(map.height() - 1);
            let [r, g, b] = cell_rgb(map.get(ix, iy));
            root.draw_pixel((px - ox, py - oy), &RGBColor(r, g, b))
                .map_err(|x| e(&x))?;
        }
    }
    let pts = |s: &[State]| s.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>();
    for r in scene.rollouts {
        chart
            .draw_series(std::iter::once(PathElement::new(
                pts(r),
                BLACK.mix(0.3).stroke_width(1),
            )))
            .map_err(|x| e(&x))?;
    }
    for p in scene.paths {
        let col = RGBColor(p.rgb[0], p.rgb[1], p.rgb[2]);
        chart
            .draw_series(std::iter::once(PathElement::new(
                pts(p.poses),
                col.stroke_width(p.width),
            )))
            .map_err(|x| e(&x))?;
    }
    // Markers are sized in pixels; the heading tick is 4 % of the map's long side.
    let tick = 0.04 * (x1 - x0).max(y1 - y0);
    if let Some(s) = scene.start {
        let head = (s.x + tick * s.theta.cos(), s.y + tick * s.theta.sin());
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(s.x, s.y), head],
                BLACK.stroke_width(2),
            )))
            .map_err(|x| e(&x))?;
        marker(&mut chart, (s.x, s.y), WHITE)?;
    }
    if let Some(g) = scene.goal {
        marker(&mut chart, (g[0], g[1]), YELLOW)?;
    }
    Ok(())
}

type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf32, plotters::coord::types::RangedCoordf32>,
>;

/// A filled dot with a black ring.
fn marker(chart: &mut Chart, at: (f32, f32), fill: RGBColor) -> std::result::Result<(), String> {
    chart
        .draw_series([
            Circle::new(at, 7, BLACK.filled()),
            Circle::new(at, 5, fill.filled()),
        ])
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// The right-hand panel: the cost colour bar (with lethal and unknown swatches) and the
/// legend.
fn draw_panel(scene: &Scene, area: &Area, ph: u32) -> std::result::Result<(), String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let font = ("sans-serif", 13).into_font();
    // Draws `s` (lines split at '\n') and returns the height it took.
    let text = |s: &str, at: (i32, i32)| -> std::result::Result<i32, String> {
        for (i, line) in s.lines().enumerate() {
            area.draw(&Text::new(
                line.to_string(),
                (at.0, at.1 + 16 * i as i32),
                font.clone(),
            ))
            .map_err(|x| e(&x))?;
        }
        Ok(16 * s.lines().count().max(1) as i32)
    };
    let top = TOP as i32;
    // Colour bar: 0 at the bottom, 252 at the top.
    let (bx, bw, bh) = (8, 22, (ph as i32 / 2).clamp(120, 260));
    text("terrain cost (costmap_2d)", (0, top - 20))?;
    for i in 0..bh {
        let c = ((bh - 1 - i) as f32 / (bh - 1) as f32 * MAX_NON_OBSTACLE as f32).round() as u8;
        let [r, g, b] = cell_rgb(c);
        area.draw(&Rectangle::new(
            [(bx, top + i), (bx + bw, top + i + 1)],
            RGBColor(r, g, b).filled(),
        ))
        .map_err(|x| e(&x))?;
    }
    area.draw(&Rectangle::new(
        [(bx, top), (bx + bw, top + bh)],
        BLACK.stroke_width(1),
    ))
    .map_err(|x| e(&x))?;
    for v in [0u32, 63, 126, 189, 252] {
        let y = top + bh - 1 - (v as i32 * (bh - 1) / MAX_NON_OBSTACLE as i32);
        area.draw(&PathElement::new(
            vec![(bx + bw, y), (bx + bw + 4, y)],
            BLACK,
        ))
        .map_err(|x| e(&x))?;
        let label = match v {
            0 => "0 free".to_string(),
            252 => "252 highest".to_string(),
            _ => v.to_string(),
        };
        text(&label, (bx + bw + 7, y - 7))?;
    }
    let mut y = top + bh + 14;
    for (c, label) in [(254u8, "253–254 lethal"), (UNKNOWN, "255 unknown")] {
        let [r, g, b] = cell_rgb(c);
        area.draw(&Rectangle::new(
            [(bx, y), (bx + bw, y + 14)],
            RGBColor(r, g, b).filled(),
        ))
        .map_err(|x| e(&x))?;
        text(label, (bx + bw + 7, y))?;
        y += 20;
    }
    // Legend.
    y += 14;
    text("legend", (0, y))?;
    y += 20;
    let line = |y: i32, col: RGBAColor, width: u32| {
        area.draw(&PathElement::new(
            vec![(bx, y + 7), (bx + bw, y + 7)],
            col.stroke_width(width),
        ))
    };
    for p in scene.paths {
        line(y, RGBColor(p.rgb[0], p.rgb[1], p.rgb[2]).to_rgba(), p.width).map_err(|x| e(&x))?;
        y += text(&p.label, (bx + bw + 7, y))? + 4;
    }
    if !scene.rollouts.is_empty() {
        line(y, BLACK.mix(0.5), 1).map_err(|x| e(&x))?;
        y += text(&scene.rollout_label, (bx + bw + 7, y))? + 4;
    }
    for (show, fill, label) in [
        (scene.start.is_some(), WHITE, "start (tick: heading)"),
        (scene.goal.is_some(), YELLOW, "goal"),
    ] {
        if show {
            let c = (bx + bw / 2, y + 7);
            area.draw(&Circle::new(c, 7, BLACK.filled()))
                .map_err(|x| e(&x))?;
            area.draw(&Circle::new(c, 5, fill.filled()))
                .map_err(|x| e(&x))?;
            text(label, (bx + bw + 7, y))?;
            y += 20;
        }
    }
    if let Some(w) = &scene.warning {
        let red = ("sans-serif", 13).into_font().color(&RED);
        for (i, line) in wrap(&format!("warning: {w}"), 40).iter().enumerate() {
            area.draw(&Text::new(
                line.clone(),
                (0, y + 10 + 16 * i as i32),
                red.clone(),
            ))
            .map_err(|x| e(&x))?;
        }
    }
    Ok(())
}

/// `s` broken into lines of at most `width` characters at spaces.
fn wrap(s: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in s.split(' ') {
        let cur = lines.last_mut().expect("one line at least");
        if !cur.is_empty() && cur.chars().count() + 1 + word.chars().count() > width {
            lines.push(word.to_string());
        } else {
            if !cur.is_empty() {
                cur.push(' ');
            }
            cur.push_str(word);
        }
    }
    lines
}

/// The plan picture of `rsnet plan` and `navigate`: the map, the plan (saying whether it is
/// the weighted mean or the best sample), the best sampled rollout, start, goal, and the
/// plan's goal warning.
pub fn plan_picture(
    out: &Path,
    map: &CostMap,
    plan: &super::Plan,
    start: State,
    goal: [f32; 2],
    title: String,
) -> Result<()> {
    let best = plan.best_trajectory.clone().unwrap_or_default();
    let global: Vec<State> = plan
        .global_path
        .iter()
        .flatten()
        .map(|p| State {
            x: p[0],
            y: p[1],
            theta: 0.0,
        })
        .collect();
    let mut paths = Vec::new();
    if !global.is_empty() {
        paths.push(PathSpec {
            poses: &global,
            rgb: [150, 60, 200],
            width: 2,
            label: "global path (Dijkstra on the grid)".into(),
        });
    }
    paths.push(PathSpec {
        poses: &plan.trajectory,
        rgb: [220, 30, 30],
        width: 5,
        label: match plan.source {
            super::PlanSource::WeightedMean => "plan (the weighted mean)".into(),
            super::PlanSource::BestSample => {
                "plan (the best sample: the\nweighted mean cost more)".into()
            }
        },
    });
    if !best.is_empty() {
        paths.push(PathSpec {
            poses: &best,
            rgb: [40, 80, 230],
            width: 2,
            label: format!("best sampled rollout (cost {:.1})", plan.min_cost),
        });
    }
    let scene = Scene {
        title,
        rollouts: &[],
        rollout_label: String::new(),
        paths: &paths,
        start: Some(start),
        goal: Some(goal),
        warning: plan.goal_warning(),
    };
    render(map, &scene, 800, out)
}
