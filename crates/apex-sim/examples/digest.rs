//! Bit-identity check for speed work: prints digests of the paper's corner
//! baseline (full 10-ms trace, end state, summary) and of a Brands Hatch flying
//! lap (envelope, trace, end state, summary). Two builds that print the same
//! lines computed the same bits.
//!
//! ```text
//! cargo run --release -p apex-sim --example digest
//! ```
use apex_sim::circuit::{Circuit, ReferenceLine};
use apex_sim::closed_loop::ClosedLoopFile;
use apex_sim::envelope::Envelope;
use apex_sim::lap::{drive_lap, LapPlan};
use apex_sim::{Scenario, SimConfig};

/// FNV-1a over the `Debug` text (`{:?}` of an `f64` round-trips its bits).
fn digest(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x} ({} bytes)", text.len())
}

fn read(name: &str) -> Result<String, String> {
    let path = format!(
        "{}/../../data/tracks/racetrack-database/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(&path).map_err(|e| format!("{path}: {e}"))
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
    println!("corner summary: {}", digest(&format!("{:?}", run.summary)));
    println!("corner splits:  {}", digest(&format!("{:?}", run.splits)));
    println!("corner end:     {}", digest(&format!("{:?}", run.end)));
    let bits: Vec<u64> = run.end.state.iter().map(|x| x.to_bits()).collect();
    println!("corner end bits: {}", digest(&format!("{bits:x?}")));

    // Brands Hatch, as examples/flying_lap.rs drives it.
    let circuit = Circuit::from_csv("BrandsHatch.csv", &read("BrandsHatch.csv")?)
        .map_err(|e| e.to_string())?;
    let line = ReferenceLine::from_raceline_csv(
        &circuit,
        "BrandsHatch_raceline.csv",
        &read("BrandsHatch_raceline.csv")?,
    )
    .map_err(|e| e.to_string())?;
    let vehicle = Scenario::baseline().vehicle;
    let driver = ClosedLoopFile::builtin();
    let envelope = Envelope::measure(&vehicle, circuit.environment()).map_err(|e| e.to_string())?;
    println!("envelope:       {}", digest(&format!("{envelope:?}")));
    let plan =
        LapPlan::new(&circuit, &line, &vehicle, &envelope, &driver).map_err(|e| e.to_string())?;
    println!("plan qss lap {:?} s", plan.qss_lap_time_s());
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
        let lap =
            drive_lap(&plan, &vehicle, &envelope, &driver, &config).map_err(|e| e.to_string())?;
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
        println!(
            "{name} summary: {}",
            digest(&format!("{:?}", lap.result.summary))
        );
        println!(
            "{name} splits:  {}",
            digest(&format!("{:?}", lap.result.splits))
        );
        println!(
            "{name} end:     {}",
            digest(&format!("{:?}", lap.result.end))
        );
        let bits: Vec<u64> = lap.result.end.state.iter().map(|x| x.to_bits()).collect();
        println!("{name} end bits: {}", digest(&format!("{bits:x?}")));
    }
    Ok(())
}
