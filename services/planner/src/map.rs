//! Occupancy grid in the ROS map_server layout (YAML + PGM), with the free,
//! occupied and safety-boundary cells of Fig. 5.1.
//!
//! Axes: the map's x axis is **north** and its y axis is **east** (world NED);
//! the map has no z. ROS puts image row 0 at the *top*,
//! i.e. at the largest map y, so image row `r` is grid row `iy = height-1-r`
//! and image column `c` is grid column `ix = c`. Viewed as a picture the PGM
//! therefore shows north to the right and east upwards.
//!
//! Cells are `[ix, ix+1) × [iy, iy+1)` in grid units; a world point
//! `(north, east)` is at grid coordinates `((north-origin_x)/res, (east-origin_y)/res)`.

use std::io::Cursor;
use std::path::{Path as FsPath, PathBuf};

use serde::{Deserialize, Serialize};

use crate::PlanError;

/// What one cell of the grid is (Fig. 5.1: white, black, gray).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Cell {
    Free,
    Occupied,
    /// Between the ROS thresholds. Planned around like an obstacle: a drone
    /// should not fly where nobody looked.
    Unknown,
    /// Within the safety distance of an occupied or unknown cell (Sec. 5.1.1).
    Safety,
}

/// A cell index `(ix, iy)`: `ix` along map x (north), `iy` along map y (east).
pub type CellIndex = (usize, usize);

#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("cannot read map file {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("bad map YAML: {0}")]
    Yaml(String),
    #[error("bad map image (PGM): {0}")]
    Image(String),
    #[error("map image header says {width}x{height} ({expected_bytes} bytes of pixels) but {actual_bytes} bytes follow")]
    SizeMismatch { width: usize, height: usize, expected_bytes: usize, actual_bytes: usize },
    #[error("invalid map parameter: {0}")]
    Invalid(String),
}

/// The ROS map_server YAML (`image`, `resolution`, `origin`, `negate`,
/// `occupied_thresh`, `free_thresh`, `mode`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapMetadata {
    pub image: String,
    pub resolution: f64,
    /// `[x, y, yaw]` of the lower-left pixel; only yaw = 0 is supported.
    pub origin: [f64; 3],
    #[serde(default, deserialize_with = "de_negate")]
    pub negate: i64,
    #[serde(default = "default_occupied_thresh")]
    pub occupied_thresh: f64,
    #[serde(default = "default_free_thresh")]
    pub free_thresh: f64,
    /// `trinary` (default) or `scale` (classified with the same thresholds);
    /// `raw` is rejected.
    #[serde(default)]
    pub mode: Option<String>,
}

fn default_occupied_thresh() -> f64 {
    0.65
}
fn default_free_thresh() -> f64 {
    0.196
}

fn de_negate<'de, D: serde::Deserializer<'de>>(d: D) -> Result<i64, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum IntOrBool {
        I(i64),
        B(bool),
    }
    Ok(match IntOrBool::deserialize(d)? {
        IntOrBool::I(i) => i,
        IntOrBool::B(b) => b as i64,
    })
}

/// Default safety distance around obstacles (Sec. 5.1.1: 1 m).
pub const DEFAULT_SAFETY_DISTANCE_M: f64 = 1.0;

#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    width: usize,
    height: usize,
    resolution: f64,
    origin: [f64; 2],
    safety_distance: f64,
    /// Classification from the map (Free / Occupied / Unknown), row-major by `iy`.
    base: Vec<Cell>,
    /// `base` with the safety boundary added.
    cells: Vec<Cell>,
}

impl OccupancyGrid {
    /// An all-free grid. `origin` is the world `(north, east)` of cell (0,0)'s corner.
    pub fn new(
        width: usize,
        height: usize,
        resolution: f64,
        origin: [f64; 2],
        safety_distance: f64,
    ) -> Result<Self, MapError> {
        if width == 0 || height == 0 {
            return Err(MapError::Invalid("map must have at least one cell".into()));
        }
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(MapError::Invalid(format!("resolution must be > 0, got {resolution}")));
        }
        if !(safety_distance.is_finite() && safety_distance >= 0.0) {
            return Err(MapError::Invalid(format!("safety distance must be >= 0, got {safety_distance}")));
        }
        if !(origin[0].is_finite() && origin[1].is_finite()) {
            return Err(MapError::Invalid("origin must be finite".into()));
        }
        let n = width * height;
        Ok(Self {
            width,
            height,
            resolution,
            origin,
            safety_distance,
            base: vec![Cell::Free; n],
            cells: vec![Cell::Free; n],
        })
    }

    /// Grid from a text picture, for tests and benchmarks: `#` occupied,
    /// `?` unknown, anything else free. The first line is the top (largest
    /// map y = east), like the PGM.
    pub fn from_ascii(text: &str, resolution: f64, safety_distance: f64) -> Result<Self, MapError> {
        let rows: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
        let height = rows.len();
        let width = rows.first().map_or(0, |r| r.chars().count());
        if rows.iter().any(|r| r.chars().count() != width) {
            return Err(MapError::Invalid("ragged ASCII map".into()));
        }
        let mut g = Self::new(width, height, resolution, [0.0, 0.0], safety_distance)?;
        for (r, row) in rows.iter().enumerate() {
            let iy = height - 1 - r;
            for (ix, ch) in row.chars().enumerate() {
                g.base[iy * width + ix] = match ch {
                    '#' => Cell::Occupied,
                    '?' => Cell::Unknown,
                    _ => Cell::Free,
                };
            }
        }
        g.inflate();
        Ok(g)
    }

    /// Parse the YAML text and the PGM bytes it names (already read).
    pub fn from_yaml_and_pgm(yaml: &str, pgm: &[u8], safety_distance: f64) -> Result<Self, MapError> {
        let meta = parse_yaml(yaml)?;
        Self::from_metadata_and_pgm(&meta, pgm, safety_distance)
    }

    pub fn from_metadata_and_pgm(meta: &MapMetadata, pgm: &[u8], safety_distance: f64) -> Result<Self, MapError> {
        validate_metadata(meta)?;
        check_pgm_size(pgm)?;
        let img = image::ImageReader::with_format(Cursor::new(pgm), image::ImageFormat::Pnm)
            .decode()
            .map_err(|e| MapError::Image(e.to_string()))?
            .to_luma8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let mut g = Self::new(w, h, meta.resolution, [meta.origin[0], meta.origin[1]], safety_distance)?;
        for (c, r, px) in img.enumerate_pixels() {
            let v = px.0[0] as f64;
            // ROS map_server trinary: occupancy probability from the pixel.
            let p = if meta.negate != 0 { v / 255.0 } else { (255.0 - v) / 255.0 };
            let cell = if p > meta.occupied_thresh {
                Cell::Occupied
            } else if p < meta.free_thresh {
                Cell::Free
            } else {
                Cell::Unknown
            };
            let iy = h - 1 - r as usize;
            g.base[iy * w + c as usize] = cell;
        }
        g.inflate();
        Ok(g)
    }

    /// Read `yaml_path` and the image it names (relative to the YAML's folder).
    pub fn load(yaml_path: impl AsRef<FsPath>, safety_distance: f64) -> Result<Self, MapError> {
        let yaml_path = yaml_path.as_ref();
        let yaml = std::fs::read_to_string(yaml_path)
            .map_err(|source| MapError::Io { path: yaml_path.to_path_buf(), source })?;
        let meta = parse_yaml(&yaml)?;
        let img_path = {
            let p = PathBuf::from(&meta.image);
            if p.is_absolute() { p } else { yaml_path.parent().unwrap_or(FsPath::new(".")).join(p) }
        };
        let pgm = std::fs::read(&img_path).map_err(|source| MapError::Io { path: img_path.clone(), source })?;
        Self::from_metadata_and_pgm(&meta, &pgm, safety_distance)
    }

    /// Write the map back: `(yaml, pgm_bytes)`. Occupied = 0, free = 254,
    /// unknown = 205 (map_saver's values); safety cells are derived, so they
    /// are written as free.
    pub fn to_pgm_yaml(&self, image_name: &str) -> Result<(String, Vec<u8>), MapError> {
        let mut img = image::GrayImage::new(self.width as u32, self.height as u32);
        for iy in 0..self.height {
            for ix in 0..self.width {
                let v = match self.base[iy * self.width + ix] {
                    Cell::Occupied => 0u8,
                    Cell::Unknown => 205,
                    Cell::Free | Cell::Safety => 254,
                };
                img.put_pixel(ix as u32, (self.height - 1 - iy) as u32, image::Luma([v]));
            }
        }
        let mut pgm = Vec::new();
        image::DynamicImage::ImageLuma8(img)
            .write_to(&mut Cursor::new(&mut pgm), image::ImageFormat::Pnm)
            .map_err(|e| MapError::Image(e.to_string()))?;
        let meta = MapMetadata {
            image: image_name.to_string(),
            resolution: self.resolution,
            origin: [self.origin[0], self.origin[1], 0.0],
            negate: 0,
            occupied_thresh: default_occupied_thresh(),
            free_thresh: default_free_thresh(),
            mode: Some("trinary".into()),
        };
        let yaml = serde_yaml_ng::to_string(&meta).map_err(|e| MapError::Yaml(e.to_string()))?;
        Ok((yaml, pgm))
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn resolution(&self) -> f64 {
        self.resolution
    }
    /// World `(north, east)` of the lower-left corner of cell (0, 0).
    pub fn origin(&self) -> [f64; 2] {
        self.origin
    }
    pub fn safety_distance(&self) -> f64 {
        self.safety_distance
    }

    /// The cell with the safety boundary applied; `None` outside the map.
    pub fn cell(&self, c: CellIndex) -> Option<Cell> {
        (c.0 < self.width && c.1 < self.height).then(|| self.cells[c.1 * self.width + c.0])
    }

    /// The cell as the map file has it (no safety boundary).
    pub fn base_cell(&self, c: CellIndex) -> Option<Cell> {
        (c.0 < self.width && c.1 < self.height).then(|| self.base[c.1 * self.width + c.0])
    }

    /// Whether a mission may start or end at `p` (north, east): inside the map and on a free
    /// cell, the safety boundary of Sec. 5.1.1 applied (a point within the safety distance of
    /// an obstacle is as unflyable as the obstacle). `which` names the point in the error.
    pub fn check_point(&self, which: &'static str, p: [f64; 2]) -> Result<(), PlanError> {
        let (x, y) = (p[0], p[1]);
        if !(x.is_finite() && y.is_finite()) {
            return Err(PlanError::NotANumber { which, x, y });
        }
        let Some(c) = self.world_to_cell(p) else {
            let (o, r) = (self.origin, self.resolution);
            let extent = [o[0], o[0] + self.width as f64 * r, o[1], o[1] + self.height as f64 * r];
            return Err(PlanError::OutsideMap { which, x, y, extent });
        };
        match self.cell(c).unwrap_or(Cell::Occupied) {
            Cell::Free => Ok(()),
            cell => Err(PlanError::Blocked { which, x, y, cell, safety_m: self.safety_distance }),
        }
    }

    /// Only free cells may be flown through.
    #[inline]
    pub fn is_free(&self, ix: i64, iy: i64) -> bool {
        ix >= 0
            && iy >= 0
            && (ix as usize) < self.width
            && (iy as usize) < self.height
            && self.cells[iy as usize * self.width + ix as usize] == Cell::Free
    }

    /// World `(north, east)` → grid coordinates (cells, fractional).
    pub fn world_to_grid(&self, p: [f64; 2]) -> [f64; 2] {
        [(p[0] - self.origin[0]) / self.resolution, (p[1] - self.origin[1]) / self.resolution]
    }

    pub fn grid_to_world(&self, g: [f64; 2]) -> [f64; 2] {
        [g[0] * self.resolution + self.origin[0], g[1] * self.resolution + self.origin[1]]
    }

    /// The cell holding world point `(north, east)`, `None` outside the map.
    pub fn world_to_cell(&self, p: [f64; 2]) -> Option<CellIndex> {
        let g = self.world_to_grid(p);
        if !(g[0].is_finite() && g[1].is_finite()) || g[0] < 0.0 || g[1] < 0.0 {
            return None;
        }
        let (ix, iy) = (g[0].floor() as usize, g[1].floor() as usize);
        (ix < self.width && iy < self.height).then_some((ix, iy))
    }

    /// World `(north, east)` of a cell's centre.
    pub fn cell_centre(&self, c: CellIndex) -> [f64; 2] {
        self.grid_to_world([c.0 as f64 + 0.5, c.1 as f64 + 0.5])
    }

    /// Mark cells occupied (e.g. from detected obstacles) and redo the safety
    /// boundary. Cells outside the map are ignored; returns how many changed.
    pub fn add_occupied_cells(&mut self, cells: &[CellIndex]) -> usize {
        let mut changed = 0;
        for &(ix, iy) in cells {
            if ix < self.width && iy < self.height && self.base[iy * self.width + ix] != Cell::Occupied {
                self.base[iy * self.width + ix] = Cell::Occupied;
                changed += 1;
            }
        }
        if changed > 0 {
            self.inflate();
        }
        changed
    }

    /// World points `(north, east)` made occupied (their cells).
    pub fn add_occupied_points(&mut self, points: &[[f64; 2]]) -> usize {
        let cells: Vec<CellIndex> = points.iter().filter_map(|p| self.world_to_cell(*p)).collect();
        self.add_occupied_cells(&cells)
    }

    /// Change the safety distance (metres) and redo the boundary.
    pub fn set_safety_distance(&mut self, d: f64) -> Result<(), MapError> {
        if !(d.is_finite() && d >= 0.0) {
            return Err(MapError::Invalid(format!("safety distance must be >= 0, got {d}")));
        }
        self.safety_distance = d;
        self.inflate();
        Ok(())
    }

    /// Safety boundary (Sec. 5.1.1): a free cell becomes `Safety` when the
    /// closest distance between its square and an occupied/unknown cell's
    /// square is below the safety distance. Any point of a free cell is then
    /// at least the safety distance from every obstacle. With 1 m cells and
    /// 1 m safety that is the 8-neighbour ring of Fig. 5.1.
    fn inflate(&mut self) {
        self.cells.clone_from(&self.base);
        let d = self.safety_distance / self.resolution; // in cells
        if d <= 0.0 {
            return;
        }
        let k = d.ceil() as i64 + 1;
        let mut offsets = Vec::new();
        for dy in -k..=k {
            for dx in -k..=k {
                let gx = (dx.abs() - 1).max(0) as f64;
                let gy = (dy.abs() - 1).max(0) as f64;
                if (gx * gx + gy * gy).sqrt() < d - 1e-9 {
                    offsets.push((dx, dy));
                }
            }
        }
        let (w, h) = (self.width as i64, self.height as i64);
        for iy in 0..h {
            for ix in 0..w {
                if matches!(self.base[(iy * w + ix) as usize], Cell::Occupied | Cell::Unknown) {
                    for &(dx, dy) in &offsets {
                        let (x, y) = (ix + dx, iy + dy);
                        if x >= 0 && y >= 0 && x < w && y < h {
                            let c = &mut self.cells[(y * w + x) as usize];
                            if *c == Cell::Free {
                                *c = Cell::Safety;
                            }
                        }
                    }
                }
            }
        }
    }

    /// Feasibility of a straight segment between two points in grid
    /// coordinates: every cell whose closed square the segment touches
    /// (supercover: both side cells when it passes exactly through a corner,
    /// both rows/columns when it runs along a grid line) must be free.
    pub fn segment_clear_grid(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        if !(a[0].is_finite() && a[1].is_finite() && b[0].is_finite() && b[1].is_finite()) {
            return false;
        }
        const E: f64 = 1e-7;
        let on_line = |v: f64| (v - v.round()).abs() < 1e-12;
        if (a[1] - b[1]).abs() < 1e-12 && on_line(a[1]) {
            return self.walk([a[0], a[1] - E], [b[0], b[1] - E]) && self.walk([a[0], a[1] + E], [b[0], b[1] + E]);
        }
        if (a[0] - b[0]).abs() < 1e-12 && on_line(a[0]) {
            return self.walk([a[0] - E, a[1]], [b[0] - E, b[1]]) && self.walk([a[0] + E, a[1]], [b[0] + E, b[1]]);
        }
        self.walk(a, b)
    }

    /// World-coordinate version of [`Self::segment_clear_grid`].
    pub fn segment_clear(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        self.segment_clear_grid(self.world_to_grid(a), self.world_to_grid(b))
    }

    /// Amanatides–Woo traversal with corner handling.
    fn walk(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let (x0, y0, x1, y1) = (a[0], a[1], b[0], b[1]);
        let mut ix = x0.floor() as i64;
        let mut iy = y0.floor() as i64;
        let (ex, ey) = (x1.floor() as i64, y1.floor() as i64);
        let (dx, dy) = (x1 - x0, y1 - y0);
        let sx: i64 = if dx > 0.0 { 1 } else { -1 };
        let sy: i64 = if dy > 0.0 { 1 } else { -1 };
        let t_dx = if dx != 0.0 { 1.0 / dx.abs() } else { f64::INFINITY };
        let t_dy = if dy != 0.0 { 1.0 / dy.abs() } else { f64::INFINITY };
        let mut t_mx = if dx > 0.0 {
            (ix as f64 + 1.0 - x0) / dx
        } else if dx < 0.0 {
            (x0 - ix as f64) / -dx
        } else {
            f64::INFINITY
        };
        let mut t_my = if dy > 0.0 {
            (iy as f64 + 1.0 - y0) / dy
        } else if dy < 0.0 {
            (y0 - iy as f64) / -dy
        } else {
            f64::INFINITY
        };
        let max_steps = (ex - ix).abs() + (ey - iy).abs() + 4;
        for _ in 0..=max_steps {
            if !self.is_free(ix, iy) {
                return false;
            }
            if ix == ex && iy == ey {
                return true;
            }
            let t = t_mx.min(t_my);
            if t > 1.0 {
                break;
            }
            if (t_mx - t_my).abs() < 1e-9 {
                // Exactly through a corner: the two side cells are touched too.
                if !self.is_free(ix + sx, iy) || !self.is_free(ix, iy + sy) {
                    return false;
                }
                ix += sx;
                iy += sy;
                t_mx += t_dx;
                t_my += t_dy;
            } else if t_mx < t_my {
                ix += sx;
                t_mx += t_dx;
            } else {
                iy += sy;
                t_my += t_dy;
            }
        }
        self.is_free(ex, ey)
    }
}

/// Checks a mission against its map before anything flies: the start (when given; else the
/// vehicle's position, which the caller passes if it knows it), every intermediate waypoint
/// and the goal must be inside the map and on free cells (see
/// [`OccupancyGrid::check_point`]). One function for every front end: `vnav fly`, the
/// planner service and the ground station's mission control. Reachability is the planner's
/// to find out (it needs a search). Points are (north, east).
pub fn validate_mission(map: &OccupancyGrid, start: Option<[f64; 2]>, waypoints: &[[f64; 2]], goal: Option<[f64; 2]>) -> Result<(), PlanError> {
    if let Some(s) = start {
        map.check_point("start", s)?;
    }
    for w in waypoints {
        map.check_point("waypoint", *w)?;
    }
    if let Some(g) = goal {
        map.check_point("goal", g)?;
    }
    Ok(())
}

/// Parse and validate the map YAML.
pub fn parse_yaml(yaml: &str) -> Result<MapMetadata, MapError> {
    let meta: MapMetadata = serde_yaml_ng::from_str(yaml).map_err(|e| MapError::Yaml(e.to_string()))?;
    validate_metadata(&meta)?;
    Ok(meta)
}

fn validate_metadata(m: &MapMetadata) -> Result<(), MapError> {
    if !(m.resolution.is_finite() && m.resolution > 0.0) {
        return Err(MapError::Invalid(format!("resolution must be > 0, got {}", m.resolution)));
    }
    if m.origin.iter().any(|v| !v.is_finite()) {
        return Err(MapError::Invalid("origin must be finite".into()));
    }
    if m.origin[2].abs() > 1e-9 {
        return Err(MapError::Invalid(format!("origin yaw {} is not supported (use 0)", m.origin[2])));
    }
    if !(0.0..=1.0).contains(&m.free_thresh)
        || !(0.0..=1.0).contains(&m.occupied_thresh)
        || m.free_thresh > m.occupied_thresh
    {
        return Err(MapError::Invalid(format!(
            "thresholds need 0 <= free_thresh ({}) <= occupied_thresh ({}) <= 1",
            m.free_thresh, m.occupied_thresh
        )));
    }
    match m.mode.as_deref() {
        None | Some("trinary") | Some("scale") => Ok(()),
        Some(other) => Err(MapError::Invalid(format!("map mode '{other}' is not supported (trinary or scale)"))),
    }
}

/// A binary PGM (P5) whose pixel data is shorter than its header says gets a
/// size error of its own instead of the decoder's "unexpected end of file".
fn check_pgm_size(pgm: &[u8]) -> Result<(), MapError> {
    if !pgm.starts_with(b"P5") {
        return Ok(()); // other PNM flavours: the decoder reports
    }
    let mut fields = Vec::with_capacity(3);
    let mut i = 2;
    while fields.len() < 3 && i < pgm.len() {
        let c = pgm[i];
        if c == b'#' {
            while i < pgm.len() && pgm[i] != b'\n' {
                i += 1;
            }
        } else if c.is_ascii_digit() {
            let s = i;
            while i < pgm.len() && pgm[i].is_ascii_digit() {
                i += 1;
            }
            let v: usize = std::str::from_utf8(&pgm[s..i]).ok().and_then(|t| t.parse().ok()).unwrap_or(0);
            fields.push(v);
            continue;
        } else if !c.is_ascii_whitespace() {
            return Err(MapError::Image("malformed PGM header".into()));
        }
        i += 1;
    }
    if fields.len() < 3 {
        return Err(MapError::Image("truncated PGM header".into()));
    }
    let (width, height, maxval) = (fields[0], fields[1], fields[2]);
    let bytes_per = if maxval > 255 { 2 } else { 1 };
    let expected_bytes = width.saturating_mul(height).saturating_mul(bytes_per);
    let actual_bytes = pgm.len().saturating_sub(i + 1);
    if actual_bytes < expected_bytes {
        return Err(MapError::SizeMismatch { width, height, expected_bytes, actual_bytes });
    }
    Ok(())
}

#[cfg(test)]
mod validation_tests {
    use super::*;

    /// 10 m × 6 m at 1 m, a block in the middle (north 4..6, east 2..4), 1 m safety distance.
    fn hall() -> OccupancyGrid {
        let rows = ["..........", "..........", "....##....", "....##....", "..........", ".........."];
        OccupancyGrid::from_ascii(&rows.join("\n"), 1.0, 1.0).unwrap()
    }

    #[test]
    fn a_mission_on_free_cells_passes() {
        assert!(validate_mission(&hall(), Some([1.5, 0.5]), &[[8.5, 0.5]], Some([8.5, 5.5])).is_ok());
        assert!(validate_mission(&hall(), None, &[], Some([0.5, 5.5])).is_ok());
    }

    #[test]
    fn points_outside_the_map_or_on_obstacles_are_named() {
        let m = hall();
        let outside = validate_mission(&m, Some([-1.0, 2.0]), &[], Some([8.5, 5.5])).unwrap_err();
        assert!(matches!(outside, PlanError::OutsideMap { which: "start", .. }), "{outside}");
        assert!(outside.to_string().contains("start point (-1.00, 2.00) is outside the map (north 0.00.."), "{outside}");
        let far = validate_mission(&m, Some([1.5, 0.5]), &[], Some([10.5, 5.5])).unwrap_err();
        assert!(matches!(far, PlanError::OutsideMap { which: "goal", .. }), "{far}");
        let on_block = validate_mission(&m, Some([1.5, 0.5]), &[], Some([4.5, 2.5])).unwrap_err();
        assert!(matches!(on_block, PlanError::Blocked { which: "goal", cell: Cell::Occupied, .. }), "{on_block}");
        // Next to the block: inside the safety distance, as unflyable.
        let near = validate_mission(&m, Some([1.5, 0.5]), &[[3.5, 2.5]], Some([8.5, 5.5])).unwrap_err();
        assert!(matches!(near, PlanError::Blocked { which: "waypoint", cell: Cell::Safety, .. }), "{near}");
        assert!(near.to_string().contains("within the 1 m safety distance of an obstacle"), "{near}");
        assert!(on_block.to_string().contains("is in an obstacle (Occupied cell)"), "{on_block}");
        let nan = validate_mission(&m, Some([f64::NAN, 0.5]), &[], None).unwrap_err();
        assert!(matches!(nan, PlanError::NotANumber { which: "start", .. }), "{nan}");
    }
}
