//! A reference line along a track: the line a closed-loop driver follows and
//! the quasi-steady-state lap time is computed on.
//!
//! The line is given as a lateral offset n(s) from the centre line (the
//! centre line itself is n ≡ 0). Its own geometry follows from the centre
//! line's by differential geometry of an offset curve: with the centre line's
//! tangent T, left normal N, heading θ and curvature κ, the line's point is
//! P = C + n N and, with ′ = d/ds,
//!
//! ```text
//! P′ = (1 − nκ) T + n′ N
//! P″ = (−2 n′κ − n κ′) T + ((1 − nκ) κ + n″) N
//! κ_P = (P′ × P″) / |P′|³,   dσ/ds = |P′|,   θ_P = θ + atan2(n′, 1 − nκ)
//! ```
//!
//! so the curvature of the line is exact wherever n is smooth (a spline),
//! with no numerical differentiation of a polyline.

use nalgebra::{Rotation2, Vector2};

use crate::circuit::{Circuit, Placed, ReferenceLine};
use crate::track::Track;

/// One sample of a reference line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinePoint {
    /// Arc length of the centre line from A (the track's s) [m].
    pub s_m: f64,
    /// Offset from the centre line, positive to the left [m].
    pub n_m: f64,
    pub x_m: f64,
    pub y_m: f64,
    /// Heading of the line [rad] (continuous).
    pub heading_rad: f64,
    /// Curvature of the line, positive to the left [1/m].
    pub curvature_per_m: f64,
    /// Arc length of the line itself from its point at A [m].
    pub distance_m: f64,
}

impl LinePoint {
    /// Signed distance of the world point `(x_m, y_m)` from the line's tangent
    /// here, positive to the left [m]: the lateral component of the point's
    /// position from this one, in the line's own frame.
    pub fn lateral_offset_of(&self, x_m: f64, y_m: f64) -> f64 {
        let from_here = Vector2::new(x_m - self.x_m, y_m - self.y_m);
        Rotation2::new(self.heading_rad)
            .inverse_transform_vector(&from_here)
            .y
    }
}

/// A reference line sampled every `spacing_m` of the centre line's s, from A
/// to the end of the track's table.
#[derive(Debug, Clone, PartialEq)]
pub struct LineProfile {
    pub name: String,
    pub spacing_m: f64,
    pub points: Vec<LinePoint>,
}

impl LineProfile {
    /// The line `offsets(s) = (n, dn/ds, d²n/ds²)` along `track`, every `spacing_m`.
    pub fn along(
        name: &str,
        track: &Track,
        spacing_m: f64,
        offsets: &dyn Fn(f64) -> (f64, f64, f64),
    ) -> LineProfile {
        let end = track.length_m();
        let count = (end / spacing_m).floor() as usize + 1;
        let mut points = Vec::with_capacity(count);
        let h = track.spacing_m().max(1e-3);
        let mut distance = 0.0;
        let mut prev: Option<(f64, f64)> = None;
        for i in 0..count {
            let s = i as f64 * spacing_m;
            let c = track.point_at(s);
            let (n, dn, ddn) = offsets(s);
            // κ′ by a central difference of the centre line's (continuous) curvature.
            let (sa, sb) = ((s - h).max(0.0), (s + h).min(end));
            let dk = if sb > sa {
                (track.point_at(sb).curvature_per_m - track.point_at(sa).curvature_per_m)
                    / (sb - sa)
            } else {
                0.0
            };
            let k = c.curvature_per_m;
            let a = 1.0 - n * k;
            let speed2 = a * a + dn * dn;
            let cross = a * (a * k + ddn) + dn * (2.0 * dn * k + n * dk);
            let curvature = cross / (speed2 * speed2.sqrt()).max(1e-12);
            let (x, y) = (
                c.x_m - n * c.heading_rad.sin(),
                c.y_m + n * c.heading_rad.cos(),
            );
            let ds_line = speed2.sqrt();
            if let Some((_, prev_rate)) = prev {
                distance += 0.5 * (prev_rate + ds_line) * spacing_m;
            }
            prev = Some((s, ds_line));
            points.push(LinePoint {
                s_m: s,
                n_m: n,
                x_m: x,
                y_m: y,
                heading_rad: c.heading_rad + dn.atan2(a),
                curvature_per_m: curvature,
                distance_m: distance,
            });
        }
        LineProfile {
            name: name.to_string(),
            spacing_m,
            points,
        }
    }

    /// A reference line round `circuit`, on an even grid of the centre line's
    /// s from the start line to `until_s` (past one lap it goes round again).
    pub fn on_lap(
        circuit: &Circuit,
        reference: &ReferenceLine,
        spacing_m: f64,
        until_s: f64,
    ) -> LineProfile {
        let placed = reference.on_circuit(circuit);
        Self::on_lap_placed(circuit, reference.name(), &placed, spacing_m, until_s)
    }

    /// [`LineProfile::on_lap`] from the line's samples on the circuit
    /// ([`ReferenceLine::on_circuit`]) when they are at hand.
    pub fn on_lap_placed(
        circuit: &Circuit,
        name: &str,
        placed: &Placed,
        spacing_m: f64,
        until_s: f64,
    ) -> LineProfile {
        let l = circuit.length_m();
        let m = placed.len();
        let last = &placed[m - 1].0;
        // The line's own length and turn over one lap, to continue it round.
        let step = {
            let (a, b) = (&placed[m - 2].0, last);
            b.s_m - a.s_m
        };
        let line_length = last.s_m + step;
        let turn = circuit.turn_rad();
        let sample = |k: usize| {
            let laps = (k / m) as f64;
            let (c, s, n) = placed[k % m];
            (
                s + laps * l,
                n,
                c.x_m,
                c.y_m,
                c.heading_rad + laps * turn,
                c.curvature_per_m,
                c.s_m + laps * line_length,
            )
        };
        let count = (until_s / spacing_m + 1e-9).floor() as usize + 1;
        let mut points = Vec::with_capacity(count);
        let mut j = 0usize;
        for i in 0..count {
            let s = i as f64 * spacing_m;
            while sample(j + 1).0 <= s {
                j += 1;
            }
            let (a, b) = (sample(j), sample(j + 1));
            // Before the first sample (it lies just past the start line), go back one lap.
            let (a, b) = if s < a.0 && j == 0 {
                let p = sample(m - 1);
                let back = (p.0 - l, p.1, p.2, p.3, p.4 - turn, p.5, p.6 - line_length);
                (back, a)
            } else {
                (a, b)
            };
            let t = ((s - a.0) / (b.0 - a.0).max(1e-12)).clamp(0.0, 1.0);
            let lerp = |p: f64, q: f64| p + t * (q - p);
            points.push(LinePoint {
                s_m: s,
                n_m: lerp(a.1, b.1),
                x_m: lerp(a.2, b.2),
                y_m: lerp(a.3, b.3),
                heading_rad: lerp(a.4, b.4),
                curvature_per_m: lerp(a.5, b.5),
                distance_m: lerp(a.6, b.6),
            });
        }
        // Distances from the line's point at the start line.
        let d0 = points[0].distance_m;
        for p in &mut points {
            p.distance_m -= d0;
        }
        LineProfile {
            name: name.to_string(),
            spacing_m,
            points,
        }
    }

    /// The stretch `[from_m, from_m + length_m]` of a line on a closed lap of
    /// `lap_length_m` (a profile from [`LineProfile::on_lap`] covering at least
    /// one lap and the stretch), re-based so that s and distance start at 0.
    pub fn window(
        &self,
        lap_length_m: f64,
        from_m: f64,
        length_m: f64,
        spacing_m: f64,
    ) -> LineProfile {
        let count = (length_m / spacing_m).floor() as usize + 1;
        let start = self.at(from_m);
        let points = (0..count)
            .map(|i| {
                let s = i as f64 * spacing_m;
                let raw = from_m + s;
                // The lap profile covers one lap plus a margin: read far points one lap back.
                let covered = self.points[self.points.len() - 1].s_m;
                let at = if raw > covered {
                    raw - lap_length_m
                } else {
                    raw
                };
                let mut p = self.at(at);
                if at < raw {
                    let one_lap = self.at(lap_length_m);
                    let zero = self.at(0.0);
                    p.heading_rad += one_lap.heading_rad - zero.heading_rad;
                    p.distance_m += one_lap.distance_m - zero.distance_m;
                }
                LinePoint {
                    s_m: s,
                    distance_m: p.distance_m - start.distance_m,
                    ..p
                }
            })
            .collect();
        LineProfile {
            name: self.name.clone(),
            spacing_m,
            points,
        }
    }

    /// The line moved sideways by `delta(σ) = (d, d′, d″)` along its own
    /// normal, σ its own arc length from A (`distance_m`). The geometry of the
    /// moved line follows from this one's by the same offset-curve formulas
    /// as in the module doc, with this line as the reference curve (its
    /// curvature is smooth, so they are well conditioned as long as |d κ| ≪ 1).
    /// Points keep their centre-line s (the move along the line is second
    /// order); their offset n is carried over through the angle between the
    /// line and the centre line.
    pub fn displaced(&self, track: &Track, delta: &dyn Fn(f64) -> (f64, f64, f64)) -> LineProfile {
        let n = self.points.len();
        let mut points = Vec::with_capacity(n);
        let mut distance = 0.0;
        let mut prev_rate: Option<f64> = None;
        for i in 0..n {
            let p = &self.points[i];
            let (d, dd, ddd) = delta(p.distance_m);
            // dκ/dσ by central differences of this line's (smooth) curvature.
            let (a, b) = (
                &self.points[i.saturating_sub(1)],
                &self.points[(i + 1).min(n - 1)],
            );
            let span = b.distance_m - a.distance_m;
            let dk = if span > 1e-9 {
                (b.curvature_per_m - a.curvature_per_m) / span
            } else {
                0.0
            };
            let k = p.curvature_per_m;
            let q = 1.0 - d * k;
            let rate2 = q * q + dd * dd;
            let cross = q * (q * k + ddd) + dd * (2.0 * dd * k + d * dk);
            let (sh, ch) = p.heading_rad.sin_cos();
            let rate = rate2.sqrt();
            if let (Some(r0), Some(prev)) = (prev_rate, i.checked_sub(1)) {
                distance += 0.5 * (r0 + rate) * (p.distance_m - self.points[prev].distance_m);
            }
            prev_rate = Some(rate);
            let centre = track.point_at(p.s_m).heading_rad;
            points.push(LinePoint {
                s_m: p.s_m,
                n_m: p.n_m + d * (p.heading_rad - centre).cos(),
                x_m: p.x_m - d * sh,
                y_m: p.y_m + d * ch,
                heading_rad: p.heading_rad + dd.atan2(q),
                curvature_per_m: cross / (rate2 * rate).max(1e-12),
                distance_m: distance,
            });
        }
        LineProfile {
            name: self.name.clone(),
            spacing_m: self.spacing_m,
            points,
        }
    }

    /// The centre line of a track.
    pub fn centre(track: &Track, spacing_m: f64) -> LineProfile {
        Self::along("centre line", track, spacing_m, &|_| (0.0, 0.0, 0.0))
    }

    /// The line's sample at the centre-line arc length `s` (linear between samples,
    /// clamped to the ends).
    #[inline]
    pub fn at(&self, s_m: f64) -> LinePoint {
        let last = self.points.len() - 1;
        let f = (s_m / self.spacing_m).clamp(0.0, last as f64);
        // `as` truncates towards zero and saturates (NaN: 0): for every f the
        // same index as `f.floor() as usize`, without a call to `floor` (no SSE4.1).
        let i = (f as usize).min(last.saturating_sub(1));
        let (a, b) = (&self.points[i], &self.points[(i + 1).min(last)]);
        let t = f - i as f64;
        let lerp = |p: f64, q: f64| p + t * (q - p);
        LinePoint {
            s_m: lerp(a.s_m, b.s_m),
            n_m: lerp(a.n_m, b.n_m),
            x_m: lerp(a.x_m, b.x_m),
            y_m: lerp(a.y_m, b.y_m),
            heading_rad: lerp(a.heading_rad, b.heading_rad),
            curvature_per_m: lerp(a.curvature_per_m, b.curvature_per_m),
            distance_m: lerp(a.distance_m, b.distance_m),
        }
    }

    /// Index of the last sample at or before the centre-line arc length `s`.
    pub fn index_at(&self, s_m: f64) -> usize {
        // A hair of tolerance so that an s on the grid is not put one sample back by rounding.
        // `as` truncates and saturates (NaN: 0): `floor().max(0.0)` without the call.
        ((s_m / self.spacing_m + 1e-9) as usize).min(self.points.len() - 1)
    }

    /// How close the line comes to the road edges: the smallest distance from
    /// the line to the left and to the right edge between A and `until_s` [m].
    pub fn clearance_m(&self, track: &Track, until_s: f64) -> (f64, f64) {
        self.points.iter().take_while(|p| p.s_m <= until_s).fold(
            (f64::INFINITY, f64::INFINITY),
            |(l, r), p| {
                let (wl, wr) = track.widths_at(p.s_m);
                (l.min(wl - p.n_m), r.min(wr + p.n_m))
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::{Environment, Segment, TrackParams};

    fn arc_track(radius: f64) -> Track {
        let p = TrackParams {
            name: "arc".into(),
            notes: String::new(),
            width_m: 12.0,
            curb_width_m: 0.0,
            point_b_m: 10.0,
            point_c_m: 100.0,
            time_cap_s: 30.0,
            gate_limit_m: None,
            environment: Environment {
                road_friction: 1.0,
                air_temperature_c: 20.0,
                air_pressure_pa: 101_325.0,
                wind_speed_ms: 0.0,
                wind_direction_deg: 0.0,
            },
            segments: vec![Segment::Arc {
                length_m: 150.0,
                curvature_per_m: 1.0 / radius,
            }],
            curbs: vec![],
        };
        Track::new("arc", p).unwrap()
    }

    #[test]
    fn an_offset_arc_has_the_offset_radius_and_length() {
        // 2 m inside a left-hand 50 m arc: a 48 m arc, 48/50 of the length.
        let t = arc_track(50.0);
        let line = LineProfile::along("inside", &t, 0.5, &|_| (2.0, 0.0, 0.0));
        let p = line.at(60.0);
        assert!(
            (1.0 / p.curvature_per_m - 48.0).abs() < 1e-3,
            "{}",
            1.0 / p.curvature_per_m
        );
        assert!(
            (p.distance_m - 60.0 * 48.0 / 50.0).abs() < 1e-3,
            "{}",
            p.distance_m
        );
        let (l, r) = line.clearance_m(&t, 100.0);
        assert!((l - 4.0).abs() < 1e-9 && (r - 8.0).abs() < 1e-9);
    }

    #[test]
    fn a_lane_change_on_a_straight_has_the_curvature_of_its_offset() {
        let mut t = arc_track(50.0).params().unwrap().clone();
        t.segments = vec![Segment::Straight { length_m: 150.0 }];
        let t = Track::new("straight", t).unwrap();
        // n = A sin(ω s): curvature ≈ n″ / (1 + n′²)^1.5.
        let (a, w) = (1.5, 0.05);
        let line = LineProfile::along("wave", &t, 0.25, &|s| {
            (
                a * (w * s).sin(),
                a * w * (w * s).cos(),
                -a * w * w * (w * s).sin(),
            )
        });
        for s in [10.0, 37.0, 80.0] {
            let (dn, ddn) = (a * w * (w * s).cos(), -a * w * w * (w * s).sin());
            let expect = ddn / (1.0 + dn * dn).powf(1.5);
            assert!((line.at(s).curvature_per_m - expect).abs() < 1e-6);
        }
    }
}
