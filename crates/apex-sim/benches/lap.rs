//! A whole flying lap of BrandsHatch with the 26-DOF model and the
//! closed-loop driver, the QSS lap time on the kept racing line once the
//! envelope is measured, and the preparation of a lap (the line kept inside
//! the edges, its geometry, both QSS profiles), and what `apex lap qss`
//! computes once the envelope is cached (`lap_qss`: the circuit and its
//! racing line read from their text, the line kept inside the edges, its
//! geometry and the QSS bound).
//!
//! `cargo bench -p apex-sim --bench lap`
#[path = "../examples/shared/mod.rs"]
mod shared;

use apex_sim::circuit::{Circuit, ReferenceLine};
use apex_sim::lap::{drive_lap, LapBound, LapPlan};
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
    g.bench_function("lap_qss", |b| {
        let text = shared::read("BrandsHatch.csv").expect("the shipped circuit");
        let raceline = shared::read("BrandsHatch_raceline.csv").expect("its racing line");
        b.iter(|| {
            let circuit = Circuit::from_csv("BrandsHatch.csv", &text).unwrap();
            let line =
                ReferenceLine::from_raceline_csv(&circuit, "BrandsHatch_raceline.csv", &raceline)
                    .unwrap();
            black_box(LapBound::new(&circuit, &line, &vehicle, &envelope, &driver).qss_lap_time_s())
        })
    });
    g.finish();
}

criterion_group!(benches, lap);
criterion_main!(benches);
