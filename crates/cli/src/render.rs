//! A picture of a motion: a filmstrip of stick-figure poses seen from the side, and the root
//! path with the footprints seen from above, in one PNG.

use std::path::Path;

use anyhow::{anyhow, bail, Result};
use motion::skeleton::KINEMATIC_CHAIN;
use motion::JointMotion;
use plotters::prelude::*;

const PANEL_W: u32 = 200;
const PANEL_H: u32 = 400;
const TOP_W: u32 = 400;

/// Unit horizontal direction (x, z) to look across: the main direction of root travel, or the
/// character's initial facing when it stays on the spot.
fn view_direction(m: &JointMotion) -> (f32, f32) {
    let first = m.poses[0][0];
    let last = m.poses[m.len() - 1][0];
    let (dx, dz) = (last[0] - first[0], last[2] - first[2]);
    let travel = (dx * dx + dz * dz).sqrt();
    if travel > 0.3 {
        return (dx / travel, dz / travel);
    }
    // Facing from the hips and shoulders (left minus right, rotated a quarter turn).
    let p = &m.poses[0];
    let ax = (p[1][0] - p[2][0]) + (p[16][0] - p[17][0]);
    let az = (p[1][2] - p[2][2]) + (p[16][2] - p[17][2]);
    let n = (ax * ax + az * az).sqrt().max(1e-6);
    // forward = up x across = (az, -ax) for Y up.
    (az / n, -ax / n)
}

fn chain_colour(chain: usize) -> RGBColor {
    match chain {
        0 | 3 => RGBColor(200, 60, 50), // right leg, right arm
        1 | 4 => RGBColor(40, 90, 200), // left leg, left arm
        _ => RGBColor(60, 60, 60),      // spine
    }
}

fn to_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e:?}")
}

/// Draws `poses` evenly spaced poses of `m` and its root path into a PNG at `path`.
pub fn filmstrip(m: &JointMotion, poses: usize, title: &str, path: &Path) -> Result<()> {
    if m.is_empty() {
        bail!("the motion has no frames");
    }
    if !(1..=64).contains(&poses) {
        bail!("--poses must be between 1 and 64, got {poses}");
    }
    let n = poses.min(m.len());
    let frames: Vec<usize> = (0..n).map(|i| if n == 1 { 0 } else { i * (m.len() - 1) / (n - 1) }).collect();
    let (fx, fz) = view_direction(m);
    let width = PANEL_W * n as u32 + TOP_W;
    let root = BitMapBackend::new(path, (width, PANEL_H + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(to_err)?;
    let caption = format!("{title}   {} frames, {:.2} s at {} fps", m.len(), m.duration_s(), m.fps);
    root.draw(&Text::new(caption, (10, 8), ("sans-serif", 18).into_font())).map_err(to_err)?;
    let body = root.margin(32, 0, 0, 0);
    let (strip, top) = body.split_horizontally(PANEL_W * n as u32);
    let panels = strip.split_evenly((1, n));

    // Side view: horizontal = position along the view direction, relative to the pose's root.
    let half = 0.9f32;
    let height = 2.1f32;
    for (panel, &t) in panels.iter().zip(&frames) {
        let pose = &m.poses[t];
        let along = |v: [f32; 3]| (v[0] - pose[0][0]) * fx + (v[2] - pose[0][2]) * fz;
        let mut chart = ChartBuilder::on(panel)
            .margin(6)
            .caption(format!("{:.2} s", t as f32 / m.fps), ("sans-serif", 14))
            .build_cartesian_2d(-half..half, -0.1f32..height)
            .map_err(to_err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(vec![(-half, 0.0), (half, 0.0)], RGBColor(150, 150, 150))))
            .map_err(to_err)?;
        for (c, chain) in KINEMATIC_CHAIN.iter().enumerate() {
            let pts: Vec<(f32, f32)> = chain.iter().map(|&j| (along(pose[j]), pose[j][1])).collect();
            chart
                .draw_series(std::iter::once(PathElement::new(pts, chain_colour(c).stroke_width(3))))
                .map_err(to_err)?;
        }
        let head = pose[15];
        chart
            .draw_series(std::iter::once(Circle::new((along(head), head[1]), 6, RGBColor(60, 60, 60).filled())))
            .map_err(to_err)?;
    }

    // Top view of the root path (x right, z up the page), equal axes.
    let xs: Vec<f32> = m.poses.iter().map(|p| p[0][0]).collect();
    let zs: Vec<f32> = m.poses.iter().map(|p| p[0][2]).collect();
    let (x0, x1) = xs.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    let (z0, z1) = zs.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    let span = (x1 - x0).max(z1 - z0).max(1.0) * 0.6;
    let (cx, cz) = ((x0 + x1) / 2.0, (z0 + z1) / 2.0);
    let mut chart = ChartBuilder::on(&top)
        .margin(12)
        .caption("root path and footprints, from above (x, z)", ("sans-serif", 14))
        .x_label_area_size(24)
        .y_label_area_size(36)
        .build_cartesian_2d((cx - span)..(cx + span), (cz - span)..(cz + span))
        .map_err(to_err)?;
    chart.configure_mesh().light_line_style(RGBColor(235, 235, 235)).draw().map_err(to_err)?;
    chart
        .draw_series(LineSeries::new(xs.iter().copied().zip(zs.iter().copied()), RGBColor(60, 60, 60).stroke_width(2)))
        .map_err(to_err)?;
    // Footprints: where a toe is on the floor (below the foot lock's band), a mark in its leg's
    // colour joining consecutive planted frames, so a held foot is a dot and a sliding one a
    // streak.
    let band = motion::footlock::FootLock::default().height;
    for (toe, chain) in [(11usize, 0usize), (10, 1)] {
        let colour = chain_colour(chain).mix(0.55);
        for t in 0..m.len() {
            let a = m.poses[t][toe];
            if a[1] >= band {
                continue;
            }
            let b = if t + 1 < m.len() && m.poses[t + 1][toe][1] < band { m.poses[t + 1][toe] } else { a };
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(a[0], a[2]), (b[0], b[2])],
                    colour.stroke_width(5),
                )))
                .map_err(to_err)?;
            chart.draw_series(std::iter::once(Circle::new((a[0], a[2]), 2, colour.filled()))).map_err(to_err)?;
        }
    }
    for &t in &frames {
        chart
            .draw_series(std::iter::once(Circle::new((xs[t], zs[t]), 3, RGBColor(20, 20, 20).filled())))
            .map_err(to_err)?;
    }
    chart
        .draw_series(std::iter::once(Circle::new((xs[0], zs[0]), 6, RGBColor(40, 160, 60).filled())))
        .map_err(to_err)?;
    let e = m.len() - 1;
    chart
        .draw_series(std::iter::once(Circle::new((xs[e], zs[e]), 6, RGBColor(200, 60, 50).filled())))
        .map_err(to_err)?;
    root.present().map_err(to_err)?;
    Ok(())
}
