//! Behaviour analytics of track files (ground truth or the master's): the occupancy
//! grid (seconds per floor cell per person, and its heat map over the room), activity
//! (speed distribution, moving and still seconds per person per minute), proximity
//! (seconds each pair spends within `radius` metres) and returns to the same place (how
//! often a person enters a cell again after an absence of `return_gap` seconds: the
//! repetitive-behaviour marker of the original work). Every picture has a CSV beside it,
//! and `analytics.json` sums everything up.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

use super::tracks::{by_frame, TrackRow};
use crate::error::{Error, Result};

/// Settings of the analytics.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AnalyticsConfig {
    /// Floor extent `[x, y]` (metres; the origin at a room corner).
    pub room: [f64; 2],
    /// Grid cell side (metres).
    pub cell: f64,
    pub fps: f64,
    /// Moving above this speed (m/s).
    pub moving_speed: f64,
    /// Speeds are displacements over this window (seconds), centred.
    pub speed_window: f64,
    /// Pairs closer than this are together (metres).
    pub radius: f64,
    /// An entry into a cell counts as a visit after this long away (seconds).
    pub return_gap: f64,
}

impl Default for AnalyticsConfig {
    fn default() -> Self {
        AnalyticsConfig {
            room: [6.0, 5.0],
            cell: 0.5,
            fps: 30.0,
            moving_speed: 0.2,
            speed_window: 0.5,
            radius: 1.0,
            return_gap: 10.0,
        }
    }
}

/// Seconds per cell: `cells[iy * nx + ix]`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Grid {
    pub nx: usize,
    pub ny: usize,
    pub cell: f64,
    pub cells: Vec<f64>,
}

impl Grid {
    fn new(cfg: &AnalyticsConfig) -> Grid {
        let nx = (cfg.room[0] / cfg.cell).ceil().max(1.0) as usize;
        let ny = (cfg.room[1] / cfg.cell).ceil().max(1.0) as usize;
        Grid { nx, ny, cell: cfg.cell, cells: vec![0.0; nx * ny] }
    }

    /// The cell of a floor point (clamped into the room).
    pub fn index(&self, x: f64, y: f64) -> usize {
        let ix = ((x / self.cell).floor().max(0.0) as usize).min(self.nx - 1);
        let iy = ((y / self.cell).floor().max(0.0) as usize).min(self.ny - 1);
        iy * self.nx + ix
    }
}

/// The occupancy grids: one per person and their sum.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Occupancy {
    pub total: Grid,
    pub per_person: BTreeMap<u32, Grid>,
}

/// Seconds per cell per person.
pub fn occupancy(rows: &[TrackRow], cfg: &AnalyticsConfig) -> Occupancy {
    let dt = 1.0 / cfg.fps;
    let mut total = Grid::new(cfg);
    let mut per_person: BTreeMap<u32, Grid> = BTreeMap::new();
    for r in rows {
        let i = total.index(r.x, r.y);
        total.cells[i] += dt;
        per_person.entry(r.id).or_insert_with(|| Grid::new(cfg)).cells[i] += dt;
    }
    Occupancy { total, per_person }
}

/// Normalised L1 distance of two grids of one shape: `sum |a - b| / sum b` (`b` the
/// reference; 0 = the same time in every cell).
pub fn grid_l1(a: &Grid, b: &Grid) -> f64 {
    let den: f64 = b.cells.iter().sum();
    let num: f64 = a.cells.iter().zip(&b.cells).map(|(x, y)| (x - y).abs()).sum();
    if den > 0.0 {
        num / den
    } else {
        num
    }
}

/// Speeds (m/s) of one person's rows (sorted by frame), from the displacement over a
/// centred window; gaps are not bridged.
fn speeds(rows: &[&TrackRow], cfg: &AnalyticsConfig) -> Vec<(usize, f64)> {
    let half = ((cfg.speed_window * cfg.fps / 2.0).round() as usize).max(1);
    let mut out = Vec::with_capacity(rows.len());
    for i in 0..rows.len() {
        let a = rows[i.saturating_sub(half)];
        let b = rows[(i + half).min(rows.len() - 1)];
        let df = b.frame.saturating_sub(a.frame);
        let s = if df > 0 && df <= 4 * half {
            ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt() * cfg.fps / df as f64
        } else {
            0.0
        };
        out.push((rows[i].frame, s));
    }
    out
}

/// Activity of one person.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Activity {
    pub id: u32,
    /// Seconds in each speed bin of `SPEED_BIN` m/s (the last bin takes the rest).
    pub speed_hist: Vec<f64>,
    /// (moving seconds, still seconds) per minute of the session.
    pub minutes: Vec<(f64, f64)>,
    pub mean_speed: f64,
    pub moving_fraction: f64,
}

pub const SPEED_BIN: f64 = 0.1;
pub const SPEED_BINS: usize = 16;

/// Activity per person.
pub fn activity(rows: &[TrackRow], cfg: &AnalyticsConfig) -> Vec<Activity> {
    let dt = 1.0 / cfg.fps;
    let mut per: BTreeMap<u32, Vec<&TrackRow>> = BTreeMap::new();
    for r in rows {
        per.entry(r.id).or_default().push(r);
    }
    let last_frame = rows.iter().map(|r| r.frame).max().unwrap_or(0);
    let n_min = ((last_frame as f64 / cfg.fps / 60.0).ceil() as usize).max(1);
    per.into_iter()
        .map(|(id, mut rs)| {
            rs.sort_by_key(|r| r.frame);
            let sp = speeds(&rs, cfg);
            let mut hist = vec![0.0; SPEED_BINS];
            let mut minutes = vec![(0.0, 0.0); n_min];
            let mut sum = 0.0;
            for &(f, s) in &sp {
                hist[((s / SPEED_BIN) as usize).min(SPEED_BINS - 1)] += dt;
                let m = ((((f - 1) as f64) / cfg.fps / 60.0) as usize).min(n_min - 1);
                if s > cfg.moving_speed {
                    minutes[m].0 += dt;
                } else {
                    minutes[m].1 += dt;
                }
                sum += s;
            }
            let n = sp.len().max(1) as f64;
            let moving: f64 = minutes.iter().map(|m| m.0).sum();
            let all: f64 = minutes.iter().map(|m| m.0 + m.1).sum();
            Activity {
                id,
                speed_hist: hist,
                minutes,
                mean_speed: sum / n,
                moving_fraction: if all > 0.0 { moving / all } else { 0.0 },
            }
        })
        .collect()
}

/// Seconds each pair (ids in order) spends within `radius`: `(ids, matrix)`.
pub fn proximity(rows: &[TrackRow], cfg: &AnalyticsConfig) -> (Vec<u32>, Vec<Vec<f64>>) {
    let mut ids: Vec<u32> = rows.iter().map(|r| r.id).collect();
    ids.sort_unstable();
    ids.dedup();
    let pos: BTreeMap<u32, usize> = ids.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let mut m = vec![vec![0.0; ids.len()]; ids.len()];
    for frame in by_frame(rows) {
        for (i, a) in frame.iter().enumerate() {
            for b in &frame[i + 1..] {
                if ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt() <= cfg.radius {
                    let (p, q) = (pos[&a.id], pos[&b.id]);
                    m[p][q] += 1.0 / cfg.fps;
                    m[q][p] += 1.0 / cfg.fps;
                }
            }
        }
    }
    (ids, m)
}

/// Visits of one person to one cell.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Visits {
    pub id: u32,
    pub cell: usize,
    pub visits: usize,
    /// Visits after the first.
    pub returns: usize,
    pub seconds: f64,
}

/// Visits per person per cell (cells never visited left out), by id then cell.
pub fn returns(rows: &[TrackRow], cfg: &AnalyticsConfig) -> Vec<Visits> {
    let grid = Grid::new(cfg);
    let gap = (cfg.return_gap * cfg.fps).round() as usize;
    let mut per: BTreeMap<u32, Vec<&TrackRow>> = BTreeMap::new();
    for r in rows {
        per.entry(r.id).or_default().push(r);
    }
    let mut out = Vec::new();
    for (id, mut rs) in per {
        rs.sort_by_key(|r| r.frame);
        // cell -> (last frame seen, visits, frames)
        let mut cells: BTreeMap<usize, (usize, usize, usize)> = BTreeMap::new();
        for r in rs {
            let c = grid.index(r.x, r.y);
            let e = cells.entry(c).or_insert((0, 0, 0));
            if e.1 == 0 || r.frame.saturating_sub(e.0) > gap {
                e.1 += 1;
            }
            e.0 = r.frame;
            e.2 += 1;
        }
        for (cell, (_, v, n)) in cells {
            out.push(Visits { id, cell, visits: v, returns: v.saturating_sub(1), seconds: n as f64 / cfg.fps });
        }
    }
    out
}

/// What `write_all` produced, for the JSON summary and the CLI.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AnalyticsSummary {
    pub config: AnalyticsConfig,
    pub people: Vec<u32>,
    pub seconds_tracked: BTreeMap<u32, f64>,
    pub mean_speed: BTreeMap<u32, f64>,
    pub moving_fraction: BTreeMap<u32, f64>,
    /// Returns summed over the cells, per person.
    pub returns: BTreeMap<u32, usize>,
    /// Pairs `[a, b, seconds]` within the radius.
    pub proximity: Vec<(u32, u32, f64)>,
    /// Occupancy L1 against the ground truth's grid, when one was given.
    pub occupancy_l1_vs_gt: Option<f64>,
    pub files: Vec<String>,
}

fn font_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let mut paths: Vec<String> = std::env::var("COVTRACK_FONT").into_iter().collect();
        paths.extend(
            [
                "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/TTF/DejaVuSans.ttf",
                "/usr/share/fonts/dejavu/DejaVuSans.ttf",
                "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
            ]
            .map(String::from),
        );
        paths.into_iter().any(|p| {
            std::fs::read(&p).is_ok_and(|bytes| {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok()
            })
        })
    })
}

fn perr<E: std::fmt::Display>(p: &Path) -> impl Fn(E) -> Error + '_ {
    move |e| Error::file(p, None, format!("plot: {e}"))
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

fn save_png(path: &Path, w: u32, h: u32, buf: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| Error::file(path, None, "plot buffer size"))?;
    img.save(path).map_err(|e| Error::file(path, None, format!("cannot write PNG: {e}")))
}

/// A white-yellow-red-black colour for `t` in 0..1.
fn heat(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let (r, g, b) = if t < 0.33 {
        let s = t / 0.33;
        (255.0, 255.0, 255.0 * (1.0 - s))
    } else if t < 0.66 {
        let s = (t - 0.33) / 0.33;
        (255.0, 255.0 * (1.0 - s), 0.0)
    } else {
        let s = (t - 0.66) / 0.34;
        (255.0 * (1.0 - 0.6 * s), 0.0, 0.0)
    };
    RGBColor(r as u8, g as u8, b as u8)
}

/// Heat maps of the grids side by side (titles above when a font is found).
fn plot_grids(path: &Path, grids: &[(String, &Grid)], room: [f64; 2]) -> Result<()> {
    let text = font_available();
    let pw = 300u32;
    let ph = (pw as f64 * room[1] / room[0]).round() as u32 + 40;
    let (w, h) = (pw * grids.len() as u32, ph);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(perr(path))?;
        for (area, (title, g)) in root.split_evenly((1, grids.len())).iter().zip(grids) {
            let max = g.cells.iter().cloned().fold(0.0, f64::max).max(1e-9);
            let mut b = ChartBuilder::on(area);
            b.margin(8);
            if text {
                b.caption(format!("{title} (max {max:.0} s)"), ("sans-serif", 14));
            }
            let mut chart = b.build_cartesian_2d(0.0..room[0], 0.0..room[1]).map_err(perr(path))?;
            chart
                .draw_series((0..g.ny).flat_map(|iy| {
                    (0..g.nx).map(move |ix| {
                        let v = g.cells[iy * g.nx + ix] / max;
                        let (x0, y0) = (ix as f64 * g.cell, iy as f64 * g.cell);
                        Rectangle::new([(x0, y0), (x0 + g.cell, y0 + g.cell)], heat(v).filled())
                    })
                }))
                .map_err(perr(path))?;
            chart
                .draw_series(std::iter::once(Rectangle::new([(0.0, 0.0), (room[0], room[1])], BLACK.stroke_width(1))))
                .map_err(perr(path))?;
        }
        root.present().map_err(perr(path))?;
    }
    save_png(path, w, h, buf)
}

fn plot_activity(path: &Path, acts: &[Activity]) -> Result<()> {
    let text = font_available();
    let (w, h) = (900u32, 360u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(perr(path))?;
        let areas = root.split_evenly((1, 2));
        let ymax = acts.iter().flat_map(|a| a.speed_hist.iter().cloned()).fold(1.0, f64::max);
        let mut b = ChartBuilder::on(&areas[0]);
        b.margin(10);
        if text {
            b.caption("speed distribution (s per 0.1 m/s)", ("sans-serif", 14))
                .x_label_area_size(30)
                .y_label_area_size(40);
        }
        let mut c = b.build_cartesian_2d(0.0..SPEED_BIN * SPEED_BINS as f64, 0.0..ymax * 1.05).map_err(perr(path))?;
        if text {
            c.configure_mesh().x_desc("m/s").draw().map_err(perr(path))?;
        }
        for (k, a) in acts.iter().enumerate() {
            let col = Palette99::pick(k).to_rgba();
            c.draw_series(LineSeries::new(
                a.speed_hist.iter().enumerate().map(|(i, &v)| ((i as f64 + 0.5) * SPEED_BIN, v)),
                col.stroke_width(2),
            ))
            .map_err(perr(path))?;
        }
        let nm = acts.iter().map(|a| a.minutes.len()).max().unwrap_or(1);
        let mut b = ChartBuilder::on(&areas[1]);
        b.margin(10);
        if text {
            b.caption("moving fraction per minute", ("sans-serif", 14)).x_label_area_size(30).y_label_area_size(40);
        }
        let mut c = b.build_cartesian_2d(0.0..nm as f64, 0.0..1.05).map_err(perr(path))?;
        if text {
            c.configure_mesh().x_desc("minute").draw().map_err(perr(path))?;
        }
        for (k, a) in acts.iter().enumerate() {
            let col = Palette99::pick(k).to_rgba();
            let pts: Vec<(f64, f64)> = a
                .minutes
                .iter()
                .enumerate()
                .map(|(i, m)| (i as f64 + 0.5, if m.0 + m.1 > 0.0 { m.0 / (m.0 + m.1) } else { 0.0 }))
                .collect();
            c.draw_series(LineSeries::new(pts.clone(), col.stroke_width(2))).map_err(perr(path))?;
            c.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, col.filled()))).map_err(perr(path))?;
        }
        root.present().map_err(perr(path))?;
    }
    save_png(path, w, h, buf)
}

fn plot_matrix(path: &Path, ids: &[u32], m: &[Vec<f64>]) -> Result<()> {
    let text = font_available();
    let n = ids.len().max(1);
    let side = 60 * n as u32 + 60;
    let mut buf = vec![0u8; (side * side * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (side, side)).into_drawing_area();
        root.fill(&WHITE).map_err(perr(path))?;
        let max = m.iter().flatten().cloned().fold(1e-9, f64::max);
        let mut b = ChartBuilder::on(&root);
        b.margin(10);
        if text {
            b.caption("seconds within radius", ("sans-serif", 14));
        }
        let mut c = b.build_cartesian_2d(0.0..n as f64, 0.0..n as f64).map_err(perr(path))?;
        for (i, mi) in m.iter().enumerate() {
            for (j, &v) in mi.iter().enumerate() {
                let (x, y) = (j as f64, (n - 1 - i) as f64);
                c.draw_series(std::iter::once(Rectangle::new([(x, y), (x + 1.0, y + 1.0)], heat(v / max).filled())))
                    .map_err(perr(path))?;
                if text {
                    c.draw_series(std::iter::once(Text::new(
                        format!("{v:.0}"),
                        (x + 0.3, y + 0.6),
                        ("sans-serif", 13),
                    )))
                    .map_err(perr(path))?;
                }
            }
        }
        root.present().map_err(perr(path))?;
    }
    save_png(path, side, side, buf)
}

fn grid_csv(occ: &Occupancy) -> String {
    let mut s = String::from("id,ix,iy,x0,y0,seconds\n");
    let mut put = |id: &str, g: &Grid| {
        for iy in 0..g.ny {
            for ix in 0..g.nx {
                let v = g.cells[iy * g.nx + ix];
                s.push_str(&format!("{id},{ix},{iy},{:.3},{:.3},{v:.4}\n", ix as f64 * g.cell, iy as f64 * g.cell));
            }
        }
    };
    put("all", &occ.total);
    for (id, g) in &occ.per_person {
        put(&id.to_string(), g);
    }
    s
}

/// Computes everything and writes it into `out` (created): `occupancy.png|csv`,
/// `activity.png`, `activity_minutes.csv`, `speed_hist.csv`, `proximity.png|csv`,
/// `returns.csv|json`, `analytics.json`. With `gt`, the occupancy L1 against it too and
/// `occupancy_gt.png`.
pub fn write_all(
    rows: &[TrackRow],
    gt: Option<&[TrackRow]>,
    cfg: &AnalyticsConfig,
    out: &Path,
) -> Result<AnalyticsSummary> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let mut files = Vec::new();
    let mut note = |f: &str| files.push(f.to_string());
    let occ = occupancy(rows, cfg);
    let mut panels: Vec<(String, &Grid)> = vec![("all".to_string(), &occ.total)];
    panels.extend(occ.per_person.iter().map(|(id, g)| (format!("person {id}"), g)));
    plot_grids(&out.join("occupancy.png"), &panels, cfg.room)?;
    write(&out.join("occupancy.csv"), &grid_csv(&occ))?;
    note("occupancy.png");
    note("occupancy.csv");
    let l1 = match gt {
        Some(g) => {
            let go = occupancy(g, cfg);
            plot_grids(
                &out.join("occupancy_gt.png"),
                &[("ground truth".to_string(), &go.total), ("tracks".to_string(), &occ.total)],
                cfg.room,
            )?;
            write(&out.join("occupancy_gt.csv"), &grid_csv(&go))?;
            note("occupancy_gt.png");
            note("occupancy_gt.csv");
            Some(grid_l1(&occ.total, &go.total))
        }
        None => None,
    };
    let acts = activity(rows, cfg);
    plot_activity(&out.join("activity.png"), &acts)?;
    let mut s = String::from("id,minute,moving_s,still_s\n");
    let mut h = String::from("id,speed_lo,speed_hi,seconds\n");
    for a in &acts {
        for (m, (mv, st)) in a.minutes.iter().enumerate() {
            s.push_str(&format!("{},{},{:.3},{:.3}\n", a.id, m + 1, mv, st));
        }
        for (i, v) in a.speed_hist.iter().enumerate() {
            h.push_str(&format!("{},{:.1},{:.1},{:.3}\n", a.id, i as f64 * SPEED_BIN, (i + 1) as f64 * SPEED_BIN, v));
        }
    }
    write(&out.join("activity_minutes.csv"), &s)?;
    write(&out.join("speed_hist.csv"), &h)?;
    note("activity.png");
    note("activity_minutes.csv");
    note("speed_hist.csv");
    let (ids, m) = proximity(rows, cfg);
    plot_matrix(&out.join("proximity.png"), &ids, &m)?;
    let mut s = format!("id,{}\n", ids.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(","));
    for (i, id) in ids.iter().enumerate() {
        s.push_str(&format!("{id},{}\n", m[i].iter().map(|v| format!("{v:.3}")).collect::<Vec<_>>().join(",")));
    }
    write(&out.join("proximity.csv"), &s)?;
    note("proximity.png");
    note("proximity.csv");
    let vis = returns(rows, cfg);
    let grid = Grid::new(cfg);
    let mut s = String::from("id,ix,iy,visits,returns,seconds\n");
    for v in &vis {
        s.push_str(&format!(
            "{},{},{},{},{},{:.3}\n",
            v.id,
            v.cell % grid.nx,
            v.cell / grid.nx,
            v.visits,
            v.returns,
            v.seconds
        ));
    }
    write(&out.join("returns.csv"), &s)?;
    write(&out.join("returns.json"), &(serde_json::to_string_pretty(&vis)? + "\n"))?;
    note("returns.csv");
    note("returns.json");
    let mut proximity_pairs = Vec::new();
    for i in 0..ids.len() {
        for j in i + 1..ids.len() {
            proximity_pairs.push((ids[i], ids[j], m[i][j]));
        }
    }
    let mut ret: BTreeMap<u32, usize> = BTreeMap::new();
    for v in &vis {
        *ret.entry(v.id).or_default() += v.returns;
    }
    note("analytics.json");
    let summary = AnalyticsSummary {
        config: cfg.clone(),
        people: occ.per_person.keys().copied().collect(),
        seconds_tracked: occ.per_person.iter().map(|(id, g)| (*id, g.cells.iter().sum())).collect(),
        mean_speed: acts.iter().map(|a| (a.id, a.mean_speed)).collect(),
        moving_fraction: acts.iter().map(|a| (a.id, a.moving_fraction)).collect(),
        returns: ret,
        proximity: proximity_pairs,
        occupancy_l1_vs_gt: l1,
        files,
    };
    write(&out.join("analytics.json"), &(serde_json::to_string_pretty(&summary)? + "\n"))?;
    Ok(summary)
}

/// Reads the room's floor `[x, y]` and the fps from a lab recording's `world.json`.
pub fn room_of(world_json: &Path) -> Result<([f64; 2], f64)> {
    let text = std::fs::read_to_string(world_json).map_err(|e| Error::io(world_json, e))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::file(world_json, Some(e.line()), format!("not JSON: {e}")))?;
    let s = &v["settings"];
    let room = s["room"].as_array().filter(|a| a.len() >= 2).and_then(|a| Some([a[0].as_f64()?, a[1].as_f64()?]));
    let room = room.ok_or_else(|| Error::file(world_json, None, "no settings.room [x, y, z]"))?;
    Ok((room, s["fps"].as_f64().unwrap_or(30.0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(frame: usize, id: u32, x: f64, y: f64) -> TrackRow {
        TrackRow { frame, id, x, y, z: 0.5, height: 1.0 }
    }

    #[test]
    fn occupancy_proximity_and_returns_of_a_known_walk() {
        let cfg = AnalyticsConfig { fps: 1.0, return_gap: 2.0, ..Default::default() };
        // person 1 stays in cell (0,0) for 3 s, leaves for 3 s, comes back for 1 s;
        // person 2 stands 0.5 m away the whole time
        let xs = [0.1, 0.1, 0.1, 2.0, 2.0, 2.0, 0.1];
        let mut rows: Vec<TrackRow> = xs.iter().enumerate().map(|(i, &x)| row(i + 1, 1, x, 0.1)).collect();
        rows.extend((1..=7).map(|f| row(f, 2, 0.1, 0.6)));
        let occ = occupancy(&rows, &cfg);
        assert_eq!(occ.per_person[&1].cells[0], 4.0);
        assert_eq!(occ.total.cells.iter().sum::<f64>(), 14.0);
        assert_eq!(grid_l1(&occ.total, &occ.total), 0.0);
        let (_, m) = proximity(&rows, &cfg);
        assert_eq!(m[0][1], 4.0);
        let v = returns(&rows, &cfg);
        let home = v.iter().find(|v| v.id == 1 && v.cell == 0).unwrap();
        assert_eq!((home.visits, home.returns), (2, 1));
        let a = activity(&rows, &cfg);
        assert!(a[1].mean_speed < 1e-12 && a[1].moving_fraction == 0.0);
        assert!(a[0].moving_fraction > 0.0);
    }
}
