//! Cost of the simulated UCAV: one 1 ms RK4 step (paper scenario inputs) per built-in airframe,
//! and the whole 100 s paper flight of the truth model alone.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ucavlink::sim::{Airframe, Scenario, Vehicle};

fn sim_step(c: &mut Criterion) {
    let scenario = Scenario::load("paper").expect("built-in scenario");
    let command = |t: f64| scenario.command_m_s2(t);
    let disturbance = |t: f64| scenario.disturbance_accel_m_s2(t);
    for name in ["ucav-a", "ucav-b", "ucav-c"] {
        let airframe = Airframe::load(name).expect("built-in airframe");
        let start = Vehicle::trimmed(&airframe, 8000.0).expect("trim");
        c.bench_function(&format!("rk4_step_1ms/{name}"), |b| {
            let mut vehicle = start.clone();
            b.iter(|| {
                // Restart before the paper flight ends so every step is a valid one.
                if vehicle.time_s() > 90.0 {
                    vehicle = start.clone();
                }
                vehicle
                    .step(black_box(0.001), &command, &disturbance)
                    .expect("inside the envelope");
                black_box(vehicle.state().accel_m_s2)
            })
        });
    }
    let airframe = Airframe::load("ucav-a").expect("built-in airframe");
    let mut group = c.benchmark_group("paper_flight_100s");
    group.sample_size(10);
    group.bench_function("ucav-a", |b| {
        b.iter(|| {
            let mut vehicle = Vehicle::trimmed(&airframe, 8000.0).expect("trim");
            for _ in 0..scenario.steps() {
                vehicle
                    .step(scenario.dt_s, &command, &disturbance)
                    .expect("inside the envelope");
            }
            black_box(vehicle.state())
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    // No fonts on the build machines: criterion's plots would fail.
    config = Criterion::default().without_plots();
    targets = sim_step
}
criterion_main!(benches);
