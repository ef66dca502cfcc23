//! Development aid: reconstructs the corner's centre line from the baseline run.
//!
//! The paper gives no geometry for its corner, only that the expert drove the
//! centre line (Fig. 5, 9). So the centre line is fitted to the baseline path:
//! the baseline runs on an open plane, its path curvature is sampled against arc
//! length and approximated by clothoids (curvature linear between knots every
//! `KNOT_SPACING_M`), with straights where the curvature is negligible. C is put
//! where the baseline is at the paper's section time (8.02 s).
//!
//! `cargo run --release -p apex-sim --example fit_track > segments.toml`
#![allow(clippy::needless_range_loop)]

use apex_sim::track::Segment;
use apex_sim::{Scenario, SimConfig, Track};

const KNOT_SPACING_M: f64 = 6.0;
const SECTION_TIME_S: f64 = 8.02;

fn main() {
    let mut sc = Scenario::baseline();
    let mut p = sc.track.params().expect("a segment track").clone();
    p.segments = vec![
        Segment::Straight { length_m: 60.0 },
        Segment::Arc {
            length_m: 39.27,
            curvature_per_m: -0.04,
        },
        Segment::Straight { length_m: 300.0 },
    ];
    p.width_m = 49.0;
    p.point_b_m = 100.0;
    p.point_c_m = 399.0;
    p.time_cap_s = SECTION_TIME_S + 0.5;
    sc.track = Track::new("free", p).unwrap();
    let dt = 0.002;
    let r = sc
        .run(&SimConfig {
            dt_s: dt,
            record_interval_s: Some(dt),
            enforce_track: true,
        })
        .unwrap();
    // Arc length and heading of the CG path.
    let mut s = vec![0.0];
    let mut heading = vec![0.0];
    for w in r.trace.windows(2) {
        let (dx, dy) = (w[1].x_m - w[0].x_m, w[1].y_m - w[0].y_m);
        s.push(s.last().unwrap() + (dx * dx + dy * dy).sqrt());
        heading.push(dy.atan2(dx));
    }
    heading[0] = heading[1];
    let idx_c = r
        .trace
        .iter()
        .position(|row| row.t_s >= SECTION_TIME_S)
        .unwrap();
    let s_c = s[idx_c];
    // Curvature at s by a central difference of heading over ±1.5 m.
    let curvature_at = |x: f64| {
        let i0 = s.iter().position(|&v| v >= x - 1.5).unwrap_or(0);
        let i1 = s.iter().position(|&v| v >= x + 1.5).unwrap_or(s.len() - 1);
        (heading[i1] - heading[i0]) / (s[i1] - s[i0]).max(1e-6)
    };
    // Corner start: where |k| first exceeds 0.002 1/m; knots from there to C.
    let first = (0..)
        .map(|k| k as f64 * 0.5)
        .find(|&x| curvature_at(x).abs() > 0.002)
        .unwrap();
    let last = s_c;
    let n = ((last - first) / KNOT_SPACING_M).ceil() as usize;
    let h = (last - first) / n as f64;
    let mut knots: Vec<f64> = (0..=n)
        .map(|j| {
            if j == 0 {
                0.0
            } else {
                curvature_at(first + j as f64 * h)
            }
        })
        .collect();
    let build = |knots: &[f64]| {
        let mut segs = vec![Segment::Straight { length_m: first }];
        for j in 1..=n {
            segs.push(Segment::Clothoid {
                length_m: h,
                curvature_start_per_m: knots[j - 1],
                curvature_end_per_m: knots[j],
            });
        }
        segs.push(Segment::Straight { length_m: 40.0 });
        segs
    };
    // Refine: the path curvature is the centre line's plus n''(s); move the
    // knots by the offset's second derivative until the baseline sits on the line.
    let base = Scenario::baseline();
    for _ in 0..12 {
        let mut tp = base.track.params().expect("a segment track").clone();
        tp.segments = build(&knots);
        tp.point_c_m = s_c + 30.0;
        tp.time_cap_s = 12.0;
        let mut sc2 = base.clone();
        sc2.track = Track::new("fit", tp).unwrap();
        let rr = sc2
            .run(&SimConfig {
                dt_s: dt,
                record_interval_s: Some(dt),
                enforce_track: true,
            })
            .unwrap();
        let sn: Vec<(f64, f64)> = rr.trace.iter().map(|row| (row.s_m, row.n_m)).collect();
        let n_at = |x: f64| {
            let i = sn.iter().position(|p| p.0 >= x).unwrap_or(sn.len() - 1);
            sn[i].1
        };
        let worst = sn
            .iter()
            .filter(|p| p.0 <= s_c)
            .map(|p| p.1.abs())
            .fold(0.0, f64::max);
        eprintln!(
            "max |n| {worst:.3} m, n(C) {:.3} m, t_C {:.3} s",
            n_at(s_c),
            rr.summary.time_or_stop_s()
        );
        for j in 0..=n {
            let x = first + j as f64 * h;
            let d = 3.0;
            let n2 = (n_at(x + d) - 2.0 * n_at(x) + n_at(x - d)) / (d * d);
            knots[j] += 0.8 * n2;
        }
    }
    println!("# fitted: corner from {first:.1} m to {last:.1} m, C at {s_c:.2} m (t = {SECTION_TIME_S} s)");
    println!("[[segments]]\nkind = \"straight\"\nlength_m = {first:.3}");
    for j in 1..=n {
        println!(
            "[[segments]]\nkind = \"clothoid\"\nlength_m = {h:.4}\ncurvature_start_per_m = {:.6}\ncurvature_end_per_m = {:.6}",
            knots[j - 1], knots[j]
        );
    }
    println!("[[segments]]\nkind = \"straight\"\nlength_m = 40.0");
    println!("# point_c_m = {s_c:.2}");
}
