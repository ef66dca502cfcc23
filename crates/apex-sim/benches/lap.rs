//! A whole flying lap of BrandsHatch with the 26-DOF model and the
//! closed-loop driver, the QSS lap time on the kept racing line once the
//! envelope is measured, and the preparation of a lap (the line kept inside
//! the edges, its geometry, both QSS profiles).
//!
//! `cargo bench -p apex-sim --bench lap`
#[path = "../examples/shared/mod.rs"]
mod shared;

use apex_sim::circuit::Circuit;
use apex_sim::lap::{drive_lap, LapPlan};
use apex_sim::qss::{self, Ends, EnvelopeUse};
use apex_sim::SimConfig;
use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn lap(c: &mut Criterion) {
    let shared::BrandsHatch {
        circuit,
        line,
        vehicle,
        driver,
        envelope,
        plan,
    } = shared::BrandsHatch::prepare().expect("Brands Hatch prepares");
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
        let text = shared::read("BrandsHatch.csv").expect("the shipped circuit");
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
