//! Real circuits from survey data: the open racetrack-database format.
//!
//! A circuit file is CSV with the header `# x_m,y_m,w_tr_right_m,w_tr_left_m`:
//! the centre line of a closed circuit in driving order (the last point joins
//! the first) and the distances to the right and left edges. The data is
//! smoothed GPS with kinks, so the centre line is **fitted**: x(t) and y(t)
//! over the chord length t are each a periodic cubic smoothing spline
//! ([`crate::spline`]) whose cut-off wavelength comes from the settings file
//! (`data/tracks/circuit.toml`). The fit is then resampled by arc length
//! every ≈ 0.1 m into a closed table of position, heading and curvature
//! (continuous, from the spline's derivatives). The widths are kept where the
//! survey put the edges: each survey point's offset from the fitted line is
//! added to its left width and taken from its right one, and the widths are
//! interpolated linearly in s between survey points.
//!
//! Arc length s wraps round the lap: s ∈ [0, L) with s = 0 at the first
//! survey point. A **section** is a window `[from, to]` of the lap (it may
//! wrap past the start line) turned into a [`Track`] whose s starts at A;
//! corners are found from the averaged curvature ([`Circuit::corners`]).

use serde::{Deserialize, Serialize};

use crate::periodic::rem_euclid_near;
use crate::spline::{penalty_for_cutoff, PeriodicFit, PeriodicSpline};
use crate::track::{
    wrap_to_pi, CentrePoint, CircuitWindow, Environment, SectionLayout, Side, Track,
};
use crate::ParamError;

/// Spacing of a circuit's table [m] (the lap is split into a whole number of
/// steps as close to this as possible).
pub const TABLE_SPACING_M: f64 = 0.1;
/// Fewest survey points a circuit may have.
pub const MIN_POINTS: usize = 20;
/// Most survey points a circuit may have (a 20 km lap at 0.2 m).
pub const MAX_POINTS: usize = 100_000;
/// Largest road width to either side of the centre line [m].
pub const MAX_WIDTH_M: f64 = 50.0;
/// A line is closed when its last point is at most this many median spacings
/// from its first.
const CLOSING_GAP_FACTOR: f64 = 4.0;
/// Consecutive points farther apart than this many median spacings are a hole in the data.
const HOLE_FACTOR: f64 = 10.0;

/// The settings file (`data/tracks/circuit.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CircuitSettings {
    pub name: String,
    #[serde(default)]
    pub notes: String,
    pub smoothing: SmoothingRule,
    pub corners: CornerRule,
    pub sections: SectionRule,
    pub environment: Environment,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmoothingRule {
    /// Half-gain wavelength of the centre-line smoothing [m].
    pub cutoff_wavelength_m: f64,
    /// Largest distance of the fitted line from a survey point [m].
    pub max_offset_m: f64,
    /// Half-gain wavelength of the smoothing of a reference line's offsets n(s) [m].
    pub line_cutoff_wavelength_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CornerRule {
    /// Window of the moving average of curvature [m].
    pub filter_window_m: f64,
    /// A corner is where the averaged radius is below this [m] ...
    pub max_radius_m: f64,
    /// ... turning at least this much [deg] ...
    pub min_heading_change_deg: f64,
    /// ... and same-hand bends closer than this are one corner [m].
    pub merge_gap_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SectionRule {
    /// Time cap of a section: its length over this speed, plus 10 s [m/s].
    pub min_average_speed_ms: f64,
}

impl CircuitSettings {
    /// The built-in settings (`data/tracks/circuit.toml`).
    pub fn builtin() -> CircuitSettings {
        // Compiled in and covered by tests; failing here is a build defect.
        Self::from_toml("circuit.toml", crate::defaults::CIRCUIT_SETTINGS_TOML)
            .expect("built-in circuit settings are valid")
    }

    /// Parses and validates a settings file.
    pub fn from_toml(file: &str, text: &str) -> Result<CircuitSettings, ParamError> {
        let s: CircuitSettings = toml::from_str(text).map_err(|e| ParamError::parse(file, e))?;
        s.validate(file)?;
        Ok(s)
    }

    pub fn validate(&self, file: &str) -> Result<(), ParamError> {
        let check = |field: &str, x: f64, lo: f64, hi: f64| {
            if x.is_finite() && x >= lo && x <= hi {
                Ok(())
            } else {
                Err(ParamError::invalid(
                    file,
                    field,
                    format!("must lie in [{lo}, {hi}], got {x}"),
                ))
            }
        };
        check(
            "smoothing.cutoff_wavelength_m",
            self.smoothing.cutoff_wavelength_m,
            1.0,
            500.0,
        )?;
        check(
            "smoothing.max_offset_m",
            self.smoothing.max_offset_m,
            0.01,
            50.0,
        )?;
        check(
            "smoothing.line_cutoff_wavelength_m",
            self.smoothing.line_cutoff_wavelength_m,
            0.5,
            500.0,
        )?;
        check(
            "corners.filter_window_m",
            self.corners.filter_window_m,
            0.0,
            500.0,
        )?;
        check(
            "corners.max_radius_m",
            self.corners.max_radius_m,
            5.0,
            10_000.0,
        )?;
        check(
            "corners.min_heading_change_deg",
            self.corners.min_heading_change_deg,
            0.0,
            360.0,
        )?;
        check("corners.merge_gap_m", self.corners.merge_gap_m, 0.0, 1000.0)?;
        check(
            "sections.min_average_speed_ms",
            self.sections.min_average_speed_ms,
            0.5,
            100.0,
        )?;
        self.environment.validate(file, "environment")
    }
}

/// How well the fitted centre line follows the survey.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitReport {
    /// Survey points used.
    pub points: usize,
    /// Exact repeats of the previous point, skipped.
    pub duplicates_skipped: usize,
    /// Largest and RMS distance of the fitted line from the survey points [m].
    pub max_offset_m: f64,
    pub rms_offset_m: f64,
    pub cutoff_wavelength_m: f64,
}

/// A corner found from the curvature.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Corner {
    /// 1, 2, … in driving order from the start line.
    pub number: usize,
    /// Start and end on the lap [m]; `to_m` may exceed the lap length when
    /// the corner wraps past the start line.
    pub from_m: f64,
    pub to_m: f64,
    /// Where the radius is smallest [m].
    pub apex_m: f64,
    pub direction: Side,
    pub min_radius_m: f64,
    /// Total turn [deg], positive to the left.
    pub heading_change_deg: f64,
}

/// A surveyed circuit, fitted and resampled.
#[derive(Debug, Clone)]
pub struct Circuit {
    name: String,
    /// Closed table: `n` points at `s = i · spacing`; point `n` would be point 0
    /// one lap on.
    table: Vec<CentrePoint>,
    spacing_m: f64,
    length_m: f64,
    /// Total heading change over a lap (+2π anticlockwise, −2π clockwise) [rad].
    turn_rad: f64,
    settings: CircuitSettings,
    fit: FitReport,
}

/// A window of the lap: `[from_m, to_m]` on the circuit (`to_m` ≤ `from_m` + lap).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SectionSpec {
    pub from_m: f64,
    pub to_m: f64,
    /// Arc length of B on the circuit (default: half-way).
    #[serde(default)]
    pub point_b_m: Option<f64>,
}

/// One parsed data row: its line number in the file and its numbers.
struct Row {
    line: usize,
    values: Vec<f64>,
}

/// Parses CSV rows of `columns.len()` numbers. A first line starting with `#`
/// is the header and must name the columns; later `#` lines are comments.
fn parse_rows(file: &str, text: &str, columns: &[&str]) -> Result<Vec<Row>, ParamError> {
    let mut rows = Vec::new();
    let mut seen_data = false;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(header) = line.strip_prefix('#') {
            if !seen_data && rows.is_empty() && line_no == 1 {
                let names: Vec<&str> = header.split(',').map(str::trim).collect();
                if names != columns {
                    return Err(ParamError::invalid(
                        file,
                        "header",
                        format!(
                            "row {line_no}: expected the columns `{}`, found `{}`",
                            columns.join(","),
                            names.join(",")
                        ),
                    ));
                }
            }
            continue;
        }
        seen_data = true;
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != columns.len() {
            return Err(ParamError::invalid(
                file,
                "row",
                format!(
                    "row {line_no}: expected {} values ({}), found {}",
                    columns.len(),
                    columns.join(","),
                    fields.len()
                ),
            ));
        }
        let mut values = Vec::with_capacity(fields.len());
        for (f, name) in fields.iter().zip(columns) {
            match f.parse::<f64>() {
                Ok(v) if v.is_finite() => values.push(v),
                _ => {
                    return Err(ParamError::invalid(
                        file,
                        name,
                        format!("row {line_no}: `{f}` is not a finite number"),
                    ))
                }
            }
        }
        rows.push(Row {
            line: line_no,
            values,
        });
        if rows.len() > MAX_POINTS {
            return Err(ParamError::invalid(
                file,
                "row",
                format!("more than {MAX_POINTS} points"),
            ));
        }
    }
    Ok(rows)
}

/// Points of a checked closed polyline, the file line of each, and how many repeats were skipped.
type Polyline = (Vec<[f64; 2]>, Vec<usize>, usize);

/// A closed polyline's checks: enough points, no holes, closed, simple.
/// Returns the points with exact repeats removed (their lines kept for messages).
fn closed_polyline(file: &str, rows: &[Row]) -> Result<Polyline, ParamError> {
    let mut pts: Vec<[f64; 2]> = Vec::with_capacity(rows.len());
    let mut lines = Vec::with_capacity(rows.len());
    let mut duplicates = 0;
    for r in rows {
        let p = [r.values[0], r.values[1]];
        if pts.last() == Some(&p) {
            duplicates += 1;
            continue;
        }
        pts.push(p);
        lines.push(r.line);
    }
    // A file that repeats its first point at the end to close the loop.
    if pts.len() > 1 && pts[0] == pts[pts.len() - 1] {
        pts.pop();
        lines.pop();
        duplicates += 1;
    }
    if pts.len() < MIN_POINTS {
        return Err(ParamError::invalid(
            file,
            "rows",
            format!(
                "too few points: {} distinct (a circuit needs at least {MIN_POINTS})",
                pts.len()
            ),
        ));
    }
    let dist = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let mut steps: Vec<f64> = pts.windows(2).map(|w| dist(w[0], w[1])).collect();
    let mut sorted = steps.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let closing = dist(pts[pts.len() - 1], pts[0]);
    if closing > CLOSING_GAP_FACTOR * median {
        return Err(ParamError::invalid(
            file,
            "rows",
            format!(
                "the line is open: its last point (row {}) is {closing:.1} m from its first \
                 (row {}); a circuit must close (the median spacing is {median:.1} m)",
                lines[lines.len() - 1],
                lines[0]
            ),
        ));
    }
    steps.push(closing);
    for (i, &d) in steps.iter().enumerate() {
        if d > HOLE_FACTOR * median {
            let j = (i + 1) % pts.len();
            return Err(ParamError::invalid(
                file,
                "rows",
                format!(
                    "rows {} and {} are {d:.1} m apart, more than {HOLE_FACTOR} × the median \
                     spacing ({median:.1} m): a hole in the data",
                    lines[i], lines[j]
                ),
            ));
        }
    }
    if let Some((a, b)) = first_crossing(&pts) {
        return Err(ParamError::invalid(
            file,
            "rows",
            format!(
                "the line crosses itself: the segment from row {} crosses the segment from row {}",
                lines[a], lines[b]
            ),
        ));
    }
    Ok((pts, lines, duplicates))
}

/// The first pair of non-adjacent segments of a closed polyline that cross
/// (sweep over x: only segments whose x-ranges overlap are compared).
fn first_crossing(p: &[[f64; 2]]) -> Option<(usize, usize)> {
    let n = p.len();
    let seg = |i: usize| (p[i], p[(i + 1) % n]);
    let mut order: Vec<usize> = (0..n).collect();
    let xmin = |i: usize| seg(i).0[0].min(seg(i).1[0]);
    let xmax = |i: usize| seg(i).0[0].max(seg(i).1[0]);
    order.sort_by(|&a, &b| xmin(a).total_cmp(&xmin(b)));
    let cross = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    };
    let mut found: Option<(usize, usize)> = None;
    for (k, &i) in order.iter().enumerate() {
        let (a, b) = seg(i);
        for &j in &order[k + 1..] {
            if xmin(j) > xmax(i) {
                break;
            }
            let adjacent = (i + 1) % n == j || (j + 1) % n == i;
            if adjacent {
                continue;
            }
            let (c, d) = seg(j);
            if a[1].max(b[1]) < c[1].min(d[1]) || c[1].max(d[1]) < a[1].min(b[1]) {
                continue;
            }
            let d1 = cross(a, b, c);
            let d2 = cross(a, b, d);
            let d3 = cross(c, d, a);
            let d4 = cross(c, d, b);
            if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
                let pair = (i.min(j), i.max(j));
                if found.is_none_or(|f| pair < f) {
                    found = Some(pair);
                }
            }
        }
    }
    found
}

/// Gauss–Legendre nodes and weights on [0, 1] (5 points: exact to degree 9).
const GAUSS5: [(f64, f64); 5] = [
    (0.046_910_077_030_668, 0.118_463_442_528_095),
    (0.230_765_344_947_158, 0.239_314_335_249_683),
    (0.5, 0.284_444_444_444_444),
    (0.769_234_655_052_842, 0.239_314_335_249_683),
    (0.953_089_922_969_332, 0.118_463_442_528_095),
];

/// A closed curve (x(t), y(t)) fitted by periodic smoothing splines over its
/// chord length t, with its arc length tabulated finely enough to resample it.
#[derive(Debug, Clone)]
pub struct FittedCurve {
    x: PeriodicSpline,
    y: PeriodicSpline,
    /// Period of the parameter [m of chord].
    period: f64,
    /// The parameter of each fitted point (its chord length from the first).
    params: Vec<f64>,
    /// Arc length at `t = g · period / (grid_s.len() - 1)` (a few sub-steps per
    /// knot interval, [`ARC_SUB_M`]).
    grid_s: Vec<f64>,
    /// Speed |dP/dt| at the same parameters (the last is the first, one period on).
    grid_speed: Vec<f64>,
}

/// One sample of a fitted curve, evenly spaced in its arc length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveSample {
    /// Arc length from the curve's first point [m].
    pub s_m: f64,
    pub x_m: f64,
    pub y_m: f64,
    /// Heading [rad], continuous along the samples.
    pub heading_rad: f64,
    pub curvature_per_m: f64,
}

/// Longest sub-step of the arc-length table [m of chord] (at most
/// [`ARC_SUB_MAX`] per knot interval, five Gauss points each). The speed is
/// smooth inside a knot interval, so the table is exact to rounding however
/// the interval is split; the sub-steps serve the inversion in
/// [`FittedCurve::resample`], whose cubic error falls with the fourth power
/// of their length (within ~1e-8 m at this length: a judgement, checked by
/// the resampling test).
const ARC_SUB_M: f64 = 1.25;
const ARC_SUB_MAX: usize = 4;

impl FittedCurve {
    /// Fits a closed polyline with one knot per point and the half-gain
    /// wavelength `cutoff_m`. `None` if it cannot be fitted.
    pub fn fit(pts: &[[f64; 2]], cutoff_m: f64) -> Option<FittedCurve> {
        let n = pts.len();
        let mut t = Vec::with_capacity(n);
        let mut acc = 0.0;
        for i in 0..n {
            t.push(acc);
            let j = (i + 1) % n;
            acc += ((pts[j][0] - pts[i][0]).powi(2) + (pts[j][1] - pts[i][1]).powi(2)).sqrt();
        }
        let period = acc;
        let h = period / n as f64;
        let lambda = penalty_for_cutoff(cutoff_m, h, 1.0);
        let fit = PeriodicFit::new(&t, period, n, lambda)?;
        let xs: Vec<f64> = pts.iter().map(|p| p[0]).collect();
        let ys: Vec<f64> = pts.iter().map(|p| p[1]).collect();
        let mut curve = FittedCurve {
            x: fit.fit(&xs),
            y: fit.fit(&ys),
            period,
            params: t,
            grid_s: Vec::new(),
            grid_speed: Vec::new(),
        };
        let sub = ((h / ARC_SUB_M).ceil() as usize).clamp(1, ARC_SUB_MAX);
        let steps = n * sub;
        let dt = period / steps as f64;
        let mut grid_s = Vec::with_capacity(steps + 1);
        grid_s.push(0.0);
        for g in 0..steps {
            let a = g as f64 * dt;
            grid_s.push(grid_s[g] + curve.arc(a, a + dt));
        }
        let mut grid_speed: Vec<f64> = (0..steps).map(|g| curve.speed(g as f64 * dt)).collect();
        grid_speed.push(grid_speed[0]);
        curve.grid_s = grid_s;
        curve.grid_speed = grid_speed;
        Some(curve)
    }

    /// The chord-length parameter of the i-th of `n` evenly fitted points.
    fn dt(&self) -> f64 {
        self.period / (self.grid_s.len() - 1) as f64
    }

    /// Arc length of the curve [m].
    pub fn length_m(&self) -> f64 {
        self.grid_s[self.grid_s.len() - 1]
    }

    fn speed(&self, t: f64) -> f64 {
        let (dx, dy) = PeriodicSpline::slopes(&self.x, &self.y, t);
        (dx * dx + dy * dy).sqrt()
    }

    /// Arc length from `a` to `b` (close together: within a sub-step or a few).
    fn arc(&self, a: f64, b: f64) -> f64 {
        let h = b - a;
        GAUSS5
            .iter()
            .map(|&(u, w)| w * self.speed(a + u * h))
            .sum::<f64>()
            * h
    }

    /// Arc length at parameter `t` ∈ [0, period).
    fn s_of_t(&self, t: f64) -> f64 {
        let dt = self.dt();
        // `as usize` is the floor here (0 below zero), without a call to `floor`.
        let g = ((t / dt) as usize).min(self.grid_s.len() - 2);
        self.grid_s[g] + self.arc(g as f64 * dt, t)
    }

    /// Position, first and second derivatives at parameter `t`.
    fn eval(&self, t: f64) -> ([f64; 2], [f64; 2], [f64; 2]) {
        let ((x, dx, ddx), (y, dy, ddy)) = PeriodicSpline::eval_pair(&self.x, &self.y, t);
        ([x, y], [dx, dy], [ddx, ddy])
    }

    /// Offset of a point from the curve at parameter `t`, along its left normal [m],
    /// and its distance from it.
    fn offset_of(&self, t: f64, p: [f64; 2]) -> (f64, f64) {
        let (c, d, _) = self.eval(t);
        let v = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-12);
        let (ex, ey) = (p[0] - c[0], p[1] - c[1]);
        ((-d[1] * ex + d[0] * ey) / v, (ex * ex + ey * ey).sqrt())
    }

    /// `count` samples evenly spaced in arc length over one lap of the curve,
    /// with heading and curvature from the spline's derivatives.
    pub fn resample(&self, count: usize) -> Vec<CurveSample> {
        let mut heading_prev = None;
        self.sample_params(count)
            .map(|(s, t)| self.sample_at(s, t, &mut heading_prev))
            .collect()
    }

    /// The arc length and parameter of each of `count` samples evenly spaced
    /// in arc length over one lap.
    fn sample_params(&self, count: usize) -> impl Iterator<Item = (f64, f64)> + '_ {
        let length = self.length_m();
        let spacing = length / count as f64;
        let dt = self.dt();
        let last = self.grid_s.len() - 2;
        let mut j = 0usize;
        (0..count).map(move |k| {
            let target = k as f64 * spacing;
            while j < last && self.grid_s[j + 1] <= target {
                j += 1;
            }
            // t(s) over the sub-step by the cubic Hermite interpolant of its ends,
            // whose slopes dt/ds are the inverse speeds there: the sub-step is a
            // quarter of a knot interval, where the speed varies smoothly and
            // little, so this is within ~1e-8 m of the arc length's inverse.
            let a = j as f64 * dt;
            let h = (self.grid_s[j + 1] - self.grid_s[j]).max(1e-12);
            let u = ((target - self.grid_s[j]) / h).clamp(0.0, 1.0);
            let m0 = h / self.grid_speed[j].max(1e-9);
            let m1 = h / self.grid_speed[j + 1].max(1e-9);
            let (u2, u3) = (u * u, u * u * u);
            let ti = a + (-2.0 * u3 + 3.0 * u2) * dt + (u3 - 2.0 * u2 + u) * m0 + (u3 - u2) * m1;
            (target, ti)
        })
    }

    /// The sample at arc length `s_m` and parameter `t`, its heading
    /// continued from the previous sample's.
    fn sample_at(&self, s_m: f64, t: f64, heading_prev: &mut Option<f64>) -> CurveSample {
        let (p, d, dd) = self.eval(t);
        let (heading_rad, curvature_per_m) = turning(d, dd, heading_prev);
        CurveSample {
            s_m,
            x_m: p[0],
            y_m: p[1],
            heading_rad,
            curvature_per_m,
        }
    }

    /// The position at parameter `t`: the bits of [`FittedCurve::eval`]'s.
    fn position(&self, t: f64) -> [f64; 2] {
        let (x, y) = PeriodicSpline::values_pair(&self.x, &self.y, t);
        [x, y]
    }
}

/// Heading and curvature of a curve from its first and second derivatives,
/// the heading continued from the previous one.
fn turning(d: [f64; 2], dd: [f64; 2], heading_prev: &mut Option<f64>) -> (f64, f64) {
    let v2 = d[0] * d[0] + d[1] * d[1];
    let raw = d[1].atan2(d[0]);
    let heading = match *heading_prev {
        None => raw,
        Some(prev) => prev + wrap_to_pi(raw - prev),
    };
    *heading_prev = Some(heading);
    let curvature = (d[0] * dd[1] - d[1] * dd[0]) / (v2 * v2.sqrt()).max(1e-12);
    (heading, curvature)
}

/// Total heading change over a closed run of samples (from the last back to the first).
fn total_turn(samples: &[CurveSample]) -> f64 {
    let last = samples[samples.len() - 1].heading_rad;
    last + wrap_to_pi(samples[0].heading_rad - last) - samples[0].heading_rad
}

impl Circuit {
    /// Reads a circuit file with the built-in settings.
    pub fn from_csv(file: &str, text: &str) -> Result<Circuit, ParamError> {
        Self::from_csv_with(file, text, CircuitSettings::builtin())
    }

    /// Reads a circuit file: parse, check, fit, resample.
    pub fn from_csv_with(
        file: &str,
        text: &str,
        settings: CircuitSettings,
    ) -> Result<Circuit, ParamError> {
        let rows = parse_rows(file, text, &["x_m", "y_m", "w_tr_right_m", "w_tr_left_m"])?;
        for r in &rows {
            for (k, name) in [(2, "w_tr_right_m"), (3, "w_tr_left_m")] {
                let w = r.values[k];
                if !(w > 0.0 && w <= MAX_WIDTH_M) {
                    return Err(ParamError::invalid(
                        file,
                        name,
                        format!(
                            "row {}: width {w} m must be positive and at most {MAX_WIDTH_M} m",
                            r.line
                        ),
                    ));
                }
            }
        }
        let (pts, lines, duplicates) = closed_polyline(file, &rows)?;
        // Widths of the kept points, by line number.
        let widths: Vec<(f64, f64)> = {
            let mut by_line = rows.iter().peekable();
            lines
                .iter()
                .map(|&l| {
                    while by_line.peek().is_some_and(|r| r.line < l) {
                        by_line.next();
                    }
                    let r = by_line.peek().expect("every kept line is a row");
                    (r.values[2], r.values[3])
                })
                .collect()
        };
        let name = file_stem(file);
        Self::fit(file, &name, &pts, &lines, &widths, duplicates, settings)
    }

    fn fit(
        file: &str,
        name: &str,
        pts: &[[f64; 2]],
        lines: &[usize],
        widths: &[(f64, f64)],
        duplicates: usize,
        settings: CircuitSettings,
    ) -> Result<Circuit, ParamError> {
        let n = pts.len();
        let curve = FittedCurve::fit(pts, settings.smoothing.cutoff_wavelength_m)
            .ok_or_else(|| ParamError::invalid(file, "rows", "the centre line cannot be fitted"))?;
        let length = curve.length_m();

        // Offsets of the survey points from the fitted line (left positive), at the arc
        // length of each point's parameter.
        let mut edge: Vec<(f64, f64, f64)> = Vec::with_capacity(n);
        let mut worst = (0.0_f64, 0usize);
        let mut sum_sq = 0.0;
        for (i, p) in pts.iter().enumerate() {
            let ti = curve.params[i];
            let (normal, dist) = curve.offset_of(ti, *p);
            sum_sq += dist * dist;
            if dist > worst.0 {
                worst = (dist, i);
            }
            let (wr, wl) = widths[i];
            edge.push((curve.s_of_t(ti), wl + normal, wr - normal));
        }
        if worst.0 > settings.smoothing.max_offset_m {
            return Err(ParamError::invalid(
                file,
                "rows",
                format!(
                    "row {}: the smoothed centre line passes {:.2} m from this point (more than \
                     smoothing.max_offset_m = {} m): the survey has a jump or a kink no road has",
                    lines[worst.1], worst.0, settings.smoothing.max_offset_m
                ),
            ));
        }
        for (k, &(_, wl, wr)) in edge.iter().enumerate() {
            if !(wl > 0.0 && wr > 0.0) {
                return Err(ParamError::invalid(
                    file,
                    "rows",
                    format!(
                        "row {}: the smoothed centre line passes outside the road there \
                         (edges at {wl:.2} m left, {wr:.2} m right)",
                        lines[k]
                    ),
                ));
            }
        }

        // Resample by arc length; the edges linear in s between survey points (periodic).
        let steps = ((length / TABLE_SPACING_M).round() as usize).max(n);
        let spacing = length / steps as f64;
        let samples = curve.resample(steps);
        let mut table = Vec::with_capacity(steps);
        let mut e = 0usize;
        for c in &samples {
            let target = c.s_m;
            while e + 1 < n && edge[e + 1].0 <= target {
                e += 1;
            }
            let (s0, l0, r0) = edge[e];
            let (s1, l1, r1) = if e + 1 < n {
                edge[e + 1]
            } else {
                (edge[0].0 + length, edge[0].1, edge[0].2)
            };
            let f = ((target - s0) / (s1 - s0).max(1e-12)).clamp(0.0, 1.0);
            table.push(CentrePoint {
                s_m: target,
                x_m: c.x_m,
                y_m: c.y_m,
                heading_rad: c.heading_rad,
                curvature_per_m: c.curvature_per_m,
                width_left_m: l0 + f * (l1 - l0),
                width_right_m: r0 + f * (r1 - r0),
            });
        }
        let turn = total_turn(&samples);
        if (turn.abs() - std::f64::consts::TAU).abs() > 0.5 {
            return Err(ParamError::invalid(
                file,
                "rows",
                format!(
                    "the line turns {:.0}° over a lap, not ±360°: it is not a simple closed circuit",
                    turn.to_degrees()
                ),
            ));
        }
        let fit_report = FitReport {
            points: n,
            duplicates_skipped: duplicates,
            max_offset_m: worst.0,
            rms_offset_m: (sum_sq / n as f64).sqrt(),
            cutoff_wavelength_m: settings.smoothing.cutoff_wavelength_m,
        };
        Ok(Circuit {
            name: name.to_string(),
            table,
            spacing_m: spacing,
            length_m: length,
            turn_rad: std::f64::consts::TAU * turn.signum(),
            settings,
            fit: fit_report,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Lap length of the fitted centre line [m].
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// Spacing of the table [m].
    pub fn spacing_m(&self) -> f64 {
        self.spacing_m
    }

    /// The closed table (`s` from 0 up to one spacing short of the lap).
    pub fn table(&self) -> &[CentrePoint] {
        &self.table
    }

    pub fn settings(&self) -> &CircuitSettings {
        &self.settings
    }

    pub fn fit_report(&self) -> &FitReport {
        &self.fit
    }

    /// The environment sections of this circuit are driven in.
    pub fn environment(&self) -> &Environment {
        &self.settings.environment
    }

    /// The same circuit in another environment.
    pub fn with_environment(
        &self,
        file: &str,
        environment: Environment,
    ) -> Result<Circuit, ParamError> {
        environment.validate(file, "environment")?;
        let mut c = self.clone();
        c.settings.environment = environment;
        Ok(c)
    }

    /// Total heading change over a lap [rad]: +2π anticlockwise, −2π clockwise.
    pub fn turn_rad(&self) -> f64 {
        self.turn_rad
    }

    /// The lap and table index of unwrapped table index `k`: `k` divided by
    /// the table's length, rounding down, and the remainder. Projections walk
    /// the first laps, so those are found without a division.
    #[inline]
    fn lap_and_index(&self, k: i64) -> (i64, usize) {
        let n = self.table.len() as i64;
        if (0..n).contains(&k) {
            (0, k as usize)
        } else if (n..2 * n).contains(&k) {
            (1, (k - n) as usize)
        } else {
            (k.div_euclid(n), k.rem_euclid(n) as usize)
        }
    }

    /// Table point `k` of the unwrapped lap (any integer: whole laps on add 2π·turns).
    fn point_unwrapped(&self, k: i64) -> CentrePoint {
        let (lap, index) = self.lap_and_index(k);
        let p = self.table[index];
        CentrePoint {
            s_m: k as f64 * self.spacing_m,
            heading_rad: p.heading_rad + lap as f64 * self.turn_rad,
            ..p
        }
    }

    /// Centre-line point at lap position `s` (any real: it wraps).
    pub fn point_at(&self, s_m: f64) -> CentrePoint {
        let f = s_m / self.spacing_m;
        // Truncation is the floor for f ≥ 0 (the common case; no call to `floor`).
        let k = if (0.0..4.0e15).contains(&f) {
            (f as i64) as f64
        } else {
            f.floor()
        };
        let t = f - k;
        let a = self.point_unwrapped(k as i64);
        let b = self.point_unwrapped(k as i64 + 1);
        let lerp = |p: f64, q: f64| p + t * (q - p);
        CentrePoint {
            s_m: rem_euclid_near(s_m, self.length_m),
            x_m: lerp(a.x_m, b.x_m),
            y_m: lerp(a.y_m, b.y_m),
            heading_rad: lerp(a.heading_rad, b.heading_rad),
            curvature_per_m: lerp(a.curvature_per_m, b.curvature_per_m),
            width_left_m: lerp(a.width_left_m, b.width_left_m),
            width_right_m: lerp(a.width_right_m, b.width_right_m),
        }
    }

    /// World position of lap position `s`, offset `n` to the left [m].
    pub fn world_at(&self, s_m: f64, n_m: f64) -> (f64, f64) {
        self.point_at(s_m).world_at(n_m)
    }

    /// Smallest and largest total road width [m].
    pub fn width_range_m(&self) -> (f64, f64) {
        self.table
            .iter()
            .fold((f64::INFINITY, 0.0_f64), |(lo, hi), p| {
                let w = p.width_left_m + p.width_right_m;
                (lo.min(w), hi.max(w))
            })
    }

    /// Projects a world position onto the closed centre line: lap position
    /// `s` (unwrapped relative to the hint, so a sequence of nearby points
    /// gives a continuous s) and offset `n`. `hint` is an unwrapped table index.
    pub fn project(&self, x_m: f64, y_m: f64, hint: &mut i64) -> (f64, f64) {
        let d2 = |k: i64| {
            let p = &self.table[self.lap_and_index(k).1];
            (p.x_m - x_m).powi(2) + (p.y_m - y_m).powi(2)
        };
        let mut k = *hint;
        let mut best = d2(k);
        loop {
            let ahead = d2(k + 1);
            if ahead < best {
                k += 1;
                best = ahead;
                continue;
            }
            let behind = d2(k - 1);
            if behind < best {
                k -= 1;
                best = behind;
            } else {
                break;
            }
        }
        *hint = k;
        let p = self.point_unwrapped(k);
        let (c, sn) = (p.heading_rad.cos(), p.heading_rad.sin());
        let (dx, dy) = (x_m - p.x_m, y_m - p.y_m);
        let along = dx * c + dy * sn;
        let across = -dx * sn + dy * c;
        let kappa = p.curvature_per_m;
        (
            p.s_m + along / (1.0 - kappa * across).max(0.2),
            across + 0.5 * kappa * along * along,
        )
    }

    /// The table index nearest a world position (a search of the whole lap: for a start).
    pub fn nearest_index(&self, x_m: f64, y_m: f64) -> i64 {
        let mut best = (f64::INFINITY, 0usize);
        for (i, p) in self.table.iter().enumerate() {
            let d = (p.x_m - x_m).powi(2) + (p.y_m - y_m).powi(2);
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1 as i64
    }

    /// The corners, found from the averaged curvature: where the averaged
    /// radius is below `corners.max_radius_m`, same-hand stretches closer than
    /// `merge_gap_m` joined, kept if they turn at least `min_heading_change_deg`.
    pub fn corners(&self) -> Vec<Corner> {
        let rule = &self.settings.corners;
        let n = self.table.len();
        let k: Vec<f64> = self.table.iter().map(|p| p.curvature_per_m).collect();
        // Moving average over the window (periodic), by a running sum.
        let half = ((0.5 * rule.filter_window_m / self.spacing_m).round() as usize).min(n / 2);
        let mut avg = vec![0.0; n];
        let mut sum: f64 = (0..=2 * half).map(|d| k[(d + n - half) % n]).sum();
        let count = (2 * half + 1) as f64;
        for i in 0..n {
            avg[i] = sum / count;
            sum += k[(i + half + 1) % n] - k[(i + n - half) % n];
        }
        let threshold = 1.0 / rule.max_radius_m;
        let sign_at = |i: usize| {
            if avg[i] >= threshold {
                1
            } else if avg[i] <= -threshold {
                -1
            } else {
                0
            }
        };
        // Start the scan at a straight point so no run is cut by the scan's start.
        let Some(start) = (0..n).find(|&i| sign_at(i) == 0) else {
            return Vec::new(); // all corner: a circle has no corners to number
        };
        let mut runs: Vec<(usize, usize, i32)> = Vec::new(); // unwrapped [from, to), sign
        let mut i = start;
        while i < start + n {
            let sg = sign_at(i % n);
            if sg == 0 {
                i += 1;
                continue;
            }
            let from = i;
            while i < start + n && sign_at(i % n) == sg {
                i += 1;
            }
            runs.push((from, i, sg));
        }
        // Merge same-hand runs separated by a short gap.
        let gap = (rule.merge_gap_m / self.spacing_m).round() as usize;
        let mut merged: Vec<(usize, usize, i32)> = Vec::new();
        for r in runs {
            match merged.last_mut() {
                Some(last) if last.2 == r.2 && r.0 - last.1 <= gap => last.1 = r.1,
                _ => merged.push(r),
            }
        }
        if merged.len() > 1 {
            let (first, last) = (merged[0], merged[merged.len() - 1]);
            if first.2 == last.2 && first.0 + n - last.1 <= gap {
                // The last run goes on round the lap into the first.
                merged.pop();
                merged[0] = (last.0, first.1 + n, first.2);
            }
        }
        let mut corners: Vec<Corner> = merged
            .into_iter()
            .filter_map(|(from, to, sg)| {
                let turn: f64 = (from..to).map(|i| k[i % n]).sum::<f64>() * self.spacing_m;
                if turn.abs().to_degrees() < rule.min_heading_change_deg {
                    return None;
                }
                let (apex, kmax) = (from..to)
                    .map(|i| (i, k[i % n].abs()))
                    .fold((from, 0.0), |b, c| if c.1 > b.1 { c } else { b });
                let from_m = (from % n) as f64 * self.spacing_m;
                Some(Corner {
                    number: 0,
                    from_m,
                    to_m: from_m + (to - from) as f64 * self.spacing_m,
                    apex_m: (apex % n) as f64 * self.spacing_m,
                    direction: if sg > 0 { Side::Left } else { Side::Right },
                    min_radius_m: 1.0 / kmax.max(1e-9),
                    heading_change_deg: turn.to_degrees(),
                })
            })
            .collect();
        corners.sort_by(|a, b| a.from_m.total_cmp(&b.from_m));
        for (i, c) in corners.iter_mut().enumerate() {
            c.number = i + 1;
        }
        corners
    }

    /// Sector boundaries on the lap: half-way between consecutive corners
    /// (lap positions in (0, L), increasing). One sector per corner, the start
    /// line splitting the sector it falls in.
    pub fn sector_lines_m(&self) -> Vec<f64> {
        let c = self.corners();
        if c.len() < 2 {
            return Vec::new();
        }
        let l = self.length_m;
        let mut lines: Vec<f64> = (0..c.len())
            .map(|i| {
                let a = &c[i];
                let b = &c[(i + 1) % c.len()];
                let b_from = if i + 1 == c.len() {
                    b.from_m + l
                } else {
                    b.from_m
                };
                (0.5 * (a.to_m + b_from)).rem_euclid(l)
            })
            .filter(|&s| s > 1.0 && s < l - 1.0)
            .collect();
        lines.sort_by(f64::total_cmp);
        lines.dedup_by(|a, b| (*a - *b).abs() < 1.0);
        lines
    }

    /// Checks a section window and returns it with `to` unwrapped (from ≤ to ≤ from + L).
    pub fn check_section(&self, file: &str, spec: &SectionSpec) -> Result<(f64, f64), ParamError> {
        let l = self.length_m;
        let (from, mut to) = (spec.from_m, spec.to_m);
        if !(from.is_finite() && (0.0..l).contains(&from)) {
            return Err(ParamError::invalid(
                file,
                "from_m",
                format!("{from} m is outside the lap [0, {l:.1}) m"),
            ));
        }
        if !(to.is_finite() && to >= 0.0 && to <= from + l) {
            return Err(ParamError::invalid(
                file,
                "to_m",
                format!(
                    "{to} m is outside the lap: give 0 ≤ to_m ≤ from_m + {l:.1} m (a section \
                     that wraps past the start line may give to_m below from_m)"
                ),
            ));
        }
        if to <= from {
            to += l; // wraps past the start line
        }
        if to - from < 10.0 {
            return Err(ParamError::invalid(
                file,
                "to_m",
                format!("the section is {:.1} m long: at least 10 m", to - from),
            ));
        }
        if let Some(b) = spec.point_b_m {
            let b_unwrapped = if b < from { b + l } else { b };
            if !(b.is_finite() && b_unwrapped > from && b_unwrapped < to) {
                return Err(ParamError::invalid(
                    file,
                    "point_b_m",
                    format!("{b} m does not lie inside the section"),
                ));
            }
        }
        Ok((from, to))
    }

    /// The section `[from_m, to_m]` as a track whose s starts at A (= `from_m`).
    /// Its timing lines are this circuit's sector lines inside the section.
    pub fn section(&self, file: &str, spec: &SectionSpec) -> Result<Track, ParamError> {
        let (from, to) = self.check_section(file, spec)?;
        let l = self.length_m;
        let i0 = (from / self.spacing_m).round() as i64;
        let i1 = (to / self.spacing_m).round() as i64;
        // The table goes on past C, so that the car is projected right across it.
        let margin = (60.0 / self.spacing_m).round() as i64;
        let table: Vec<CentrePoint> = (i0..=i1 + margin)
            .map(|k| {
                let p = self.point_unwrapped(k);
                CentrePoint {
                    s_m: (k - i0) as f64 * self.spacing_m,
                    ..p
                }
            })
            .collect();
        let from_m = i0 as f64 * self.spacing_m;
        let point_c = (i1 - i0) as f64 * self.spacing_m;
        let point_b = match spec.point_b_m {
            Some(b) => {
                let b = if b < from { b + l } else { b };
                (b - from_m).clamp(self.spacing_m, point_c - self.spacing_m)
            }
            None => 0.5 * point_c,
        };
        let timing_lines_m: Vec<f64> = self
            .sector_lines_m()
            .into_iter()
            .flat_map(|s| [s, s + l])
            .map(|s| s - from_m)
            .filter(|&s| s > 1.0 && s < point_c - 1.0)
            .collect::<Vec<_>>();
        let mut timing_lines_m = timing_lines_m;
        timing_lines_m.sort_by(f64::total_cmp);
        let time_cap_s = (point_c / self.settings.sections.min_average_speed_ms + 10.0).min(3600.0);
        let layout = SectionLayout {
            name: {
                let end = from_m + point_c;
                let end = if end > l + 1e-6 { end - l } else { end };
                format!("{} {:.0}–{:.0} m", self.name, from_m, end)
            },
            environment: self.settings.environment.clone(),
            point_b_m: point_b,
            point_c_m: point_c,
            time_cap_s,
            gate_limit_m: None,
            timing_lines_m,
            circuit: Some(CircuitWindow {
                circuit: self.name.clone(),
                lap_length_m: l,
                from_m,
                to_m: from_m + point_c,
            }),
        };
        Track::from_table(file, table, self.spacing_m, layout)
    }

    /// The whole lap from the start line back to it, as a track.
    pub fn lap(&self, file: &str) -> Result<Track, ParamError> {
        self.section(
            file,
            &SectionSpec {
                from_m: 0.0,
                to_m: self.length_m,
                point_b_m: None,
            },
        )
    }
}

/// `BrandsHatch` from `…/BrandsHatch.csv`.
fn file_stem(file: &str) -> String {
    let base = file.rsplit(['/', '\\']).next().unwrap_or(file);
    base.strip_suffix(".csv").unwrap_or(base).to_string()
}

/// A reference line round a circuit: its centre line, or a closed curve of
/// its own (a racing line) fitted as the centre line is, so that its
/// curvature comes from a spline and not from differences of noisy points.
#[derive(Debug, Clone)]
pub enum ReferenceLine {
    Centre,
    Curve { name: String, curve: FittedCurve },
}

/// Samples of a reference line with their places on the circuit: `(sample, s, n)`
/// ([`ReferenceLine::on_circuit`]).
pub type Placed = Vec<(CurveSample, f64, f64)>;

/// Sample spacing of a reference line along its own arc length [m].
const LINE_SAMPLE_M: f64 = 0.25;

impl ReferenceLine {
    pub fn name(&self) -> &str {
        match self {
            ReferenceLine::Centre => "centre line",
            ReferenceLine::Curve { name, .. } => name,
        }
    }

    /// A racing line in the racetrack-database format (`# x_m,y_m`, closed, in
    /// driving order), fitted with the circuit's line smoothing rule.
    pub fn from_raceline_csv(
        circuit: &Circuit,
        file: &str,
        text: &str,
    ) -> Result<ReferenceLine, ParamError> {
        let rows = parse_rows(file, text, &["x_m", "y_m"])?;
        let (pts, lines, _) = closed_polyline(file, &rows)?;
        Self::from_points(circuit, file, &file_stem(file), &pts, &lines)
    }

    /// A line given as offsets from the centre line: `# s_m,n_m` rows (s
    /// increasing within [0, L), n positive to the left).
    pub fn from_offsets_csv(
        circuit: &Circuit,
        file: &str,
        text: &str,
    ) -> Result<ReferenceLine, ParamError> {
        let rows = parse_rows(file, text, &["s_m", "n_m"])?;
        let l = circuit.length_m();
        for w in rows.windows(2) {
            if w[1].values[0] <= w[0].values[0] {
                return Err(ParamError::invalid(
                    file,
                    "s_m",
                    format!("row {}: s must increase", w[1].line),
                ));
            }
        }
        for r in &rows {
            let s = r.values[0];
            if !(0.0..l).contains(&s) {
                return Err(ParamError::invalid(
                    file,
                    "s_m",
                    format!("row {}: {s} m is outside the lap [0, {l:.1}) m", r.line),
                ));
            }
        }
        let pts: Vec<[f64; 2]> = rows
            .iter()
            .map(|r| {
                let (x, y) = circuit.world_at(r.values[0], r.values[1]);
                [x, y]
            })
            .collect();
        let lines: Vec<usize> = rows.iter().map(|r| r.line).collect();
        if pts.len() < MIN_POINTS {
            return Err(ParamError::invalid(
                file,
                "rows",
                format!(
                    "too few points: {} (a line needs at least {MIN_POINTS})",
                    pts.len()
                ),
            ));
        }
        Self::from_points(circuit, file, &file_stem(file), &pts, &lines)
    }

    /// Checks a closed line against the circuit (on the road, forward, once
    /// round) and fits it.
    fn from_points(
        circuit: &Circuit,
        file: &str,
        name: &str,
        pts: &[[f64; 2]],
        lines: &[usize],
    ) -> Result<ReferenceLine, ParamError> {
        let l = circuit.length_m();
        let mut hint = circuit.nearest_index(pts[0][0], pts[0][1]);
        let mut prev_s = f64::NEG_INFINITY;
        let first_s = circuit.project(pts[0][0], pts[0][1], &mut hint.clone()).0;
        for (k, p) in pts.iter().enumerate() {
            let (s, n) = circuit.project(p[0], p[1], &mut hint);
            let q = circuit.point_at(s);
            if n > q.width_left_m + 0.5 || -n > q.width_right_m + 0.5 {
                return Err(ParamError::invalid(
                    file,
                    "rows",
                    format!(
                        "row {}: the line is {:.1} m off the centre line there, outside the road",
                        lines[k],
                        n.abs()
                    ),
                ));
            }
            if s <= prev_s {
                return Err(ParamError::invalid(
                    file,
                    "rows",
                    format!(
                        "row {}: the line runs backwards along the circuit (is it in driving order?)",
                        lines[k]
                    ),
                ));
            }
            prev_s = s;
        }
        let span = prev_s - first_s;
        if !(span > 0.8 * l && span < l) {
            return Err(ParamError::invalid(
                file,
                "rows",
                format!(
                    "the line covers {span:.0} m of the {l:.0} m lap: it is not a line round this circuit"
                ),
            ));
        }
        let curve = FittedCurve::fit(pts, circuit.settings().smoothing.line_cutoff_wavelength_m)
            .ok_or_else(|| ParamError::invalid(file, "rows", "the line cannot be fitted"))?;
        Ok(ReferenceLine::Curve {
            name: name.to_string(),
            curve,
        })
    }

    /// Samples of the line every ~[`LINE_SAMPLE_M`] of its own length, each
    /// with its place on the circuit: `(sample, s, n)`, s increasing from the
    /// first sample at or past the start line, the sample's own arc length and
    /// heading continuous from there.
    pub fn on_circuit(&self, circuit: &Circuit) -> Placed {
        match self {
            ReferenceLine::Centre => circuit
                .table()
                .iter()
                .map(|p| {
                    (
                        CurveSample {
                            s_m: p.s_m,
                            x_m: p.x_m,
                            y_m: p.y_m,
                            heading_rad: p.heading_rad,
                            curvature_per_m: p.curvature_per_m,
                        },
                        p.s_m,
                        0.0,
                    )
                })
                .collect(),
            ReferenceLine::Curve { curve, .. } => Spots::of(curve, circuit).placed(curve),
        }
    }

    /// The same line kept at least `keep_m` inside each edge.
    ///
    /// Clamping the line to the edges would put kinks in it (curvature spikes
    /// that a QSS calculation reads as corners). Instead, if the line comes
    /// closer than `keep_m` anywhere, its offset from the middle of the road is
    /// scaled down everywhere by one factor, `(W/2 − k) / (W/2 − c)` of the
    /// local half-width W/2 with c the line's smallest clearance over the lap:
    /// the line keeps its shape, its closest point comes to k, and it stays as
    /// smooth as the road's widths. It is then fitted again with the line
    /// smoothing rule; smoothing rounds a tight apex inwards, so the clearance
    /// of the fit is measured and k raised by what it lost, a few times over.
    pub fn kept_inside(&self, circuit: &Circuit, keep_m: f64) -> ReferenceLine {
        self.kept_inside_placed(circuit, keep_m).0
    }

    /// [`ReferenceLine::kept_inside`] with the kept line's samples on the
    /// circuit ([`ReferenceLine::on_circuit`]), which it has found anyway.
    pub fn kept_inside_placed(&self, circuit: &Circuit, keep_m: f64) -> (ReferenceLine, Placed) {
        let ReferenceLine::Curve { name, curve } = self else {
            return (self.clone(), self.on_circuit(circuit));
        };
        // The refits are judged by their clearance alone: each line's
        // headings and curvatures are evaluated only for the line kept.
        let clearance_of = |spots: &Spots| {
            spots
                .samples
                .iter()
                .map(|&(_, s, n)| {
                    let q = circuit.point_at(s);
                    (q.width_left_m - n).min(q.width_right_m + n)
                })
                .fold(f64::INFINITY, f64::min)
        };
        let spots = Spots::of(curve, circuit);
        let clearance = clearance_of(&spots);
        if clearance >= keep_m {
            return (self.clone(), spots.placed(curve));
        }
        // Every metre of the line is enough for the refit.
        let stride = ((1.0 / LINE_SAMPLE_M).round() as usize).max(1);
        let mut target = keep_m;
        let mut best: Option<(FittedCurve, Spots)> = None;
        for _ in 0..5 {
            let pts: Vec<[f64; 2]> = spots
                .samples
                .iter()
                .step_by(stride)
                .map(|&(_, s, n)| {
                    let q = circuit.point_at(s);
                    let middle = 0.5 * (q.width_left_m - q.width_right_m);
                    let half = 0.5 * (q.width_left_m + q.width_right_m);
                    let n = if half > target {
                        let factor = (half - target) / (half - clearance).max(1e-6);
                        middle + (n - middle) * factor.clamp(0.0, 1.0)
                    } else {
                        middle
                    };
                    let (x, y) = q.world_at(n);
                    [x, y]
                })
                .collect();
            let Some(refit) =
                FittedCurve::fit(&pts, circuit.settings().smoothing.line_cutoff_wavelength_m)
            else {
                break;
            };
            let refit_spots = Spots::of(&refit, circuit);
            let got = clearance_of(&refit_spots);
            best = Some((refit, refit_spots));
            if got >= keep_m - 0.01 {
                break;
            }
            target += keep_m - got;
        }
        match best {
            Some((curve, spots)) => {
                let placed = spots.placed(&curve);
                let line = ReferenceLine::Curve {
                    name: name.clone(),
                    curve,
                };
                (line, placed)
            }
            // Not one refit could be made: the line as it was.
            None => (self.clone(), spots.placed(curve)),
        }
    }
}

/// A fitted line's samples every ~[`LINE_SAMPLE_M`] of its length, placed on
/// the circuit, before their headings and curvatures are evaluated: in the
/// order and with the `(sample, s, n)` of [`ReferenceLine::on_circuit`],
/// each sample's position and arc length already final.
struct Spots {
    samples: Placed,
    /// The curve's parameter of each sample.
    params: Vec<f64>,
    /// The first sample's index before the rotation to the start line.
    seam: usize,
}

impl Spots {
    fn of(curve: &FittedCurve, circuit: &Circuit) -> Spots {
        let count = ((curve.length_m() / LINE_SAMPLE_M).round() as usize).max(8);
        let mut params = Vec::with_capacity(count);
        let mut samples: Placed = Vec::with_capacity(count);
        let mut hint = None;
        for (s_line, t) in curve.sample_params(count) {
            let [x, y] = curve.position(t);
            let hint = hint.get_or_insert_with(|| circuit.nearest_index(x, y));
            let (s, n) = circuit.project(x, y, hint);
            let sample = CurveSample {
                s_m: s_line,
                x_m: x,
                y_m: y,
                heading_rad: 0.0,
                curvature_per_m: 0.0,
            };
            samples.push((sample, s, n));
            params.push(t);
        }
        // Rotate so that the samples start at the start line, s increasing from 0.
        let l = circuit.length_m();
        let base = samples[0].1.div_euclid(l) * l;
        for p in &mut samples {
            p.1 -= base;
        }
        let seam = samples
            .iter()
            .position(|p| p.1 >= l)
            .unwrap_or(samples.len());
        for p in &mut samples[seam..] {
            p.1 -= l;
        }
        samples.rotate_left(seam);
        params.rotate_left(seam);
        // Arc length from the first sample after the rotation.
        let length = curve.length_m();
        let d0 = samples[0].0.s_m;
        for p in &mut samples {
            p.0.s_m = rem_euclid_near(p.0.s_m - d0, length);
        }
        Spots {
            samples,
            params,
            seam,
        }
    }

    /// The samples with their headings and curvatures: the heading continued
    /// along the curve from its first sample, then across the seam of the
    /// rotation from the first sample at the start line.
    fn placed(self, curve: &FittedCurve) -> Placed {
        let Spots {
            mut samples,
            params,
            seam,
        } = self;
        let count = samples.len();
        let mut heading_prev = None;
        for k in 0..count {
            // The k-th sample along the curve sits at i after the rotation.
            let i = (k + count - seam) % count;
            let (_, d, dd) = curve.eval(params[i]);
            let (heading, curvature) = turning(d, dd, &mut heading_prev);
            samples[i].0.heading_rad = heading;
            samples[i].0.curvature_per_m = curvature;
        }
        let mut prev_h = samples[0].0.heading_rad;
        for p in &mut samples {
            p.0.heading_rad = prev_h + wrap_to_pi(p.0.heading_rad - prev_h);
            prev_h = p.0.heading_rad;
        }
        samples
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An oval of two straights and two half circles, surveyed every `step` m with
    /// a deterministic wobble, written in the racetrack-database format.
    pub(crate) fn oval_csv(radius: f64, straight: f64, step: f64, wobble: f64) -> String {
        let mut out = String::from("# x_m,y_m,w_tr_right_m,w_tr_left_m\n");
        let l = 2.0 * straight + std::f64::consts::TAU * radius;
        let n = (l / step).round() as usize;
        for i in 0..n {
            let s = i as f64 * l / n as f64;
            let (x, y, h) = if s < straight {
                (s, 0.0, 0.0)
            } else if s < straight + std::f64::consts::PI * radius {
                let a = (s - straight) / radius;
                (straight + radius * a.sin(), radius - radius * a.cos(), a)
            } else if s < 2.0 * straight + std::f64::consts::PI * radius {
                let u = s - straight - std::f64::consts::PI * radius;
                (straight - u, 2.0 * radius, std::f64::consts::PI)
            } else {
                let a = (s - 2.0 * straight - std::f64::consts::PI * radius) / radius;
                (
                    -radius * a.sin(),
                    radius + radius * a.cos(),
                    std::f64::consts::PI + a,
                )
            };
            let w = wobble * ((i * 7919 % 13) as f64 / 6.0 - 1.0);
            let (nx, ny) = (-h.sin(), h.cos());
            out.push_str(&format!("{},{},5.0,5.0\n", x + w * nx, y + w * ny));
        }
        out
    }

    #[test]
    fn oval_is_fitted_resampled_and_closed() {
        let c = Circuit::from_csv("oval.csv", &oval_csv(40.0, 200.0, 5.0, 0.0)).unwrap();
        let l = 400.0 + std::f64::consts::TAU * 40.0;
        assert!((c.length_m() - l).abs() < 0.5, "{} vs {l}", c.length_m());
        assert!((c.turn_rad() - std::f64::consts::TAU).abs() < 1e-9);
        // Mid-bend the radius is 40 m (smoothing rounds the entries, not the middle).
        let mid = c.point_at(200.0 + std::f64::consts::FRAC_PI_2 * 40.0);
        assert!(
            (1.0 / mid.curvature_per_m - 40.0).abs() < 1.0,
            "{}",
            1.0 / mid.curvature_per_m
        );
        // Widths stay 5 + 5 where the survey had no noise.
        let (lo, hi) = c.width_range_m();
        assert!(lo > 9.8 && hi < 10.2, "{lo}..{hi}");
        // Two corners, both left, about 180° each.
        let corners = c.corners();
        assert_eq!(corners.len(), 2, "{corners:?}");
        for k in &corners {
            assert_eq!(k.direction, Side::Left);
            assert!((k.heading_change_deg - 180.0).abs() < 10.0, "{k:?}");
            assert!((k.min_radius_m - 40.0).abs() < 3.0, "{k:?}");
        }
    }

    /// Resampling by arc length: a circle surveyed unevenly (2–8 m apart, so
    /// the fit's speed along its parameter varies) comes back evenly spaced
    /// to 1e-7 m, on its radius, with its curvature.
    #[test]
    fn a_fitted_circle_resamples_evenly_by_arc_length() {
        let r = 50.0;
        let n = 63;
        let pts: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                let x = i as f64 + 0.3 * if i % 2 == 0 { 1.0 } else { -1.0 };
                let a = std::f64::consts::TAU * x / n as f64;
                [r * a.cos(), r * a.sin()]
            })
            .collect();
        let curve = FittedCurve::fit(&pts, 1.0).unwrap();
        let count = 3000;
        let samples = curve.resample(count);
        let spacing = curve.length_m() / count as f64;
        let chord = 2.0 * r * (0.5 * spacing / r).sin();
        for w in samples.windows(2) {
            let d = ((w[1].x_m - w[0].x_m).powi(2) + (w[1].y_m - w[0].y_m).powi(2)).sqrt();
            assert!((d - chord).abs() < 1e-7, "{} vs {chord}", d);
        }
        for c in &samples {
            let radius = (c.x_m * c.x_m + c.y_m * c.y_m).sqrt();
            assert!((radius - r).abs() < 0.01, "{radius}");
            assert!(
                (c.curvature_per_m * r - 1.0).abs() < 0.01,
                "{}",
                c.curvature_per_m
            );
        }
    }

    #[test]
    fn noise_is_smoothed_but_the_road_kept() {
        let c = Circuit::from_csv("oval.csv", &oval_csv(40.0, 200.0, 5.0, 0.1)).unwrap();
        let f = c.fit_report();
        assert!(f.max_offset_m < 0.5, "{f:?}");
        // On the straights the curvature noise is small after smoothing.
        let worst = c
            .table()
            .iter()
            .filter(|p| p.s_m > 30.0 && p.s_m < 170.0)
            .map(|p| p.curvature_per_m.abs())
            .fold(0.0, f64::max);
        assert!(worst < 1.0 / 300.0, "straight curvature {worst}");
    }

    #[test]
    fn projection_and_sections_wrap_the_start_line() {
        let c = Circuit::from_csv("oval.csv", &oval_csv(40.0, 200.0, 5.0, 0.0)).unwrap();
        let l = c.length_m();
        let (x, y) = c.world_at(l - 5.0, 1.0);
        let mut hint = c.nearest_index(x, y);
        let (s, n) = c.project(x, y, &mut hint);
        assert!(((s.rem_euclid(l)) - (l - 5.0)).abs() < 0.01, "{s}");
        assert!((n - 1.0).abs() < 0.01, "{n}");
        let t = c
            .section(
                "oval.csv",
                &SectionSpec {
                    from_m: l - 50.0,
                    to_m: 100.0,
                    point_b_m: None,
                },
            )
            .unwrap();
        assert!((t.point_c_m() - 150.0).abs() < 0.2, "{}", t.point_c_m());
        // The section's s = 50 m is the circuit's start line.
        let (xa, ya) = t.world_at(50.0, 0.0);
        let p0 = c.point_at(0.0);
        assert!(((xa - p0.x_m).powi(2) + (ya - p0.y_m).powi(2)).sqrt() < 0.15);
        let lap = c.lap("oval.csv").unwrap();
        assert!((lap.point_c_m() - l).abs() < 0.1);
    }

    #[test]
    fn bad_files_are_refused_with_the_row() {
        let good = oval_csv(40.0, 200.0, 5.0, 0.0);
        let err = |text: &str| Circuit::from_csv("t.csv", text).unwrap_err().to_string();
        let few: String = good.lines().take(10).collect::<Vec<_>>().join("\n");
        assert!(err(&few).contains("too few points"), "{}", err(&few));
        let nan = good.replacen("5.0,5.0\n", "NaN,5.0\n", 3);
        let e = err(&nan);
        assert!(
            e.contains("t.csv") && e.contains("row 2") && e.contains("w_tr_right_m"),
            "{e}"
        );
        let neg = good.replacen(",5.0\n", ",-1.0\n", 4);
        assert!(err(&neg).contains("must be positive"), "{}", err(&neg));
        // Open: drop the last quarter of the points.
        let n = good.lines().count();
        let open: String = good.lines().take(n * 3 / 4).collect::<Vec<_>>().join("\n");
        assert!(err(&open).contains("open"), "{}", err(&open));
        // Self-intersecting: swap two points far apart.
        let mut lines: Vec<&str> = good.lines().collect();
        lines.swap(10, 60);
        let crossed = lines.join("\n");
        let e = err(&crossed);
        assert!(e.contains("crosses itself") || e.contains("hole"), "{e}");
        let header = good.replacen("w_tr_left_m", "w_left", 1);
        assert!(
            err(&header).contains("expected the columns"),
            "{}",
            err(&header)
        );
    }

    #[test]
    fn sections_outside_the_lap_are_refused() {
        let c = Circuit::from_csv("oval.csv", &oval_csv(40.0, 200.0, 5.0, 0.0)).unwrap();
        let l = c.length_m();
        for (from, to) in [(-1.0, 50.0), (l + 1.0, 50.0), (10.0, 2.0 * l), (10.0, 15.0)] {
            let e = c
                .section(
                    "s",
                    &SectionSpec {
                        from_m: from,
                        to_m: to,
                        point_b_m: None,
                    },
                )
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("from_m") || e.contains("to_m"),
                "{from}..{to}: {e}"
            );
        }
    }
}
