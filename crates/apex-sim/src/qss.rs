//! Quasi-steady-state (QSS) lap time: the classic point-mass bound.
//!
//! On a reference line with curvature κ(σ) (σ: the line's own arc length),
//! the car's [`Envelope`] gives at each speed v the lateral limit a_y(v), the
//! traction a_x⁺(v) and the braking a_x⁻(v); they combine by a friction
//! ellipse, `a_x,avail = a_x±(v) · √(1 − (v²κ / a_y(v))²)`. The speed profile
//! is the minimum of three (Milliken & Milliken, *Race Car Vehicle
//! Dynamics*, ch. 2; the method of open QSS lap-time tools):
//!
//! 1. the cornering limit, `v²|κ| = a_y(v)` (solved by fixed-point iteration);
//! 2. a forward pass, `v²ᵢ₊₁ = v²ᵢ + 2 a_x,avail⁺ Δσ`, from the slowest corner;
//! 3. a backward pass, `v²ᵢ = v²ᵢ₊₁ + 2 a_x,avail⁻ Δσ`, the braking zones.
//!
//! A closed lap starts both passes at the point with the lowest cornering
//! limit and wraps round, so the profile is periodic; an open section starts
//! the forward pass from a given speed. The lap time is `Σ 2Δσ / (vᵢ + vᵢ₊₁)`.
//!
//! It is a bound, not a law: it neglects transients (turn-in, load transfer,
//! tyre lag), shift time and the driver, and treats the envelope as
//! reachable at every instant. A closed-loop run of the full model on the
//! same line should be a little slower, never much faster.

use serde::Serialize;

use crate::envelope::Envelope;
use crate::line::LineProfile;

/// How much of the envelope is used: 1 for the bound; a driver's target speed
/// uses a little less.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvelopeUse {
    pub lateral: f64,
    pub traction: f64,
    pub braking: f64,
}

impl EnvelopeUse {
    /// The whole envelope: the QSS bound.
    pub const FULL: EnvelopeUse = EnvelopeUse {
        lateral: 1.0,
        traction: 1.0,
        braking: 1.0,
    };
}

/// One point of a QSS speed profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct QssPoint {
    /// Centre-line arc length from A (the track's s) [m].
    pub s_m: f64,
    /// Arc length along the line [m].
    pub distance_m: f64,
    pub speed_ms: f64,
    /// Longitudinal and lateral acceleration of the profile [m/s²].
    pub ax_ms2: f64,
    pub ay_ms2: f64,
    /// Time from the first point [s].
    pub time_s: f64,
}

/// A QSS speed profile along a line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QssProfile {
    pub points: Vec<QssPoint>,
    /// Time over the profile (a closed lap: one lap) [s].
    pub time_s: f64,
    /// Spacing of the points in the centre line's s [m].
    pub spacing_m: f64,
}

/// Where the profile starts and ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ends {
    /// A closed lap: the profile is periodic over the points up to the lap
    /// length (the point at the lap length is the first one again).
    Lap,
    /// An open section entered at a given speed (`None`: as fast as the line
    /// allows) and left freely.
    Section { entry_speed_ms: Option<f64> },
}

/// Speed at which the cornering limit of `envelope` is reached on curvature `kappa`.
fn cornering_speed(envelope: &Envelope, kappa: f64, use_: EnvelopeUse) -> f64 {
    let vmax = envelope.top_speed_ms;
    let k = kappa.abs();
    if k < 1e-9 {
        return vmax;
    }
    let mut v = (envelope.lateral_at(vmax) * use_.lateral / k)
        .sqrt()
        .min(vmax);
    for _ in 0..8 {
        let next = (envelope.lateral_at(v) * use_.lateral / k).sqrt().min(vmax);
        // At the fixed point every further step gives these bits again.
        if next == v {
            break;
        }
        v = next;
    }
    v
}

#[inline]
fn ellipse(ay: f64, ay_max: f64) -> f64 {
    let r = if ay_max > 0.0 { ay / ay_max } else { 1.0 };
    (1.0 - r * r).max(0.0).sqrt()
}

/// The QSS speed profile of `envelope` on `line` from A up to `until_s` (the
/// centre-line arc length of C, or of the lap's end for [`Ends::Lap`]).
pub fn profile(
    envelope: &Envelope,
    line: &LineProfile,
    until_s: f64,
    ends: Ends,
    use_: EnvelopeUse,
) -> QssProfile {
    let last = line.index_at(until_s).max(1);
    // For a lap the point at the lap length closes onto the first.
    let n = match ends {
        Ends::Lap => last,
        Ends::Section { .. } => last + 1,
    };
    let pts = &line.points[..=last];
    let step = |i: usize| (pts[i + 1].distance_m - pts[i].distance_m).max(1e-6);
    let ds: Vec<f64> = (0..n)
        .map(|i| if i < last { step(i) } else { step(last - 1) })
        .collect();
    let kappa: Vec<f64> = pts[..n].iter().map(|p| p.curvature_per_m).collect();
    let v_corner: Vec<f64> = kappa
        .iter()
        .map(|&k| cornering_speed(envelope, k, use_))
        .collect();
    let accel = |v: f64, k: f64, braking: bool| {
        let ay_max = envelope.lateral_at(v) * use_.lateral;
        let lim = if braking {
            envelope.braking_at(v) * use_.braking
        } else {
            envelope.traction_at(v) * use_.traction
        };
        lim * ellipse(v * v * k, ay_max)
    };
    let mut v = v_corner.clone();
    match ends {
        Ends::Lap => {
            let start = (0..n)
                .min_by(|&a, &b| v_corner[a].total_cmp(&v_corner[b]))
                .unwrap_or(0);
            // Forward round the lap from the slowest corner, then backward.
            for j in 0..n {
                let i = (start + j) % n;
                let next = (i + 1) % n;
                let vi = v[i];
                let reach = (vi * vi + 2.0 * accel(vi, kappa[i], false) * ds[i]).sqrt();
                v[next] = v[next].min(reach);
            }
            for j in 0..n {
                let i = (start + n - j) % n;
                let prev = (i + n - 1) % n;
                let vi = v[i];
                let reach = (vi * vi + 2.0 * accel(vi, kappa[i], true) * ds[prev]).sqrt();
                v[prev] = v[prev].min(reach);
            }
        }
        Ends::Section { entry_speed_ms } => {
            if let Some(v0) = entry_speed_ms {
                v[0] = v[0].min(v0.max(0.1));
            }
            for i in 0..n - 1 {
                let vi = v[i];
                let reach = (vi * vi + 2.0 * accel(vi, kappa[i], false) * ds[i]).sqrt();
                v[i + 1] = v[i + 1].min(reach);
            }
            for i in (1..n).rev() {
                let vi = v[i];
                let reach = (vi * vi + 2.0 * accel(vi, kappa[i], true) * ds[i - 1]).sqrt();
                v[i - 1] = v[i - 1].min(reach);
            }
        }
    }
    let mut points = Vec::with_capacity(n + 1);
    let mut time = 0.0;
    let wrap = matches!(ends, Ends::Lap);
    let count = if wrap { n + 1 } else { n };
    for i in 0..count {
        let j = i % n;
        let vi = v[j];
        let (vn, d) = if i + 1 < count || wrap {
            (v[(j + 1) % n], ds[j])
        } else {
            (vi, ds[j])
        };
        let ax = (vn * vn - vi * vi) / (2.0 * d);
        points.push(QssPoint {
            s_m: pts[i.min(last)].s_m,
            distance_m: pts[i.min(last)].distance_m,
            speed_ms: vi,
            ax_ms2: ax,
            ay_ms2: vi * vi * kappa[j],
            time_s: time,
        });
        if i + 1 < count {
            time += 2.0 * d / (vi + vn).max(1e-6);
        }
    }
    QssProfile {
        points,
        time_s: time,
        spacing_m: line.spacing_m,
    }
}

impl QssProfile {
    /// Speed and acceleration of the profile at centre-line arc length `s`
    /// (linear between points, clamped to the ends).
    #[inline]
    pub fn at(&self, s_m: f64) -> (f64, f64) {
        let last = self.points.len() - 1;
        let f = (s_m / self.spacing_m).clamp(0.0, last as f64);
        // `as` truncates towards zero and saturates (NaN: 0): for every f the
        // same index as `f.floor() as usize`, without a call to `floor` (no SSE4.1).
        let i = (f as usize).min(last.saturating_sub(1));
        let (a, b) = (&self.points[i], &self.points[(i + 1).min(last)]);
        let t = f - i as f64;
        (
            a.speed_ms + t * (b.speed_ms - a.speed_ms),
            a.ax_ms2 + t * (b.ax_ms2 - a.ax_ms2),
        )
    }

    /// Time at which the profile passes centre-line arc length `s` [s].
    pub fn time_at(&self, s_m: f64) -> f64 {
        self.point_at(s_m).time_s
    }

    /// The profile at centre-line arc length `s`, every field linear between points.
    pub fn point_at(&self, s_m: f64) -> QssPoint {
        let last = self.points.len() - 1;
        let f = (s_m / self.spacing_m).clamp(0.0, last as f64);
        // `as` truncates towards zero and saturates (NaN: 0): for every f the
        // same index as `f.floor() as usize`, without a call to `floor` (no SSE4.1).
        let i = (f as usize).min(last.saturating_sub(1));
        let (a, b) = (&self.points[i], &self.points[(i + 1).min(last)]);
        let t = f - i as f64;
        let lerp = |p: f64, q: f64| p + t * (q - p);
        QssPoint {
            s_m: lerp(a.s_m, b.s_m),
            distance_m: lerp(a.distance_m, b.distance_m),
            speed_ms: lerp(a.speed_ms, b.speed_ms),
            ax_ms2: lerp(a.ax_ms2, b.ax_ms2),
            ay_ms2: lerp(a.ay_ms2, b.ay_ms2),
            time_s: lerp(a.time_s, b.time_s),
        }
    }

    /// The profile as CSV: `s_m,distance_m,v_ms,v_kmh,ax_ms2,ay_ms2,t_s`.
    pub fn csv(&self) -> String {
        use std::fmt::Write;
        let mut out = String::with_capacity(64 * (self.points.len() + 1));
        out.push_str("s_m,distance_m,v_ms,v_kmh,ax_ms2,ay_ms2,t_s\n");
        for p in &self.points {
            // Writing to a String cannot fail.
            let _ = writeln!(
                out,
                "{:.2},{:.2},{:.4},{:.3},{:.4},{:.4},{:.4}",
                p.s_m,
                p.distance_m,
                p.speed_ms,
                p.speed_ms * 3.6,
                p.ax_ms2,
                p.ay_ms2,
                p.time_s
            );
        }
        out
    }
}
