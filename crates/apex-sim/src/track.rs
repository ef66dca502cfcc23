//! The road: a centre line built from straights, clothoids and arcs, its
//! width and curbs, the reference points A, B, C, and the environment
//! (friction, air, wind).
//!
//! Geometry: the centre line starts at A = (0, 0) heading along +x. Curvature
//! is positive to the left (ISO 8855), so a right-hand corner has negative
//! curvature. The line is sampled every [`SAMPLE_SPACING_M`] into a table of
//! positions and headings, integrated from the curvature with the midpoint
//! rule (exact for arcs up to the sampling of the heading), which keeps the
//! chord error below 0.1 mm for radii above 10 m.
//!
//! Projection maps a world position to `(s, n)`: arc length along the centre
//! line and signed lateral offset (positive to the left of the direction of
//! travel).

use serde::{Deserialize, Serialize};

pub(crate) use crate::periodic::wrap_to_pi;
use crate::ParamError;

/// Spacing of the centre-line table [m].
pub const SAMPLE_SPACING_M: f64 = 0.1;

/// One piece of centre line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Segment {
    /// Zero curvature.
    Straight { length_m: f64 },
    /// Constant curvature [1/m] (positive = left).
    Arc { length_m: f64, curvature_per_m: f64 },
    /// Curvature changing linearly with arc length from start to end.
    Clothoid {
        length_m: f64,
        curvature_start_per_m: f64,
        curvature_end_per_m: f64,
    },
}

impl Segment {
    fn length(&self) -> f64 {
        match self {
            Segment::Straight { length_m }
            | Segment::Arc { length_m, .. }
            | Segment::Clothoid { length_m, .. } => *length_m,
        }
    }
    /// Curvature at distance `u` into the segment.
    fn curvature(&self, u: f64) -> f64 {
        match self {
            Segment::Straight { .. } => 0.0,
            Segment::Arc {
                curvature_per_m, ..
            } => *curvature_per_m,
            Segment::Clothoid {
                length_m,
                curvature_start_per_m,
                curvature_end_per_m,
            } => {
                curvature_start_per_m
                    + (curvature_end_per_m - curvature_start_per_m) * (u / length_m)
            }
        }
    }
    fn mirrored(&self) -> Segment {
        match self {
            Segment::Straight { length_m } => Segment::Straight {
                length_m: *length_m,
            },
            Segment::Arc {
                length_m,
                curvature_per_m,
            } => Segment::Arc {
                length_m: *length_m,
                curvature_per_m: -curvature_per_m,
            },
            Segment::Clothoid {
                length_m,
                curvature_start_per_m,
                curvature_end_per_m,
            } => Segment::Clothoid {
                length_m: *length_m,
                curvature_start_per_m: -curvature_start_per_m,
                curvature_end_per_m: -curvature_end_per_m,
            },
        }
    }
}

/// Which side of the road a curb is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    pub fn opposite(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}

/// A curb along part of the road edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Curb {
    pub side: Side,
    pub from_m: f64,
    pub to_m: f64,
}

/// Environment of the section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Environment {
    /// Road friction scale μ relative to the tyre data's reference surface [-].
    pub road_friction: f64,
    /// Ambient temperature [°C] (sets the air density; tyre temperature is neglected).
    pub air_temperature_c: f64,
    /// Air pressure [Pa].
    pub air_pressure_pa: f64,
    /// Wind speed [m/s].
    pub wind_speed_ms: f64,
    /// Direction the wind blows towards, in track coordinates (0 = along +x at A) [deg].
    pub wind_direction_deg: f64,
}

impl Environment {
    /// Air density from the ideal-gas law, ρ = p / (R T), R = 287.05 J/(kg K).
    pub fn air_density_kgm3(&self) -> f64 {
        self.air_pressure_pa / (287.05 * (self.air_temperature_c + 273.15))
    }

    /// Checks every field's range; `prefix` is the table's name in the file.
    pub fn validate(&self, file: &str, prefix: &str) -> Result<(), ParamError> {
        let bad = |field: &str, why: String| {
            Err(ParamError::invalid(file, &format!("{prefix}.{field}"), why))
        };
        let e = self;
        if !(e.road_friction.is_finite() && e.road_friction > 0.05 && e.road_friction <= 3.0) {
            return bad(
                "road_friction",
                format!("must lie in (0.05, 3], got {}", e.road_friction),
            );
        }
        if !(e.air_temperature_c.is_finite() && (-60.0..=60.0).contains(&e.air_temperature_c)) {
            return bad("air_temperature_c", "must lie in [-60, 60] °C".into());
        }
        if !(e.air_pressure_pa.is_finite() && (50_000.0..=120_000.0).contains(&e.air_pressure_pa)) {
            return bad("air_pressure_pa", "must lie in [50 000, 120 000] Pa".into());
        }
        if !(e.wind_speed_ms.is_finite() && (0.0..=60.0).contains(&e.wind_speed_ms)) {
            return bad("wind_speed_ms", "must lie in [0, 60] m/s".into());
        }
        if !e.wind_direction_deg.is_finite() {
            return bad("wind_direction_deg", "must be finite".into());
        }
        Ok(())
    }
}

fn validate_time_cap(file: &str, time_cap_s: f64) -> Result<(), ParamError> {
    if !(time_cap_s.is_finite() && time_cap_s > 0.0 && time_cap_s <= 3600.0) {
        return Err(ParamError::invalid(
            file,
            "time_cap_s",
            format!("must lie in (0, 3600] s, got {time_cap_s}"),
        ));
    }
    Ok(())
}

/// The track file's contents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackParams {
    pub name: String,
    /// Why the geometry is what it is (free text kept with the data).
    #[serde(default)]
    pub notes: String,
    /// Road width between the edges [m].
    pub width_m: f64,
    /// Width of a curb outside the edge [m] (drawn; curbs count as walls).
    pub curb_width_m: f64,
    /// Arc length of the mid-corner point B [m].
    pub point_b_m: f64,
    /// Arc length of the finish line C [m] (A is at 0).
    pub point_c_m: f64,
    /// Time cap: a run that has not crossed C by then is a violation [s].
    pub time_cap_s: f64,
    /// Largest offset of the CG from the centre line where it crosses B and C
    /// [m] (the paper's c2 gate); absent: only the road edges limit it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate_limit_m: Option<f64>,
    pub environment: Environment,
    pub segments: Vec<Segment>,
    #[serde(default)]
    pub curbs: Vec<Curb>,
}

/// A point of the centre-line table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CentrePoint {
    pub s_m: f64,
    pub x_m: f64,
    pub y_m: f64,
    /// Heading of the centre line [rad], continuous along the table (a closed
    /// circuit's turns by ±2π over a lap).
    pub heading_rad: f64,
    pub curvature_per_m: f64,
    /// Distance from the centre line to the left and right road edges [m].
    pub width_left_m: f64,
    pub width_right_m: f64,
}

impl CentrePoint {
    /// World position `n_m` to the left of this point, along the normal of
    /// its heading [m].
    #[inline]
    pub fn world_at(&self, n_m: f64) -> (f64, f64) {
        (
            self.x_m - n_m * self.heading_rad.sin(),
            self.y_m + n_m * self.heading_rad.cos(),
        )
    }
}

/// Position along the road.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPosition {
    /// Arc length along the centre line [m].
    pub s_m: f64,
    /// Lateral offset from the centre line, positive to the left [m].
    pub n_m: f64,
    /// Heading of the centre line there [rad].
    pub heading_rad: f64,
}

/// A built track, ready for projection: the centre line from A (s = 0) to a
/// little past C, its edges, the reference points and the environment.
///
/// It is built either from a segment file ([`Track::from_toml`], the paper's
/// corner) or as a section of a surveyed circuit
/// ([`crate::circuit::Circuit::section`]); the simulator sees no difference.
#[derive(Debug, Clone)]
pub struct Track {
    name: String,
    environment: Environment,
    table: Vec<CentrePoint>,
    /// Spacing of the table [m].
    spacing_m: f64,
    point_b_m: f64,
    point_c_m: f64,
    time_cap_s: f64,
    curb_width_m: f64,
    curbs: Vec<Curb>,
    /// Largest offset of the CG from the centre line where it crosses B and C
    /// [m]; `None`: only the road edges limit it.
    gate_limit_m: Option<f64>,
    /// Lines (arc lengths from A) whose crossing times a run records, in
    /// increasing order: sector boundaries.
    timing_lines_m: Vec<f64>,
    /// The segment file this track was built from, if it was.
    params: Option<TrackParams>,
    /// The track-limit check projects each tyre onto the centre line. A
    /// segment track (the paper's corner) keeps the linear estimate from the
    /// CG's offset and heading, exact enough on its mild curvature and the
    /// basis of its published numbers; near a tight hairpin's inner edge on a
    /// circuit (|κ n| close to 1) that estimate is far off.
    projects_tyres: bool,
    /// Where this section lies on its circuit, if it is one.
    circuit: Option<CircuitWindow>,
    /// The cosine and sine of each table point's heading, what
    /// [`Track::project`] turns by: computed once, not at every projection.
    heading_trig: HeadingTrig,
}

/// `(cos, sin)` of the headings of a centre-line table, point by point
/// (shared: a clone of the track does not copy it).
#[derive(Clone, Default)]
struct HeadingTrig(std::sync::Arc<[(f64, f64)]>);

impl HeadingTrig {
    fn of(table: &[CentrePoint]) -> HeadingTrig {
        HeadingTrig(
            table
                .iter()
                .map(|p| (p.heading_rad.cos(), p.heading_rad.sin()))
                .collect(),
        )
    }
}

impl std::fmt::Debug for HeadingTrig {
    /// Derived from the table: not repeated.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "HeadingTrig({} points)", self.0.len())
    }
}

/// The place of a section on its circuit.
#[derive(Debug, Clone, PartialEq)]
pub struct CircuitWindow {
    pub circuit: String,
    /// Lap length of the circuit [m].
    pub lap_length_m: f64,
    /// Arc length of A on the circuit [m]; the section's s is measured from here.
    pub from_m: f64,
    /// Arc length of C on the circuit, unwrapped (may exceed the lap length) [m].
    pub to_m: f64,
}

/// What a section built from a table needs besides the table.
#[derive(Debug, Clone, PartialEq)]
pub struct SectionLayout {
    pub name: String,
    pub environment: Environment,
    pub point_b_m: f64,
    pub point_c_m: f64,
    pub time_cap_s: f64,
    pub gate_limit_m: Option<f64>,
    pub timing_lines_m: Vec<f64>,
    pub circuit: Option<CircuitWindow>,
}

impl Track {
    /// Parses, validates and builds a track file. `file` names it in errors.
    pub fn from_toml(file: &str, text: &str) -> Result<Self, ParamError> {
        let p: TrackParams = toml::from_str(text).map_err(|e| ParamError::parse(file, e))?;
        Self::new(file, p)
    }

    /// Validates and builds.
    pub fn new(file: &str, params: TrackParams) -> Result<Self, ParamError> {
        let bad = |field: &str, why: String| Err(ParamError::invalid(file, field, why));
        if !(params.width_m.is_finite() && params.width_m > 1.0 && params.width_m < 50.0) {
            return bad(
                "width_m",
                format!("must lie in (1, 50) m, got {}", params.width_m),
            );
        }
        if !(params.curb_width_m.is_finite() && params.curb_width_m >= 0.0) {
            return bad(
                "curb_width_m",
                format!("must be ≥ 0, got {}", params.curb_width_m),
            );
        }
        if params.segments.is_empty() {
            return bad("segments", "needs at least one segment".into());
        }
        for (i, seg) in params.segments.iter().enumerate() {
            let len = seg.length();
            if !(len.is_finite() && len > 0.0 && len < 10_000.0) {
                return bad(
                    &format!("segments[{i}].length_m"),
                    format!("must lie in (0, 10 000) m, got {len}"),
                );
            }
            let (k0, k1) = (seg.curvature(0.0), seg.curvature(len));
            for k in [k0, k1] {
                if !(k.is_finite() && k.abs() < 1.0) {
                    return bad(
                        &format!("segments[{i}]"),
                        format!("curvature must be finite and |k| < 1/m, got {k}"),
                    );
                }
            }
        }
        let total: f64 = params.segments.iter().map(Segment::length).sum();
        if !(params.point_c_m.is_finite() && params.point_c_m > 0.0 && params.point_c_m < total) {
            return bad(
                "point_c_m",
                format!("must lie inside the centre line (0, {total:.1}) m"),
            );
        }
        if !(params.point_b_m.is_finite()
            && params.point_b_m > 0.0
            && params.point_b_m < params.point_c_m)
        {
            return bad("point_b_m", "must lie between A (0 m) and C".into());
        }
        validate_time_cap(file, params.time_cap_s)?;
        params.environment.validate(file, "environment")?;
        if let Some(g) = params.gate_limit_m {
            if !(g.is_finite() && g > 0.0 && g <= 0.5 * params.width_m) {
                return bad(
                    "gate_limit_m",
                    format!(
                        "must lie in (0, {}] m (half the road), got {g}",
                        0.5 * params.width_m
                    ),
                );
            }
        }
        for (i, c) in params.curbs.iter().enumerate() {
            if !(c.from_m.is_finite() && c.to_m.is_finite() && c.from_m < c.to_m) {
                return bad(&format!("curbs[{i}]"), "needs from_m < to_m".into());
            }
        }
        let table = build_table(&params.segments, 0.5 * params.width_m);
        Ok(Self::from_segments(params, table))
    }

    fn from_segments(params: TrackParams, table: Vec<CentrePoint>) -> Track {
        Track {
            heading_trig: HeadingTrig::of(&table),
            name: params.name.clone(),
            environment: params.environment.clone(),
            table,
            spacing_m: SAMPLE_SPACING_M,
            point_b_m: params.point_b_m,
            point_c_m: params.point_c_m,
            time_cap_s: params.time_cap_s,
            curb_width_m: params.curb_width_m,
            curbs: params.curbs.clone(),
            gate_limit_m: params.gate_limit_m,
            timing_lines_m: Vec::new(),
            params: Some(params),
            projects_tyres: false,
            circuit: None,
        }
    }

    /// A section from a centre-line table that starts at A (`s = 0`) and is
    /// evenly spaced by `spacing_m`. `file` names the source in errors.
    pub fn from_table(
        file: &str,
        table: Vec<CentrePoint>,
        spacing_m: f64,
        layout: SectionLayout,
    ) -> Result<Track, ParamError> {
        let bad = |field: &str, why: String| Err(ParamError::invalid(file, field, why));
        if table.len() < 2 || !(spacing_m.is_finite() && spacing_m > 0.0) {
            return bad("table", "needs at least two evenly spaced points".into());
        }
        let end = table[table.len() - 1].s_m;
        if !(layout.point_c_m.is_finite() && layout.point_c_m > 0.0 && layout.point_c_m < end) {
            return bad(
                "point_c_m",
                format!("must lie inside the centre line (0, {end:.1}) m"),
            );
        }
        if !(layout.point_b_m.is_finite()
            && layout.point_b_m > 0.0
            && layout.point_b_m < layout.point_c_m)
        {
            return bad("point_b_m", "must lie between A (0 m) and C".into());
        }
        validate_time_cap(file, layout.time_cap_s)?;
        layout.environment.validate(file, "environment")?;
        if layout
            .timing_lines_m
            .windows(2)
            .any(|w| w[0].partial_cmp(&w[1]) != Some(std::cmp::Ordering::Less))
            || layout
                .timing_lines_m
                .iter()
                .any(|&s| !(s > 0.0 && s < layout.point_c_m))
        {
            return bad(
                "timing_lines_m",
                "must increase strictly and lie between A and C".into(),
            );
        }
        Ok(Track {
            heading_trig: HeadingTrig::of(&table),
            name: layout.name,
            environment: layout.environment,
            table,
            spacing_m,
            point_b_m: layout.point_b_m,
            point_c_m: layout.point_c_m,
            time_cap_s: layout.time_cap_s,
            curb_width_m: 0.0,
            curbs: Vec::new(),
            gate_limit_m: layout.gate_limit_m,
            timing_lines_m: layout.timing_lines_m,
            params: None,
            projects_tyres: true,
            circuit: layout.circuit,
        })
    }

    /// The segment file this track was built from (`None` for a circuit section).
    pub fn params(&self) -> Option<&TrackParams> {
        self.params.as_ref()
    }

    /// Where this section lies on its circuit (`None` for a segment track).
    pub fn circuit(&self) -> Option<&CircuitWindow> {
        self.circuit.as_ref()
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn environment(&self) -> &Environment {
        &self.environment
    }

    /// The same track in another environment (friction, air, wind).
    pub fn with_environment(
        &self,
        file: &str,
        environment: Environment,
    ) -> Result<Track, ParamError> {
        environment.validate(file, "environment")?;
        let mut t = self.clone();
        if let Some(p) = &mut t.params {
            p.environment = environment.clone();
        }
        t.environment = environment;
        Ok(t)
    }

    /// The same track with another time cap [s].
    pub fn with_time_cap(&self, time_cap_s: f64) -> Result<Track, ParamError> {
        validate_time_cap(&self.name, time_cap_s)?;
        let mut t = self.clone();
        if let Some(p) = &mut t.params {
            p.time_cap_s = time_cap_s;
        }
        t.time_cap_s = time_cap_s;
        Ok(t)
    }

    /// Arc length of B from A [m].
    pub fn point_b_m(&self) -> f64 {
        self.point_b_m
    }

    /// Arc length of C (the finish line) from A [m].
    pub fn point_c_m(&self) -> f64 {
        self.point_c_m
    }

    /// A run that has not crossed C by then is a violation [s].
    pub fn time_cap_s(&self) -> f64 {
        self.time_cap_s
    }

    pub fn curbs(&self) -> &[Curb] {
        &self.curbs
    }

    pub fn curb_width_m(&self) -> f64 {
        self.curb_width_m
    }

    /// Largest offset of the CG from the centre line at B and C [m], if limited.
    pub fn gate_limit_m(&self) -> Option<f64> {
        self.gate_limit_m
    }

    /// Whether the track-limit check projects each tyre (see the field's doc).
    pub fn projects_tyres(&self) -> bool {
        self.projects_tyres
    }

    /// Lines whose crossing times a run records (arc lengths from A, increasing).
    pub fn timing_lines_m(&self) -> &[f64] {
        &self.timing_lines_m
    }

    /// The mirror image (left-hand ↔ right-hand): all curvatures and curb sides flipped.
    pub fn mirrored(&self) -> Track {
        if let Some(params) = &self.params {
            let mut p = params.clone();
            p.name = format!("{} (mirrored)", p.name);
            p.segments = p.segments.iter().map(Segment::mirrored).collect();
            for c in &mut p.curbs {
                c.side = c.side.opposite();
            }
            p.environment.wind_direction_deg = -p.environment.wind_direction_deg;
            let table = build_table(&p.segments, 0.5 * p.width_m);
            return Self::from_segments(p, table);
        }
        let mut t = self.clone();
        t.name = format!("{} (mirrored)", t.name);
        for q in &mut t.table {
            q.y_m = -q.y_m;
            q.heading_rad = -q.heading_rad;
            q.curvature_per_m = -q.curvature_per_m;
            std::mem::swap(&mut q.width_left_m, &mut q.width_right_m);
        }
        t.heading_trig = HeadingTrig::of(&t.table);
        for c in &mut t.curbs {
            c.side = c.side.opposite();
        }
        t.environment.wind_direction_deg = -t.environment.wind_direction_deg;
        t
    }

    /// Total length of the centre line [m].
    pub fn length_m(&self) -> f64 {
        self.table.last().map_or(0.0, |p| p.s_m)
    }

    /// Half the road width at A [m] (the whole road for a segment track).
    pub fn half_width_m(&self) -> f64 {
        let p = &self.table[0];
        0.5 * (p.width_left_m + p.width_right_m)
    }

    /// Distances to the left and right edges at arc length `s` [m].
    #[inline]
    pub fn widths_at(&self, s_m: f64) -> (f64, f64) {
        let (a, b, t) = self.bracket(s_m);
        (
            a.width_left_m + t * (b.width_left_m - a.width_left_m),
            a.width_right_m + t * (b.width_right_m - a.width_right_m),
        )
    }

    /// The centre-line table.
    pub fn centre_line(&self) -> &[CentrePoint] {
        &self.table
    }

    /// Spacing of the centre-line table [m].
    pub fn spacing_m(&self) -> f64 {
        self.spacing_m
    }

    /// The two table points around `s` and the fraction between them.
    #[inline]
    fn bracket(&self, s_m: f64) -> (&CentrePoint, &CentrePoint, f64) {
        let last = self.table.len() - 1;
        let f = (s_m / self.spacing_m).clamp(0.0, last as f64);
        // `as` truncates towards zero and saturates (NaN: 0): for every f the
        // same index as `f.floor() as usize`, without a call to `floor` (no SSE4.1).
        let i = (f as usize).min(last.saturating_sub(1));
        (&self.table[i], &self.table[(i + 1).min(last)], f - i as f64)
    }

    /// Centre-line point at arc length `s` (clamped to the line).
    pub fn point_at(&self, s_m: f64) -> CentrePoint {
        let (a, b, t) = self.bracket(s_m);
        let lerp = |p: f64, q: f64| p + t * (q - p);
        CentrePoint {
            s_m: lerp(a.s_m, b.s_m),
            x_m: lerp(a.x_m, b.x_m),
            y_m: lerp(a.y_m, b.y_m),
            heading_rad: lerp(a.heading_rad, b.heading_rad),
            curvature_per_m: lerp(a.curvature_per_m, b.curvature_per_m),
            width_left_m: lerp(a.width_left_m, b.width_left_m),
            width_right_m: lerp(a.width_right_m, b.width_right_m),
        }
    }

    /// World position of the point at arc length `s`, offset `n` to the left.
    pub fn world_at(&self, s_m: f64, n_m: f64) -> (f64, f64) {
        self.point_at(s_m).world_at(n_m)
    }

    /// Projects a world position on the centre line. `hint` is the table index
    /// of the previous projection (start with 0); it is updated, so a sequence
    /// of nearby positions projects in constant time.
    pub fn project(&self, x_m: f64, y_m: f64, hint: &mut usize) -> TrackPosition {
        let last = self.table.len() - 1;
        let d2 = |i: usize| {
            let p = &self.table[i];
            (p.x_m - x_m).powi(2) + (p.y_m - y_m).powi(2)
        };
        let mut i = (*hint).min(last);
        // Walk downhill in distance; the table is dense and the car moves less
        // than a few samples per step, so this converges in a handful of moves.
        // Each distance is computed once, and a walk that has moved one way
        // does not look back: the point it left is farther than where it is
        // (the same point as trying both neighbours at every move).
        let mut best = d2(i);
        let mut forward = false;
        while i < last {
            let d = d2(i + 1);
            if d < best {
                i += 1;
                best = d;
                forward = true;
            } else {
                break;
            }
        }
        if !forward {
            while i > 0 {
                let d = d2(i - 1);
                if d < best {
                    i -= 1;
                    best = d;
                } else {
                    break;
                }
            }
        }
        *hint = i;
        // Refine within the neighbouring chord by projecting on the local tangent.
        let p = &self.table[i];
        let (c, sn) = self.heading_trig.0[i];
        let dx = x_m - p.x_m;
        let dy = y_m - p.y_m;
        let along = dx * c + dy * sn;
        let across = -dx * sn + dy * c;
        // Curvature correction: on an arc the local tangent frame overestimates
        // the along-track distance by the factor (1 − k n).
        let k = p.curvature_per_m;
        let s = p.s_m + along / (1.0 - k * across).max(0.2);
        TrackPosition {
            s_m: s,
            n_m: across + 0.5 * k * along * along,
            heading_rad: p.heading_rad + k * along,
        }
    }

    /// Global projection (no hint): used once to start a run.
    pub fn project_global(&self, x_m: f64, y_m: f64) -> (TrackPosition, usize) {
        let mut best = 0;
        let mut best_d = f64::INFINITY;
        for (i, p) in self.table.iter().enumerate() {
            let d = (p.x_m - x_m).powi(2) + (p.y_m - y_m).powi(2);
            if d < best_d {
                best_d = d;
                best = i;
            }
        }
        let mut hint = best;
        (self.project(x_m, y_m, &mut hint), hint)
    }
}

/// Integrates the heading and position of the centre line.
///
/// Each sample interval is split at segment boundaries, so that within every
/// piece the curvature is linear in s: the heading (quadratic) is then exact
/// by Simpson's rule, and the position accurate to O(h⁵) per piece.
fn build_table(segments: &[Segment], half_width_m: f64) -> Vec<CentrePoint> {
    let total: f64 = segments.iter().map(Segment::length).sum();
    let n = (total / SAMPLE_SPACING_M).floor() as usize;
    let mut bounds = Vec::with_capacity(segments.len() + 1);
    let mut acc = 0.0;
    bounds.push(0.0);
    for seg in segments {
        acc += seg.length();
        bounds.push(acc);
    }
    // Curvature at s within a given segment, so a piece never mixes two segments.
    let curvature_at = |s: f64, seg_index: usize| {
        let seg = &segments[seg_index.min(segments.len() - 1)];
        seg.curvature((s - bounds[seg_index]).clamp(0.0, seg.length()))
    };
    let segment_of = |s: f64| {
        bounds
            .windows(2)
            .position(|w| s < w[1])
            .unwrap_or(segments.len() - 1)
    };
    let mut table = Vec::with_capacity(n + 1);
    let (mut x, mut y, mut heading) = (0.0_f64, 0.0_f64, 0.0_f64);
    table.push(CentrePoint {
        s_m: 0.0,
        x_m: 0.0,
        y_m: 0.0,
        heading_rad: 0.0,
        curvature_per_m: curvature_at(0.0, 0),
        width_left_m: half_width_m,
        width_right_m: half_width_m,
    });
    for i in 1..=n {
        let s_start = (i - 1) as f64 * SAMPLE_SPACING_M;
        let s_end = i as f64 * SAMPLE_SPACING_M;
        let mut a = s_start;
        while a < s_end {
            let k_index = segment_of(a);
            let b = bounds[k_index + 1].min(s_end).max(a);
            let h = b - a;
            if h <= 0.0 {
                break;
            }
            let k0 = curvature_at(a, k_index);
            let k1 = curvature_at(b, k_index);
            let km = 0.5 * (k0 + k1);
            // Heading at the midpoint and end of the piece (exact for linear curvature).
            let heading_mid = heading + h * (3.0 * k0 + k1) / 8.0;
            let heading_end = heading + h * (k0 + 4.0 * km + k1) / 6.0;
            x += h * (heading.cos() + 4.0 * heading_mid.cos() + heading_end.cos()) / 6.0;
            y += h * (heading.sin() + 4.0 * heading_mid.sin() + heading_end.sin()) / 6.0;
            heading = heading_end;
            a = b;
        }
        let k_end = curvature_at(s_end, segment_of(s_end - 1e-9));
        table.push(CentrePoint {
            s_m: s_end,
            x_m: x,
            y_m: y,
            heading_rad: heading,
            curvature_per_m: k_end,
            width_left_m: half_width_m,
            width_right_m: half_width_m,
        });
    }
    table
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle_track() -> Track {
        let r = 25.0;
        let p = TrackParams {
            name: "quarter circle".into(),
            notes: String::new(),
            width_m: 4.5,
            curb_width_m: 0.5,
            point_b_m: 10.0,
            point_c_m: 50.0,
            time_cap_s: 10.0,
            gate_limit_m: None,
            environment: Environment {
                road_friction: 1.0,
                air_temperature_c: 10.0,
                air_pressure_pa: 101_325.0,
                wind_speed_ms: 0.0,
                wind_direction_deg: 0.0,
            },
            segments: vec![
                Segment::Straight { length_m: 20.0 },
                Segment::Arc {
                    length_m: std::f64::consts::FRAC_PI_2 * r,
                    curvature_per_m: -1.0 / r,
                },
                Segment::Straight { length_m: 20.0 },
            ],
            curbs: vec![],
        };
        Track::new("test", p).unwrap()
    }

    #[test]
    fn arc_geometry_is_exact() {
        let t = circle_track();
        // After the quarter arc to the right the heading is −90°; 5 m into the exit
        // straight the position is (20 + R, −R − 5).
        let s = 20.0 + std::f64::consts::FRAC_PI_2 * 25.0 + 5.0;
        let p = t.point_at(s);
        assert!(
            (p.heading_rad + std::f64::consts::FRAC_PI_2).abs() < 1e-9,
            "{}",
            p.heading_rad
        );
        assert!((p.x_m - 45.0).abs() < 1e-6, "{}", p.x_m);
        assert!((p.y_m + 30.0).abs() < 1e-6, "{}", p.y_m);
    }

    #[test]
    fn projection_recovers_s_and_n() {
        let t = circle_track();
        for &(s, n) in &[
            (5.0, 1.0),
            (30.0, -1.5),
            (40.0, 2.0),
            (55.0, 0.3),
            (70.0, -0.7),
        ] {
            let (x, y) = t.world_at(s, n);
            let (pos, _) = t.project_global(x, y);
            assert!((pos.s_m - s).abs() < 5e-3, "s {s}: {}", pos.s_m);
            assert!((pos.n_m - n).abs() < 5e-3, "n {n}: {}", pos.n_m);
        }
    }

    #[test]
    fn mirror_flips_offsets() {
        let t = circle_track();
        let m = t.mirrored();
        let (x, y) = t.world_at(40.0, 1.0);
        let (p, _) = t.project_global(x, y);
        let (p2, _) = m.project_global(x, -y);
        assert!((p.s_m - p2.s_m).abs() < 1e-9);
        assert!((p.n_m + p2.n_m).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_geometry() {
        let mut p = circle_track().params().unwrap().clone();
        p.point_c_m = 1e6;
        let e = Track::new("bad.toml", p).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("point_c_m"), "{e}");
    }
}
