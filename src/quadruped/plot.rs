//! Pictures of quadruped episodes: CoM height, forward velocity and foot slip ratio against
//! time (paper Fig. 7 style), and per-class success rates of the Monte Carlo.

use super::episode::{Trace, FALL_HEIGHT};
use super::montecarlo::Report;
use crate::error::{Error, Result};
use crate::plot::{ensure_fonts, png_bytes};
use plotters::prelude::*;
use std::path::Path;

fn perr(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |e| Error::Other(format!("plot {}: {e}", path.display()))
}

const COLOURS: [RGBColor; 4] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// Three stacked panels (CoM height, forward velocity, slip ratio) for each named trace
/// (name, colour index: 0 fixed, 1 estimated, 2 oracle, so the controllers keep their colours);
/// `mu_true` draws the ground's μ on the slip panel. Written atomically as PNG.
pub fn traces_png(
    path: &Path,
    title: &str,
    series: &[(&str, usize, &Trace)],
    mu_true: Option<f64>,
    reference: (f64, f64),
) -> Result<()> {
    ensure_fonts();
    let (w, h) = (1000u32, 900u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let e = perr(path);
    let t_max = series
        .iter()
        .filter_map(|(_, _, t)| t.t.last().copied())
        .fold(1.0, f64::max);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let root = root
            .titled(title, ("sans-serif", 22))
            .map_err(|x| e(x.to_string()))?;
        let panels = root.split_evenly((3, 1));
        type Get = fn(&Trace) -> &Vec<f64>;
        // The slip panel is scaled to what happened (and the true μ line).
        let slip_max = series
            .iter()
            .flat_map(|(_, _, t)| t.slip_ratio.iter().copied())
            .filter(|v| v.is_finite())
            .fold(mu_true.unwrap_or(0.0), f64::max);
        // (y label, values, y range, a horizontal line and its name).
        type Panel<'a> = (&'a str, Get, f64, f64, Option<f64>, &'a str);
        let spec: [Panel; 3] = [
            (
                "CoM height (m)",
                |t| &t.com_z,
                0.0,
                0.4,
                Some(reference.0),
                "reference height",
            ),
            (
                "forward velocity (m/s)",
                |t| &t.vel_x,
                -0.5,
                1.0,
                Some(reference.1),
                "reference velocity",
            ),
            (
                "slip ratio |f_t|/f_n",
                |t| &t.slip_ratio,
                0.0,
                (slip_max * 1.3).max(0.1),
                mu_true,
                "true μ",
            ),
        ];
        for (pi, (panel, (ylab, get, y0, y1, line, line_name))) in
            panels.iter().zip(spec).enumerate()
        {
            let mut chart = ChartBuilder::on(panel)
                .margin(8)
                .x_label_area_size(36)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t_max, y0..y1)
                .map_err(|x| e(x.to_string()))?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc(ylab)
                .draw()
                .map_err(|x| e(x.to_string()))?;
            for (order, (name, ci, tr)) in series.iter().enumerate() {
                let c = COLOURS[ci % COLOURS.len()];
                // Each later line is thinner than the one before, so where two controllers
                // do the same (the estimated and the oracle on a well-estimated μ) the first
                // shows around the second instead of hiding under it.
                let width = line_width(order, series.len());
                let pts: Vec<(f64, f64)> =
                    tr.t.iter()
                        .zip(get(tr))
                        .filter(|(_, v)| v.is_finite())
                        .map(|(&t, &v)| (t, v.clamp(y0, y1)))
                        .collect();
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(width)))
                    .map_err(|x| e(x.to_string()))?
                    .label(*name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(width))
                    });
            }
            if let Some(v) = line {
                chart
                    .draw_series(LineSeries::new(
                        vec![(0.0, v), (t_max, v)],
                        BLACK.stroke_width(1),
                    ))
                    .map_err(|x| e(x.to_string()))?
                    .label(format!("{line_name} {v:.2}"))
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
            }
            if pi == 0 {
                // The line success is judged by: dashed, dark and labelled on the plot itself.
                let fall = FALL_HEIGHT;
                let dark = RGBColor(60, 60, 60);
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(0.0, fall), (t_max, fall)],
                        10,
                        6,
                        dark.stroke_width(2),
                    ))
                    .map_err(|x| e(x.to_string()))?
                    .label(format!("fall threshold {fall:.2} m"))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], dark.stroke_width(2))
                    });
                chart
                    .draw_series(std::iter::once(Text::new(
                        format!("fall below {fall:.2} m"),
                        (t_max * 0.01, fall - 0.035),
                        ("sans-serif", 13).into_font().color(&dark),
                    )))
                    .map_err(|x| e(x.to_string()))?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|x| e(x.to_string()))?;
        }
        root.present().map_err(|x| e(x.to_string()))?;
    }
    crate::io::write_atomic(path, &png_bytes(w, h, &buf)?)
}

/// Stroke width of the `order`-th of `n` lines: 2 px for the last, 2 px more for each
/// before it.
fn line_width(order: usize, n: usize) -> u32 {
    2 + 2 * (n.saturating_sub(1).saturating_sub(order)) as u32
}

/// Grouped bars: success rate per class for each controller.
pub fn class_success_png(path: &Path, report: &Report, mu_fixed: f64) -> Result<()> {
    ensure_fonts();
    let (w, h) = (1000u32, 500u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let e = perr(path);
    let n = report.classes.len().max(1);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "Success rate per terrain class ({} episodes)",
                    report.episodes
                ),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(64)
            .y_label_area_size(60)
            // Room above 100 % for the values over the bars and the legend; the ticks (drawn
            // below) stop at 100, where the rates do.
            .build_cartesian_2d(0.0..n as f64, 0.0..130.0)
            .map_err(|x| e(x.to_string()))?;
        let names: Vec<(String, String)> = report
            .classes
            .iter()
            .map(|c| (c.class.clone(), format!("μ {:.2}", c.mu_class)))
            .collect();
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(0)
            .y_labels(0)
            .x_desc("terrain class (class μ)")
            .y_desc("success rate (%)")
            .draw()
            .map_err(|x| e(x.to_string()))?;
        // The rate's ticks, 0 to 100 %, each with a light guide line across the plot.
        for v in (0..=100).step_by(20).map(f64::from) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(0.0, v), (n as f64, v)],
                    RGBColor(225, 225, 225),
                )))
                .map_err(|x| e(x.to_string()))?;
            let (px, py) = chart.backend_coord(&(0.0, v));
            let label = format!("{v:.0}");
            let style: TextStyle = ("sans-serif", 12).into();
            let (tw, th) = root
                .estimate_text_size(&label, &style)
                .map_err(|x| e(x.to_string()))?;
            root.draw(&PathElement::new(vec![(px - 5, py), (px, py)], BLACK))
                .map_err(|x| e(x.to_string()))?;
            root.draw(&Text::new(
                label,
                (px - 8 - tw as i32, py - th as i32 / 2),
                style,
            ))
            .map_err(|x| e(x.to_string()))?;
        }
        // Class names under their groups, centred, as the axis's tick labels.
        for (i, (name, mu)) in names.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(i as f64 + 0.5, 0.0));
            for (k, (text, size)) in [(name, 14), (mu, 12)].into_iter().enumerate() {
                let style: TextStyle = ("sans-serif", size).into();
                let (tw, _) = root
                    .estimate_text_size(text, &style)
                    .map_err(|x| e(x.to_string()))?;
                root.draw(&Text::new(
                    text.clone(),
                    (px - tw as i32 / 2, py + 6 + 16 * k as i32),
                    style,
                ))
                .map_err(|x| e(x.to_string()))?;
            }
        }
        type Rate = Box<dyn Fn(&super::montecarlo::ClassSummary) -> Option<f64>>;
        let groups: [(String, Rate); 3] = [
            (format!("fixed μ = {mu_fixed}"), Box::new(|c| Some(c.fixed))),
            (
                "estimated (network μ)".to_string(),
                Box::new(|c| c.estimated),
            ),
            ("oracle (true μ)".to_string(), Box::new(|c| Some(c.oracle))),
        ];
        for (gi, (name, get)) in groups.iter().enumerate() {
            let col = COLOURS[gi];
            let bars: Vec<_> = report
                .classes
                .iter()
                .enumerate()
                .filter_map(|(i, c)| {
                    let v = get(c)? * 100.0;
                    let x0 = i as f64 + 0.1 + 0.27 * gi as f64;
                    Some(Rectangle::new([(x0, 0.0), (x0 + 0.25, v)], col.filled()))
                })
                .collect();
            // The value over each bar (a 0 % bar is otherwise invisible; n/a: no patch).
            let values: Vec<_> = report
                .classes
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    let x0 = i as f64 + 0.1 + 0.27 * gi as f64;
                    let (txt, v) = match get(c) {
                        Some(v) => (format!("{:.0}", v * 100.0), v * 100.0),
                        None => ("n/a".to_string(), 0.0),
                    };
                    Text::new(txt, (x0 + 0.05, v + 4.0), ("sans-serif", 12))
                })
                .collect();
            chart.draw_series(values).map_err(|x| e(x.to_string()))?;
            chart
                .draw_series(bars)
                .map_err(|x| e(x.to_string()))?
                .label(name.as_str())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], col.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperMiddle)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(x.to_string()))?;
        root.present().map_err(|x| e(x.to_string()))?;
    }
    crate::io::write_atomic(path, &png_bytes(w, h, &buf)?)
}
