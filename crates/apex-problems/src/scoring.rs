//! The paper's objectives and constraints from a run's summary, for every
//! problem that optimises a section (Maniowski 2015, §3.1): `w1 = t / t_base`,
//! `w2 = v_base / v` (both minimised, the baseline scoring (1, 1)), and the
//! simulator's violations summed into one, tagged by the paper's constraint.

use apex_opt::Evaluation;
use apex_sim::{Violation, ViolationKind};

/// Scores a run of `time_s` and `speed_kmh` against its baseline. A run that
/// stopped before C is scored with the time and speed where it stopped (it
/// is infeasible anyway), so infeasible candidates keep a measure of how far
/// they got. `extra` is a problem's own constraint terms (sum, reasons),
/// counted before the simulator's violations; the track's gate at B and C is
/// left to the problem.
pub fn paper_score(
    time_s: f64,
    speed_kmh: f64,
    base_time_s: f64,
    base_speed_kmh: f64,
    violations: &[Violation],
    extra: (f64, Vec<String>),
) -> Evaluation {
    let (t, v) = (time_s, speed_kmh);
    let w1 = t / base_time_s;
    let w2 = base_speed_kmh / v.max(1.0);
    let (mut violation, mut reasons) = extra;
    for v in violations {
        let tag = match v.kind {
            ViolationKind::OffTrack => "c2",
            ViolationKind::WheelLock => "c3",
            ViolationKind::Spin => "c5",
            ViolationKind::TimeCap => "time cap",
            ViolationKind::Unfinished => "not finished",
            ViolationKind::Diverged => "diverged",
            ViolationKind::GateMissed => continue,
        };
        violation += v.amount;
        reasons.push(format!("{tag}: {}", v.detail));
    }
    let metrics = vec![t, v];
    if violation > 0.0 {
        Evaluation::infeasible(vec![w1, w2], violation, reasons.join("; ")).with_metrics(metrics)
    } else {
        Evaluation::new(vec![w1, w2]).with_metrics(metrics)
    }
}
