//! Lockstep simulation speed of the four drives (20 kHz current loops) and the mechanism,
//! without a controller in the loop: one simulated second = 1000 command frames handled,
//! answered and integrated. `cargo bench -p quartet-plantsim`; target ≥ 50× real time.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use quartet_dbc::e2e::AliveCounter;
use quartet_dbc::{CurrentCommand, CurrentEnable, DriveControl, Request};
use quartet_model::Description;
use quartet_plantsim::{FaultPlan, PlantConfig, PlantCore};

fn one_simulated_second(c: &mut Criterion) {
    let desc = Description::default_robot();
    let mut ctl = DriveControl::new();
    ctl.set_target_node(0).unwrap().set_request(Request::Enable);
    let enable = ctl.seal(0);
    c.bench_function("plantsim/lockstep_one_simulated_second", |b| {
        b.iter(|| {
            let mut core =
                PlantCore::new(&desc, PlantConfig::default(), FaultPlan::default()).unwrap();
            let mut out = Vec::with_capacity(64);
            core.handle(&enable).unwrap();
            let mut counter = AliveCounter::default();
            for k in 0..1000 {
                let mut cmd = CurrentCommand::new();
                let i = 0.3 * ((k as f64) * 0.01).sin();
                for n in 1..=4 {
                    cmd.set_current_setpoint_a(n, i)
                        .unwrap()
                        .set_current_enable(n, CurrentEnable::ApplySetpoint)
                        .unwrap();
                }
                core.handle(&cmd.seal(counter.next_value())).unwrap();
                core.advance_to(core.time() + 1e-3).unwrap();
                core.take_due(f64::INFINITY, &mut out);
                out.clear();
            }
            black_box(core.time())
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(4)).sample_size(20);
    targets = one_simulated_second
}
criterion_main!(benches);
