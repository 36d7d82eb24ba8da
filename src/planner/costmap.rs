//! The 2-D cost grid: ROS `OccupancyGrid` layout (row-major from the origin cell, +x along a
//! row, +y from row to row) with ROS `costmap_2d` u8 values, and PNG + YAML files in the
//! ROS `map_server` style.
//!
//! File format (YAML keys; `image`, `resolution`, `origin` are required):
//! ```yaml
//! image: map.pgm          # relative to the YAML file
//! resolution: 0.05        # metres per cell
//! origin: [-5.0, -5.0, 0.0]  # pose of the lower-left cell's corner (yaw must be 0)
//! mode: trinary           # trinary | scale | raw (map_server's) | labels | costmap_2d (rsnet's)
//! negate: 0
//! occupied_thresh: 0.65   # trinary/scale: p > this is occupied
//! free_thresh: 0.196      # trinary/scale: p < this is free
//! terrain_costs: [0, 40, 200]  # labels: cost of each class id (pixel value)
//! width: 200              # optional (rsnet writes them): checked against the image
//! height: 100
//! ```
//! As in `map_server`, the image's top row is the map's highest y. `trinary`, `scale` and
//! `raw` are read exactly as map_server reads them into an OccupancyGrid, then turned into
//! costs as costmap_2d's static layer does (see [`super::map_image`]). `costmap_2d` is rsnet's
//! lossless format: the 8-bit grey pixel is the cost byte (what [`CostMap::save`] writes);
//! `labels` reads class ids and maps them through `terrain_costs` ([`TerrainCostTable`]).

pub use super::map_image::MapFormat;
use crate::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use super::cost_scale::{FREE, INSCRIBED, LETHAL, MAX_NON_OBSTACLE, UNKNOWN};

/// Most cells a cost map may have (1 GiB of u8; the planners copy it once more).
pub const MAX_CELLS: usize = 1 << 30;

/// Largest |x| or |y| a cost map may reach, in metres (10 000 km: a map in UTM coordinates
/// fits; f32 distances and their squares stay finite).
pub const MAX_WORLD_COORD: f32 = 1e7;

/// A cost per terrain class, for maps of class labels (e.g. RS-Net's label map projected to
/// the ground). Costs must be non-obstacle values (≤ 252) or one of 253, 254, 255.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TerrainCostTable {
    /// `costs[class]` is the cell cost of that class.
    pub costs: Vec<u8>,
}

impl TerrainCostTable {
    /// The cost of `class`, or an error naming the class when the table has none.
    pub fn cost(&self, class: u8) -> Result<u8> {
        self.costs.get(class as usize).copied().ok_or_else(|| {
            Error::Planner(format!(
                "terrain class {class} has no entry in the cost table ({} classes)",
                self.costs.len()
            ))
        })
    }
}

/// A 2-D grid of u8 costs with its placement in the world.
#[derive(Clone, Debug, PartialEq)]
pub struct CostMap {
    width: usize,
    height: usize,
    resolution: f32,
    origin: [f32; 2],
    data: Vec<u8>,
}

impl CostMap {
    /// A map of `width × height` cells of `resolution` metres, all `FREE`, whose cell (0, 0)
    /// has its lower-left corner at `origin` (world metres).
    pub fn new(width: usize, height: usize, resolution: f32, origin: [f32; 2]) -> Result<Self> {
        Self::filled(width, height, resolution, origin, FREE)
    }

    /// Like [`CostMap::new`] with every cell set to `value`.
    pub fn filled(
        width: usize,
        height: usize,
        resolution: f32,
        origin: [f32; 2],
        value: u8,
    ) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::Planner(format!(
                "cost map must have at least one cell (got {width} x {height})"
            )));
        }
        if width.checked_mul(height).is_none_or(|n| n > MAX_CELLS) {
            return Err(Error::Planner(format!(
                "cost map of {width} x {height} cells is over the limit of {MAX_CELLS} cells"
            )));
        }
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(Error::Planner(format!(
                "cost map resolution must be finite and > 0 (got {resolution})"
            )));
        }
        if !(origin[0].is_finite() && origin[1].is_finite()) {
            return Err(Error::Planner(format!(
                "cost map origin must be finite (got {origin:?})"
            )));
        }
        // Within ±MAX_WORLD_COORD every distance the planner squares stays finite in f32.
        let far = [
            origin[0] as f64,
            origin[1] as f64,
            origin[0] as f64 + width as f64 * resolution as f64,
            origin[1] as f64 + height as f64 * resolution as f64,
        ];
        if far.iter().any(|v| v.abs() > MAX_WORLD_COORD as f64) {
            return Err(Error::Planner(format!(
                "cost map spans x in [{}, {}], y in [{}, {}] m: beyond ±{MAX_WORLD_COORD} m",
                far[0], far[2], far[1], far[3]
            )));
        }
        Ok(CostMap {
            width,
            height,
            resolution,
            origin,
            data: vec![value; width * height],
        })
    }

    /// A map from class labels (row-major from the origin cell) through `table`.
    pub fn from_labels(
        width: usize,
        height: usize,
        resolution: f32,
        origin: [f32; 2],
        labels: &[u8],
        table: &TerrainCostTable,
    ) -> Result<Self> {
        let mut m = Self::new(width, height, resolution, origin)?;
        if labels.len() != width * height {
            return Err(Error::Planner(format!(
                "label map has {} cells, expected {width} x {height} = {}",
                labels.len(),
                width * height
            )));
        }
        for (d, &l) in m.data.iter_mut().zip(labels) {
            *d = table.cost(l)?;
        }
        Ok(m)
    }

    /// Cells along x.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Cells along y.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Metres per cell.
    pub fn resolution(&self) -> f32 {
        self.resolution
    }
    /// World position of the lower-left corner of cell (0, 0).
    pub fn origin(&self) -> [f32; 2] {
        self.origin
    }
    /// The cells, row-major from the origin cell (`data[iy * width + ix]`).
    pub fn data(&self) -> &[u8] {
        &self.data
    }
    /// Mutable cells (same layout).
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }
    /// Cost of cell (ix, iy). Panics when out of range (a programming error).
    pub fn get(&self, ix: usize, iy: usize) -> u8 {
        self.data[iy * self.width + ix]
    }
    /// Sets cell (ix, iy).
    pub fn set(&mut self, ix: usize, iy: usize, c: u8) {
        self.data[iy * self.width + ix] = c;
    }
    /// The cell containing world point (x, y), if it is on the map.
    pub fn world_to_cell(&self, x: f32, y: f32) -> Option<(usize, usize)> {
        let fx = ((x - self.origin[0]) * (1.0 / self.resolution)).floor();
        let fy = ((y - self.origin[1]) * (1.0 / self.resolution)).floor();
        if fx >= 0.0 && fy >= 0.0 && fx < self.width as f32 && fy < self.height as f32 {
            Some((fx as usize, fy as usize))
        } else {
            None
        }
    }
    /// World position of the centre of cell (ix, iy).
    pub fn cell_center(&self, ix: usize, iy: usize) -> (f32, f32) {
        (
            self.origin[0] + (ix as f32 + 0.5) * self.resolution,
            self.origin[1] + (iy as f32 + 0.5) * self.resolution,
        )
    }
    /// Whether (x, y) lies on the map.
    pub fn contains(&self, x: f32, y: f32) -> bool {
        self.world_to_cell(x, y).is_some()
    }
    /// The cost at world point (x, y) as the planner sees it: off the map is `LETHAL`.
    pub fn cost_at(&self, x: f32, y: f32) -> u8 {
        self.world_to_cell(x, y)
            .map_or(LETHAL, |(ix, iy)| self.get(ix, iy))
    }
    /// World extent `[x_min, x_max, y_min, y_max]`.
    pub fn extent(&self) -> [f32; 4] {
        [
            self.origin[0],
            self.origin[0] + self.width as f32 * self.resolution,
            self.origin[1],
            self.origin[1] + self.height as f32 * self.resolution,
        ]
    }
    /// Sets every cell whose centre lies in the world rectangle [x0, x1] × [y0, y1].
    pub fn fill_rect(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, c: u8) {
        for iy in 0..self.height {
            for ix in 0..self.width {
                let (cx, cy) = self.cell_center(ix, iy);
                if cx >= x0 && cx <= x1 && cy >= y0 && cy <= y1 {
                    self.set(ix, iy, c);
                }
            }
        }
    }

    /// Loads a map from a `map_server`-style YAML file and the image it names.
    pub fn load(yaml_path: impl AsRef<Path>) -> Result<Self> {
        let yaml_path = yaml_path.as_ref();
        let text = read_map_yaml(yaml_path)?;
        let err = |m: String| Error::Planner(format!("map {}: {m}", yaml_path.display()));
        let doc = parse_flat_yaml(&text).map_err(err)?;
        let image = doc.scalar("image").map_err(err)?;
        if image.chars().any(char::is_control) {
            return Err(err(format!(
                "field `image` {} holds control characters",
                crate::error::quote(image)
            )));
        }
        let resolution = doc.number("resolution").map_err(err)?;
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(err(format!(
                "resolution must be a finite number > 0 (got {resolution})"
            )));
        }
        let origin = doc.numbers("origin").map_err(err)?;
        if origin.len() != 3 || origin.iter().any(|v| !v.is_finite()) {
            return Err(err(format!(
                "origin must be [x, y, yaw] with finite numbers (got {origin:?})"
            )));
        }
        if origin[2] != 0.0 {
            return Err(err(format!(
                "rotated maps are not supported (origin yaw {} != 0)",
                origin[2]
            )));
        }
        let mode = doc.get_scalar("mode").unwrap_or("trinary").to_string();
        // map_server reads `negate` as an int, or failing that a bool.
        let negate = match doc.get_scalar("negate") {
            None => false,
            Some(s) if s.eq_ignore_ascii_case("true") => true,
            Some(s) if s.eq_ignore_ascii_case("false") => false,
            Some(_) => doc.number("negate").map_err(err)? != 0.0,
        };
        let img_path: PathBuf = {
            let p = Path::new(image);
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                yaml_path.parent().unwrap_or(Path::new(".")).join(p)
            }
        };
        let img = super::map_image::read_map_image(&img_path)?;
        let (w, h) = (img.width, img.height);
        for (key, have) in [("width", w), ("height", h)] {
            if doc.get_scalar(key).is_some() {
                let want = doc.number(key).map_err(err)?;
                if want != have as f64 {
                    return Err(err(format!(
                        "{key} is {want} but image {} is {w} x {h}",
                        img_path.display()
                    )));
                }
            }
        }
        let mut map = CostMap::new(
            w,
            h,
            resolution as f32,
            [origin[0] as f32, origin[1] as f32],
        )
        .map_err(|e| match e {
            Error::Planner(m) => err(m),
            other => other,
        })?;
        let thresholds = || -> Result<(f64, f64)> {
            let occ = doc.number("occupied_thresh").map_err(err)?;
            let free = doc.number("free_thresh").map_err(err)?;
            if !(0.0..=1.0).contains(&occ) || !(0.0..=1.0).contains(&free) || free >= occ {
                return Err(err(format!(
                    "thresholds need 0 <= free_thresh < occupied_thresh <= 1 (got {free}, {occ})"
                )));
            }
            Ok((occ, free))
        };
        use super::map_image::{occupancy, occupancy_to_cost, MapMode, Thresholds};
        // Image row 0 is the top of the map (highest y), as in map_server.
        let mut put = |cells: &mut dyn FnMut(usize) -> Result<u8>| -> Result<()> {
            for iy in 0..h {
                for ix in 0..w {
                    map.set(ix, iy, cells((h - 1 - iy) * w + ix)?);
                }
            }
            Ok(())
        };
        let map_mode = match mode.as_str() {
            "trinary" => Some(MapMode::Trinary),
            "scale" => Some(MapMode::Scale),
            "raw" => Some(MapMode::Raw),
            _ => None,
        };
        match (map_mode, mode.as_str()) {
            (Some(m), _) => {
                let th = match m {
                    MapMode::Raw if doc.get_scalar("occupied_thresh").is_none() => None,
                    _ => {
                        thresholds().map(|(occupied, free)| Some(Thresholds { occupied, free }))?
                    }
                };
                let occ = occupancy(&img, m, negate, th).map_err(|e| err(e.to_string()))?;
                put(&mut |i| Ok(occupancy_to_cost(occ[i])))?;
            }
            (None, "labels" | "costmap_2d") => {
                let grey = super::map_image::grey_u8(&img)
                    .map_err(|m| err(format!("image {}: {m}", img_path.display())))?;
                if mode == "labels" {
                    let costs = doc.numbers("terrain_costs").map_err(err)?;
                    let mut table = Vec::with_capacity(costs.len());
                    for c in costs {
                        if !(0.0..=255.0).contains(&c) || c.fract() != 0.0 {
                            return Err(err(format!("terrain_costs entry {c} is not a u8")));
                        }
                        table.push(c as u8);
                    }
                    let table = TerrainCostTable { costs: table };
                    put(&mut |i| table.cost(grey[i]).map_err(|e| err(e.to_string())))?;
                } else {
                    put(&mut |i| Ok(grey[i]))?;
                }
            }
            (None, other) => {
                return Err(err(format!(
                    "mode must be trinary, scale, raw, labels or costmap_2d (got {other:?})"
                )))
            }
        }
        Ok(map)
    }

    /// Saves in rsnet's lossless format ([`MapFormat::Costmap2dPng`]), both files atomically.
    pub fn save(&self, yaml_path: impl AsRef<Path>) -> Result<()> {
        self.save_as(yaml_path, MapFormat::Costmap2dPng)
    }

    /// Saves as `yaml_path` plus an image beside it (same stem) in `format`, atomically.
    pub fn save_as(&self, yaml_path: impl AsRef<Path>, format: MapFormat) -> Result<()> {
        let (w, h) = (self.width(), self.height());
        super::map_image::save_map(
            (self.data(), w, h),
            self.resolution(),
            self.origin(),
            yaml_path.as_ref(),
            format,
        )
    }
}

/// A YAML value of the flat subset map files use: a scalar or a flow list of scalars.
#[derive(Debug)]
enum Value {
    Scalar(String),
    List(Vec<String>),
}

/// Top-level `key: value` pairs.
struct Doc(BTreeMap<String, Value>);

impl Doc {
    fn get_scalar(&self, key: &str) -> Option<&str> {
        match self.0.get(key) {
            Some(Value::Scalar(s)) => Some(s),
            _ => None,
        }
    }
    fn scalar(&self, key: &str) -> std::result::Result<&str, String> {
        match self.0.get(key) {
            Some(Value::Scalar(s)) if !s.is_empty() => Ok(s),
            Some(_) => Err(format!("field `{key}` must be a single value")),
            None => Err(format!("missing field `{key}`")),
        }
    }
    fn number(&self, key: &str) -> std::result::Result<f64, String> {
        let s = self.scalar(key)?;
        parse_number(s)
            .ok_or_else(|| format!("field `{key}` is not a number: {}", crate::error::quote(s)))
    }
    fn numbers(&self, key: &str) -> std::result::Result<Vec<f64>, String> {
        match self.0.get(key) {
            Some(Value::List(items)) => items
                .iter()
                .map(|s| {
                    parse_number(s).ok_or_else(|| {
                        format!(
                            "field `{key}` has a non-number entry {}",
                            crate::error::quote(s)
                        )
                    })
                })
                .collect(),
            Some(_) => Err(format!("field `{key}` must be a list like [1, 2, 3]")),
            None => Err(format!("missing field `{key}`")),
        }
    }
}

/// Deepest nesting a map YAML may have (map files are flat: `key: value` and `[a, b]`).
pub const MAX_YAML_DEPTH: usize = 8;

/// Reads a map's YAML within [`crate::io::MAP_YAML`]'s size, refusing what is not the
/// YAML (a PNG given by mistake: naming the YAML beside it when there is one) and checking
/// its nesting depth cheaply before the YAML parser sees it.
fn read_map_yaml(path: &Path) -> Result<String> {
    let bytes = crate::io::read_limited(path, &crate::io::MAP_YAML)?;
    let file_err = |msg: String| Error::File {
        what: crate::io::MAP_YAML.what,
        path: path.to_path_buf(),
        msg,
        source: None,
    };
    let image_magic: [&[u8]; 4] = [b"\x89PNG", b"\xff\xd8\xff", b"P5", b"P2"];
    if image_magic.iter().any(|m| bytes.starts_with(m)) {
        let beside = ["yaml", "yml"]
            .iter()
            .map(|e| path.with_extension(e))
            .find(|p| p.is_file());
        let hint = match beside {
            Some(y) => format!("; {} beside it is probably the one", y.display()),
            None => String::new(),
        };
        return Err(file_err(format!(
            "is an image, but the map is given by its YAML file (image:, resolution:, origin:){hint}"
        )));
    }
    let text = String::from_utf8(bytes).map_err(|e| {
        file_err(format!(
            "is not UTF-8 text (invalid byte at offset {}): expected the map's YAML file (image:, resolution:, origin:)",
            e.utf8_error().valid_up_to()
        ))
    })?;
    let depth = yaml_depth(&text);
    if depth > MAX_YAML_DEPTH {
        return Err(Error::Planner(format!(
            "map {}: nests {depth} levels deep, more than the {MAX_YAML_DEPTH} a map file may (map files are flat `key: value` lists)",
            path.display()
        )));
    }
    Ok(text)
}

/// An upper bound on the nesting depth of a YAML text, in one pass without parsing: flow
/// brackets (`[`, `{`) outside quoted scalars and comments, plus block indentation levels
/// and `- ` sequence entries. A quote opens a scalar only where a value starts (as in YAML:
/// `robot's map` is plain text) and closes by the end of its line (map files have no
/// multi-line strings), so nothing can hide brackets from the count. Stops counting once
/// past [`MAX_YAML_DEPTH`].
pub(crate) fn yaml_depth(text: &str) -> usize {
    let mut deepest = 0usize;
    let mut flow = 0usize;
    let mut indents: Vec<usize> = Vec::new();
    for line in text.lines() {
        if flow == 0 {
            // Block structure: the indentation plus leading "- " markers.
            let trimmed = line.trim_start_matches(' ');
            if trimmed.is_empty() || trimmed.starts_with('#') {
                continue;
            }
            let mut col = line.len() - trimmed.len();
            let mut rest = trimmed;
            let mut levels = vec![col];
            while let Some(r) = rest.strip_prefix("- ").or_else(|| rest.strip_prefix("-\t")) {
                let r2 = r.trim_start();
                col += rest.len() - r2.len();
                levels.push(col);
                rest = r2;
                if levels.len() > MAX_YAML_DEPTH + 1 {
                    break;
                }
            }
            while indents.last().is_some_and(|&i| i >= levels[0]) {
                indents.pop();
            }
            indents.extend(levels);
            deepest = deepest.max(indents.len());
        }
        // None: outside quotes; Some(q): inside a scalar quoted with q.
        let mut quote: Option<char> = None;
        let mut last: Option<char> = None; // last non-blank character outside quotes
        let mut blank_before = true; // line start or after a blank: where `#` starts a comment
        let mut escaped = false;
        let mut chars = line.chars().peekable();
        while let Some(c) = chars.next() {
            if let Some(q) = quote {
                if q == '"' && c == '\\' && !escaped {
                    escaped = true;
                    continue;
                }
                if q == '\'' && c == '\'' && chars.peek() == Some(&'\'') {
                    chars.next(); // '' is a quote inside a single-quoted scalar
                    continue;
                }
                if c == q && !escaped {
                    quote = None;
                    last = Some(c);
                    blank_before = false;
                }
                escaped = false;
                continue;
            }
            match c {
                '\'' | '"' if matches!(last, None | Some(':' | '-' | '[' | '{' | ',' | '?')) => {
                    quote = Some(c)
                }
                '#' if blank_before => break,
                '[' | '{' => {
                    flow += 1;
                    deepest = deepest.max(indents.len() + flow);
                }
                ']' | '}' => flow = flow.saturating_sub(1),
                _ => {}
            }
            blank_before = c.is_whitespace();
            if !blank_before {
                last = Some(c);
            }
        }
        if deepest > MAX_YAML_DEPTH {
            break;
        }
    }
    deepest
}

fn parse_number(s: &str) -> Option<f64> {
    match s.to_ascii_lowercase().as_str() {
        ".nan" | "nan" => Some(f64::NAN),
        ".inf" | "+.inf" | "inf" => Some(f64::INFINITY),
        "-.inf" | "-inf" => Some(f64::NEG_INFINITY),
        t => t.parse().ok(),
    }
}

/// Reads a `map_server` YAML file (via `serde_norway`) into its top-level fields: scalars and
/// lists of scalars, which is all map files hold; nested mappings are a clear error.
fn parse_flat_yaml(text: &str) -> std::result::Result<Doc, String> {
    use serde_norway::Value as Y;
    let scalar = |v: &Y| -> Option<String> {
        match v {
            Y::String(s) => Some(s.clone()),
            Y::Number(n) => Some(n.to_string()),
            Y::Bool(b) => Some(b.to_string()),
            Y::Null => Some(String::new()),
            _ => None,
        }
    };
    let root: Y = serde_norway::from_str(text).map_err(|e| format!("not valid YAML: {e}"))?;
    let map = match root {
        Y::Mapping(m) => m,
        Y::Null => Default::default(),
        _ => return Err("expected `key: value` fields at the top level".into()),
    };
    let mut out = BTreeMap::new();
    for (k, v) in map {
        let key = scalar(&k).ok_or("a field name is not a plain string")?;
        let value = match &v {
            Y::Sequence(items) => Value::List(
                items
                    .iter()
                    .map(|i| scalar(i).ok_or_else(|| format!("field `{key}` holds a nested value")))
                    .collect::<std::result::Result<_, _>>()?,
            ),
            other => Value::Scalar(scalar(other).ok_or_else(|| {
                format!("field `{key}`: nested values are not supported in map files")
            })?),
        };
        out.insert(key, value);
    }
    Ok(Doc(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_subset() {
        let d = parse_flat_yaml(
            "image: \"a#b.png\"  # the image\nresolution: 0.05\norigin: [-1.5, 2, 0.0]\n",
        )
        .unwrap();
        assert_eq!(d.scalar("image").unwrap(), "a#b.png");
        assert_eq!(d.number("resolution").unwrap(), 0.05);
        assert_eq!(d.numbers("origin").unwrap(), vec![-1.5, 2.0, 0.0]);
        assert!(d.number("resolution").is_ok());
        assert!(d.scalar("missing").unwrap_err().contains("missing field"));
        let block = parse_flat_yaml("origin:\n  - 1\n  - .nan\n").unwrap();
        assert_eq!(block.numbers("origin").unwrap()[0], 1.0);
        assert!(block.numbers("origin").unwrap()[1].is_nan());
        assert!(parse_flat_yaml("origin:\n  x: 1\n").is_err());
        assert!(parse_flat_yaml("image: [unterminated\n").is_err());
        assert!(d.number("origin").is_err());
    }

    #[test]
    fn yaml_depth_is_bounded_before_parsing() {
        assert_eq!(
            yaml_depth("image: a.png\nresolution: 0.05\norigin: [-1, 2, 0]\n"),
            2
        );
        assert_eq!(yaml_depth("origin:\n  - 1\n  - 2\n"), 3);
        assert_eq!(yaml_depth("image: \"[[[[[[[[[[\"  # [[[[[[[[[[[\n"), 1);
        assert_eq!(yaml_depth("image: 'a''[[[[[[[[[['\n"), 1);
        assert_eq!(yaml_depth("image: \"a\\\"[[[[[[[[[[\"\n"), 1);
        // An apostrophe inside a plain scalar opens nothing: the brackets after it count.
        assert!(yaml_depth(&format!("robot's: {}", "[".repeat(100))) > MAX_YAML_DEPTH);
        assert!(yaml_depth(&format!("a: 'x\n{}", "[".repeat(100))) > MAX_YAML_DEPTH);
        assert!(yaml_depth(&"[".repeat(200_000)) > MAX_YAML_DEPTH);
        assert!(yaml_depth(&"- ".repeat(200_000)) > MAX_YAML_DEPTH);
        let stairs: String = (0..100)
            .map(|i| format!("{}a{i}:\n", " ".repeat(i)))
            .collect();
        assert!(yaml_depth(&stairs) > MAX_YAML_DEPTH);
    }

    #[test]
    fn world_cell_convention() {
        let mut m = CostMap::new(4, 3, 0.5, [-1.0, 2.0]).unwrap();
        assert_eq!(m.world_to_cell(-1.0, 2.0), Some((0, 0)));
        assert_eq!(m.world_to_cell(0.74, 3.2), Some((3, 2)));
        assert_eq!(m.world_to_cell(1.0, 2.0), None);
        assert_eq!(m.world_to_cell(-1.01, 2.0), None);
        m.set(3, 0, 7);
        // Row-major from the origin cell, +x along a row.
        assert_eq!(m.data()[3], 7);
        assert_eq!(m.cost_at(0.9, 2.1), 7);
        assert_eq!(m.cost_at(5.0, 2.1), LETHAL);
    }
}
