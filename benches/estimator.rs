//! Per-step cost of both methods, side by side in one run.
//!
//! `cargo bench --bench estimator`. Each benchmark runs a whole recorded drive (the paper's
//! 2.5° ramp at 60 km/h, μ = 0.4, sensor noise on: 1001 samples at 100 Hz) through a fresh
//! estimator, so the state evolves as it does in use; divan's throughput column gives steps
//! per second and the per-step time is the drive's time divided by 1001.

use std::sync::LazyLock;

use divan::counter::ItemsCount;
use frictiond::estimator::smhe::{SmheInput, SmheProblem, solve_clarabel, solve_fast};
use frictiond::estimator::{self, Axles, EstimatorParams, Measurement, Method, VehicleParams};
use frictiond::sim::scenario::Overrides;
use frictiond::sim::vehicle::TruthParams;
use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};

fn main() {
    divan::main();
}

static DRIVE: LazyLock<Vec<Measurement>> = LazyLock::new(|| {
    let sc = Scenario::new(ScenarioKind::Ramp, &Overrides::default());
    simulate(&sc, &TruthParams::default(), &SensorModel::default())
        .iter()
        .map(|s| s.measurement())
        .collect()
});

fn params() -> EstimatorParams {
    TruthParams::default().estimator_params()
}

fn drive(bencher: divan::Bencher, method: Method) {
    let drive = &*DRIVE;
    bencher
        .counter(ItemsCount::new(drive.len()))
        .with_inputs(|| estimator::build(method, params()))
        .bench_local_refs(|est| {
            for m in drive {
                divan::black_box(est.step(m));
            }
        });
}

#[divan::bench(sample_count = 30, sample_size = 1)]
fn hierarchical_drive(bencher: divan::Bencher) {
    drive(bencher, Method::Hierarchical);
}

#[divan::bench(sample_count = 10, sample_size = 1)]
fn mhe_drive(bencher: divan::Bencher) {
    drive(bencher, Method::Mhe);
}

fn smhe_problem() -> SmheProblem {
    let input = SmheInput {
        ay: 3.1,
        yaw_rate: 0.188,
        yaw_rate_prev: 0.187,
        steer: 0.0436,
        dt: 0.01,
        speed: 16.7,
        front_longitudinal: 260.0,
    };
    let prior = Axles::new(2300.0, 1540.0);
    let limit = Axles::new(8000.0, 6000.0);
    SmheProblem::new(
        &VehicleParams::default(),
        estimator::default_smhe_weights(0.01),
        &input,
        prior,
        limit,
        1.2,
    )
}

#[divan::bench]
fn smhe_fast_path(bencher: divan::Bencher) {
    let p = smhe_problem();
    bencher.bench(|| solve_fast(divan::black_box(&p)));
}

#[divan::bench]
fn smhe_clarabel(bencher: divan::Bencher) {
    let p = smhe_problem();
    bencher.bench(|| solve_clarabel(divan::black_box(&p)));
}
