//! Drives N flying laps of Brands Hatch (the shipped car, its racing line, the
//! closed-loop driver) and prints each lap time and the fastest wall time: the
//! program to profile the simulator with, e.g. counting instructions of one lap
//! (repeatable on a busy machine, unlike seconds):
//!
//! ```text
//! cargo build --release -p apex-sim --example flying_lap
//! valgrind --tool=callgrind --toggle-collect='*drive_lap*' target/release/examples/flying_lap 1
//! ```
mod shared;

use apex_sim::lap::drive_lap;
use apex_sim::SimConfig;
use std::time::{Duration, Instant};

fn main() -> Result<(), String> {
    let laps: u32 = match std::env::args().nth(1) {
        Some(a) => a.parse().map_err(|_| format!("laps: not a count: {a}"))?,
        None => 1,
    };
    let bh = shared::BrandsHatch::prepare()?;
    let config = SimConfig::default();
    let mut fastest = Duration::MAX;
    for _ in 0..laps {
        let started = Instant::now();
        let run = drive_lap(&bh.plan, &bh.vehicle, &bh.envelope, &bh.driver, &config)
            .map_err(|e| e.to_string())?;
        fastest = fastest.min(started.elapsed());
        let summary = &run.result.summary;
        println!(
            "lap {:.9} s in {} steps",
            summary.section_time_s.unwrap_or(f64::NAN),
            summary.steps
        );
    }
    println!(
        "fastest wall time of a lap: {:.1} ms",
        fastest.as_secs_f64() * 1e3
    );
    Ok(())
}
