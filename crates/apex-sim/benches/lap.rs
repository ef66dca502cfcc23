//! A whole flying lap of BrandsHatch with the 26-DOF model and the
//! closed-loop driver, the QSS lap time on the kept racing line once the
//! envelope is measured, and the preparation of a lap (the line kept inside
//! the edges, its geometry, both QSS profiles).
//!
//! `cargo bench -p apex-sim --bench lap`
use apex_sim::circuit::{Circuit, ReferenceLine};
use apex_sim::closed_loop::ClosedLoopFile;
use apex_sim::envelope::Envelope;
use apex_sim::lap::{drive_lap, LapPlan};
use apex_sim::qss::{self, Ends, EnvelopeUse};
use apex_sim::{Scenario, SimConfig};
use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn read(name: &str) -> String {
    let path = format!(
        "{}/../../data/tracks/racetrack-database/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn lap(c: &mut Criterion) {
    let circuit = Circuit::from_csv("BrandsHatch.csv", &read("BrandsHatch.csv")).unwrap();
    let line = ReferenceLine::from_raceline_csv(
        &circuit,
        "BrandsHatch_raceline.csv",
        &read("BrandsHatch_raceline.csv"),
    )
    .unwrap();
    let vehicle = Scenario::baseline().vehicle;
    let driver = ClosedLoopFile::builtin();
    let envelope = Envelope::measure(&vehicle, circuit.environment()).unwrap();
    let plan = LapPlan::new(&circuit, &line, &vehicle, &envelope, &driver).unwrap();
    let config = SimConfig::default();
    let mut g = c.benchmark_group("brands_hatch");
    g.sample_size(20);
    g.bench_function("flying_lap_26dof", |b| {
        b.iter(|| {
            black_box(
                drive_lap(&plan, &vehicle, &envelope, &driver, &config)
                    .unwrap()
                    .result
                    .summary,
            )
        })
    });
    g.bench_function("qss_lap_time", |b| {
        b.iter(|| {
            black_box(
                qss::profile(
                    &envelope,
                    &plan.line,
                    circuit.length_m(),
                    Ends::Lap,
                    EnvelopeUse::FULL,
                )
                .time_s,
            )
        })
    });
    g.bench_function("lap_plan", |b| {
        b.iter(|| black_box(LapPlan::new(&circuit, &line, &vehicle, &envelope, &driver).unwrap()))
    });
    g.bench_function("circuit_import", |b| {
        let text = read("BrandsHatch.csv");
        b.iter(|| {
            black_box(
                Circuit::from_csv("BrandsHatch.csv", &text)
                    .unwrap()
                    .length_m(),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, lap);
criterion_main!(benches);
