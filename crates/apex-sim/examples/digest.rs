//! Bit-identity check for speed work: prints digests of the paper's corner
//! baseline (full 10-ms trace, end state, summary) and of a Brands Hatch flying
//! lap (envelope, trace, end state, summary), and of each shipped circuit's
//! import, kept racing line and QSS bound. Two builds that print the same
//! lines computed the same bits.
//!
//! ```text
//! cargo run --release -p apex-sim --example digest
//! ```
mod shared;

use apex_sim::circuit::{Circuit, ReferenceLine};
use apex_sim::lap::{drive_lap, LapBound};
use apex_sim::{Scenario, SimConfig, SimResult};

/// FNV-1a over the `Debug` text (`{:?}` of an `f64` round-trips its bits).
fn digest(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x} ({} bytes)", text.len())
}

/// One run's summary, splits and end state (as text and as bits), as digests.
fn print_digests(name: &str, run: &SimResult) {
    println!("{name} summary: {}", digest(&format!("{:?}", run.summary)));
    println!("{name} splits:  {}", digest(&format!("{:?}", run.splits)));
    println!("{name} end:     {}", digest(&format!("{:?}", run.end)));
    let bits: Vec<u64> = run.end.state.iter().map(|x| x.to_bits()).collect();
    println!("{name} end bits: {}", digest(&format!("{bits:x?}")));
}

fn main() -> Result<(), String> {
    // The paper's corner, its baseline driver, a row every step.
    let sc = Scenario::baseline();
    let config = SimConfig {
        record_interval_s: Some(0.01),
        ..SimConfig::default()
    };
    let run = sc.run(&config).map_err(|e| e.to_string())?;
    let s = &run.summary;
    println!(
        "corner: time {:?} s ({:016x}), exit {:?} km/h ({:016x}), steps {}",
        s.section_time_s.unwrap_or(f64::NAN),
        s.section_time_s.unwrap_or(f64::NAN).to_bits(),
        s.exit_speed_kmh.unwrap_or(f64::NAN),
        s.exit_speed_kmh.unwrap_or(f64::NAN).to_bits(),
        s.steps
    );
    println!(
        "corner trace:   {} rows, {}",
        run.trace.len(),
        digest(&format!("{:?}", run.trace))
    );
    print_digests("corner", &run);

    // Brands Hatch, as examples/flying_lap.rs drives it.
    let bh = shared::BrandsHatch::prepare()?;
    println!("envelope:       {}", digest(&format!("{:?}", bh.envelope)));
    println!("plan qss lap {:?} s", bh.plan.qss_lap_time_s());
    for (name, config) in [
        ("lap", SimConfig::default()),
        (
            "lap traced",
            SimConfig {
                record_interval_s: Some(0.01),
                ..SimConfig::default()
            },
        ),
    ] {
        let lap = drive_lap(&bh.plan, &bh.vehicle, &bh.envelope, &bh.driver, &config)
            .map_err(|e| e.to_string())?;
        let s = &lap.result.summary;
        println!(
            "{name}: time {:?} s ({:016x}), exit {:?} km/h, steps {}",
            s.section_time_s.unwrap_or(f64::NAN),
            s.section_time_s.unwrap_or(f64::NAN).to_bits(),
            s.exit_speed_kmh.unwrap_or(f64::NAN),
            s.steps
        );
        println!(
            "{name} trace:   {} rows, {}",
            lap.result.trace.len(),
            digest(&format!("{:?}", lap.result.trace))
        );
        print_digests(name, &lap.result);
    }
    // Each shipped circuit's import, kept racing line and QSS bound (what
    // `apex lap qss` computes), bit for bit.
    for name in ["BrandsHatch", "Norisring", "Oschersleben"] {
        let text = shared::read(&format!("{name}.csv"))?;
        let circuit =
            Circuit::from_csv(&format!("{name}.csv"), &text).map_err(|e| e.to_string())?;
        let raceline = shared::read(&format!("{name}_raceline.csv"))?;
        let line =
            ReferenceLine::from_raceline_csv(&circuit, &format!("{name}_raceline.csv"), &raceline)
                .map_err(|e| e.to_string())?;
        let bound = LapBound::new(&circuit, &line, &bh.vehicle, &bh.envelope, &bh.driver);
        println!(
            "{name} table:  {}",
            digest(&format!("{:?}", circuit.table()))
        );
        println!("{name} line:   {}", digest(&format!("{:?}", bound.line)));
        println!(
            "{name} bound:  {} qss {:?} s",
            digest(&format!("{:?}", bound.bound)),
            bound.qss_lap_time_s()
        );
    }
    Ok(())
}
