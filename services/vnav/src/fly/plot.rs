//! The flight plot of `vnav fly`: the map's occupied cells, the world's obstacles, every
//! planned path, the truth and the VO estimate, north up and east right (SVG, plotters).

use std::path::Path;

use anyhow::Result;
use plotters::prelude::*;
use vnav_planner::{Cell, OccupancyGrid};

use super::flight::{FlightLog, Footprint};

pub fn write_svg(path: &Path, title: &str, log: &FlightLog, obstacles: &[Footprint], map: Option<&OccupancyGrid>, goal: [f64; 2]) -> Result<()> {
    // Extent over everything drawn, as (east, north).
    let mut pts: Vec<[f64; 2]> = log.truth.iter().chain(log.vo.iter()).map(|q| [q.p[1], q.p[0]]).collect();
    pts.extend(log.plans.iter().flatten().map(|w| [w[1], w[0]]));
    pts.extend(obstacles.iter().flat_map(|o| o.outline()).map(|p| [p[1], p[0]]));
    pts.push([goal[1], goal[0]]);
    if let Some(m) = map {
        for c in [m.cell_centre((0, 0)), m.cell_centre((m.width().saturating_sub(1), m.height().saturating_sub(1)))] {
            pts.push([c[1], c[0]]);
        }
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &pts {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    if pts.is_empty() {
        (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
    }
    // Equal scales on both axes.
    let span = (x1 - x0).max(y1 - y0).max(1.0) * 1.08;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let root = SVGBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut ch = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d((cx - span / 2.0)..(cx + span / 2.0), (cy - span / 2.0)..(cy + span / 2.0))?;
    ch.configure_mesh().x_desc("east (m)").y_desc("north (m)").draw()?;
    if let Some(m) = map {
        let r = m.resolution();
        let mut cells = Vec::new();
        for ix in 0..m.width() {
            for iy in 0..m.height() {
                let c = m.cell((ix, iy));
                let colour = match c {
                    Some(Cell::Occupied) => RGBColor(90, 90, 90),
                    Some(Cell::Unknown) => RGBColor(160, 160, 160),
                    Some(Cell::Safety) => RGBColor(225, 225, 225),
                    _ => continue,
                };
                let c0 = m.cell_centre((ix, iy));
                let (n0, e0) = (c0[0] - r / 2.0, c0[1] - r / 2.0);
                cells.push(Rectangle::new([(e0, n0), (e0 + r, n0 + r)], colour.filled()));
            }
        }
        ch.draw_series(cells)?;
    }
    for o in obstacles {
        let outline: Vec<(f64, f64)> = o.outline().iter().map(|p| (p[1], p[0])).collect();
        ch.draw_series(std::iter::once(Polygon::new(outline, RED.mix(0.35).filled())))?;
    }
    for (i, plan) in log.plans.iter().enumerate() {
        let s = ch.draw_series(LineSeries::new(plan.iter().map(|w| (w[1], w[0])), GREEN.stroke_width(2)))?;
        if i == 0 {
            s.label("plan").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], GREEN));
        }
        ch.draw_series(plan.iter().map(|w| Circle::new((w[1], w[0]), 3, GREEN.filled())))?;
    }
    ch.draw_series(LineSeries::new(log.truth.iter().map(|q| (q.p[1], q.p[0])), BLACK.stroke_width(2)))?
        .label("truth")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLACK));
    ch.draw_series(LineSeries::new(log.vo.iter().map(|q| (q.p[1], q.p[0])), BLUE))?
        .label("VO estimate")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLUE));
    ch.draw_series(std::iter::once(Cross::new((goal[1], goal[0]), 8, MAGENTA.stroke_width(2))))?
        .label("goal")
        .legend(|(x, y)| Cross::new((x + 7, y), 5, MAGENTA));
    ch.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}
