//! Development aid: runs the baseline many times (for profilers).
use apex_sim::{Scenario, SimConfig};
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200);
    let sc = Scenario::baseline();
    let t0 = std::time::Instant::now();
    let mut acc = 0.0;
    for _ in 0..n {
        acc += sc
            .run(&SimConfig::default())
            .unwrap()
            .summary
            .time_or_stop_s();
    }
    println!(
        "{:.3} ms per run ({acc})",
        t0.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}
