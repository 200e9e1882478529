//! The loss curves as a PNG: top panel, training loss per task (exponential moving average over
//! that task's steps, α = 0.1) against the step; bottom panel, the validation metric per task.

use std::collections::BTreeMap;
use std::path::Path;

use data::task::Task;
use plotters::prelude::*;

use crate::trainer::{LossRow, ValRow};
use crate::{Result, TrainError};

fn series_range(series: &BTreeMap<Task, Vec<(f64, f64)>>) -> Option<(f64, f64, f64, f64)> {
    let pts: Vec<&(f64, f64)> = series.values().flatten().filter(|(_, y)| y.is_finite() && *y > 0.0).collect();
    if pts.is_empty() {
        return None;
    }
    let x1 = pts.iter().map(|p| p.0).fold(f64::MIN, f64::max).max(1.0);
    let y0 = pts.iter().map(|p| p.1).fold(f64::MAX, f64::min);
    let y1 = pts.iter().map(|p| p.1).fold(f64::MIN, f64::max);
    let (y0, y1) = if y1 / y0 < 1.5 { (y0 / 1.25, y1 * 1.25) } else { (y0 / 1.05, y1 * 1.05) };
    Some((0.0, x1, y0, y1))
}

fn draw_panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    series: &BTreeMap<Task, Vec<(f64, f64)>>,
) -> std::result::Result<(), String> {
    let Some((x0, x1, y0, y1)) = series_range(series) else {
        area.draw(&Text::new(format!("{title}: no data yet"), (20, 20), ("sans-serif", 18).into_font()))
            .map_err(|e| e.to_string())?;
        return Ok(());
    };
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(32)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
        .map_err(|e| e.to_string())?;
    chart.configure_mesh().x_desc("step").y_desc("loss").draw().map_err(|e| e.to_string())?;
    for (i, (task, pts)) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let pts: Vec<(f64, f64)> = pts.iter().copied().filter(|(_, y)| y.is_finite() && *y > 0.0).collect();
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(task.cli_name())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Per-task EMA (α = 0.1) of the training losses: task → [(step, smoothed loss)].
pub fn smoothed_losses(rows: &[LossRow]) -> BTreeMap<Task, Vec<(f64, f64)>> {
    let mut out: BTreeMap<Task, Vec<(f64, f64)>> = BTreeMap::new();
    let mut ema: BTreeMap<Task, f64> = BTreeMap::new();
    for r in rows {
        let e = ema.entry(r.task).or_insert(r.loss);
        *e = 0.9 * *e + 0.1 * r.loss;
        out.entry(r.task).or_default().push((r.step as f64, *e));
    }
    out
}

/// Writes the two-panel loss plot to `path` (PNG, 1200 × 900).
pub fn plot_losses(path: &Path, losses: &[LossRow], val: &[ValRow]) -> Result<()> {
    let err = |reason: String| TrainError::Plot { path: path.to_path_buf(), reason };
    let train = smoothed_losses(losses);
    let mut v: BTreeMap<Task, Vec<(f64, f64)>> = BTreeMap::new();
    for r in val {
        v.entry(r.task).or_default().push((r.step as f64, r.metric));
    }
    let root = BitMapBackend::new(path, (1200, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let (top, bottom) = root.split_vertically(520);
    draw_panel(&top, "training flow loss per task (EMA 0.1)", &train).map_err(err)?;
    draw_panel(&bottom, "validation flow loss per task (fixed σ and noise)", &v).map_err(err)?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}
