//! Development aid: what `apex lap qss` computes once the envelope is cached
//! (the `lap_qss` bench: Brands Hatch and its racing line read from their
//! text, the line kept inside, its QSS bound), N times, with the median, 10th
//! and 90th percentile of one. A fixed count, so that instruction counts of
//! two builds compare (the bench's own iteration count varies):
//!
//! ```text
//! cargo run --release -p apex-sim --example lap_qss_repeat -- 300
//! valgrind --tool=callgrind --collect-atstart=no \
//!   '--toggle-collect=*Circuit*from_csv_with*' '--toggle-collect=*from_raceline_csv*' \
//!   '--toggle-collect=*LapBound*new*' target/release/examples/lap_qss_repeat 3
//! ```
#[path = "shared/mod.rs"]
mod shared;

use apex_sim::circuit::{Circuit, ReferenceLine};
use apex_sim::lap::LapBound;
use std::time::Instant;

fn main() -> Result<(), String> {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(300)
        .max(1);
    let brands = shared::BrandsHatch::prepare()?;
    let text = shared::read("BrandsHatch.csv")?;
    let raceline = shared::read("BrandsHatch_raceline.csv")?;
    let mut times_ms = Vec::with_capacity(n);
    let mut bound_s = 0.0;
    for _ in 0..n {
        let start = Instant::now();
        let circuit = Circuit::from_csv("BrandsHatch.csv", &text).map_err(|e| e.to_string())?;
        let line =
            ReferenceLine::from_raceline_csv(&circuit, "BrandsHatch_raceline.csv", &raceline)
                .map_err(|e| e.to_string())?;
        bound_s = LapBound::new(
            &circuit,
            &line,
            &brands.vehicle,
            &brands.envelope,
            &brands.driver,
        )
        .qss_lap_time_s();
        times_ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    times_ms.sort_by(f64::total_cmp);
    let at = |q: f64| times_ms[((n - 1) as f64 * q).round() as usize];
    println!(
        "{n} runs: median {:.2} ms, 10th percentile {:.2} ms, 90th {:.2} ms (bound {bound_s:.3} s)",
        at(0.5),
        at(0.1),
        at(0.9)
    );
    Ok(())
}
