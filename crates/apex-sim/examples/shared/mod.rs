//! What the lap examples and the lap benchmark share: Brands Hatch with the
//! shipped car, its racing line and the closed-loop driver, prepared for a
//! flying lap. Included by `#[path]` from `benches/lap.rs`.
#![allow(dead_code)] // each includer uses its own part

use apex_sim::circuit::{Circuit, ReferenceLine};
use apex_sim::closed_loop::ClosedLoopFile;
use apex_sim::envelope::Envelope;
use apex_sim::lap::LapPlan;
use apex_sim::Scenario;
use apex_sim::Vehicle;

/// A shipped circuit file (`data/tracks/racetrack-database/NAME`).
pub fn read(name: &str) -> Result<String, String> {
    let path = format!(
        "{}/../../data/tracks/racetrack-database/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(&path).map_err(|e| format!("{path}: {e}"))
}

/// Everything a flying lap of Brands Hatch needs.
pub struct BrandsHatch {
    pub circuit: Circuit,
    pub line: ReferenceLine,
    pub vehicle: Vehicle,
    pub driver: ClosedLoopFile,
    pub envelope: Envelope,
    pub plan: LapPlan,
}

impl BrandsHatch {
    pub fn prepare() -> Result<BrandsHatch, String> {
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
        let envelope =
            Envelope::measure(&vehicle, circuit.environment()).map_err(|e| e.to_string())?;
        let plan = LapPlan::new(&circuit, &line, &vehicle, &envelope, &driver)
            .map_err(|e| e.to_string())?;
        Ok(BrandsHatch {
            circuit,
            line,
            vehicle,
            driver,
            envelope,
            plan,
        })
    }
}
