//! One cycle of the bridge (criterion): what the control thread does between its wake-up
//! and the command frames leaving, in lockstep with the emulated drives along Fig. 7, for
//! every controller: drain and check the four answers, estimate, supervise, the
//! controller's step, DEMUX and limits, the command frames, the records pushed into the
//! ring. The drives' answers and the recorder's pops are outside the timed region.
//!
//! `cargo bench -p quartet-runtime --bench cycle`. Beside `controller_step/*` of
//! `cargo bench -p quartet-control --bench control` it says what the cycle adds to the
//! controller's step (issue 13: the demo's compute is the whole cycle's).

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use quartet_can::transport::embedded::{EmbeddedBus, EmbeddedNode};
use quartet_can::transport::{Bus, Received};
use quartet_control::ControllerKind;
use quartet_dbc::CanFrame;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};
use quartet_plantsim::{FaultPlan, PlantConfig, PlantCore};
use quartet_record::Record;
use quartet_runtime::bridge::Bridge;
use quartet_runtime::config::DaemonConfig;
use quartet_runtime::safety::SafetyState;
use quartet_runtime::spsc::{self, Consumer, Producer};

/// Cycles of one pass along Fig. 7 (4.5 s of motion and a little of the hold), after which
/// the rig starts again.
const PASS: u64 = 4600;
/// Cycles before timing starts: enabling is over, the motion under way.
const WARM_UP: u64 = 300;

/// The bridge and the emulated drives on the embedded bus, `k` cycles in.
struct Rig {
    bridge: Bridge,
    daemon: EmbeddedNode,
    drives: EmbeddedNode,
    plant: PlantCore,
    producer: Producer<Record>,
    consumer: Consumer<Record>,
    out: Vec<CanFrame>,
    k: u64,
}

impl Rig {
    fn new(kind: ControllerKind) -> Rig {
        let desc = Description::default_robot();
        let cfg = DaemonConfig {
            controller: kind,
            ..DaemonConfig::default()
        };
        let bus = EmbeddedBus::new(1 << 14);
        let mut plant =
            PlantCore::new(&desc, PlantConfig::default(), FaultPlan::default()).unwrap();
        plant.power_up();
        let (producer, consumer) = spsc::channel(1 << 12);
        let mut rig = Rig {
            bridge: Bridge::new(&cfg, Robot::nominal(&desc), Trajectory::fig7()),
            daemon: bus.node("daemon"),
            drives: bus.node("drives"),
            plant,
            producer,
            consumer,
            out: Vec::with_capacity(64),
            k: 0,
        };
        while rig.k < WARM_UP {
            rig.cycle();
        }
        assert_eq!(rig.bridge.state(), SafetyState::Running, "{}", kind.name());
        rig
    }

    /// One cycle, timed; then the records are popped and the drives answer (not timed).
    fn cycle(&mut self) -> Duration {
        let now = 1_000_000_000 + self.k * 1_000_000;
        let producer = &mut self.producer;
        let t0 = Instant::now();
        self.bridge.cycle(now, &mut self.daemon, None, &mut |r| {
            producer.push(r);
        });
        let took = t0.elapsed();
        while self.consumer.pop().is_some() {}
        while let Some(Received::Frame(rx)) = self.drives.recv(Duration::ZERO).unwrap() {
            if self.plant.handle(&rx.frame).unwrap() {
                self.plant.take_due(f64::INFINITY, &mut self.out);
                self.plant.advance_to(self.plant.time() + 1e-3).unwrap();
            }
            self.plant.take_due(f64::INFINITY, &mut self.out);
        }
        for f in self.out.drain(..) {
            self.drives.send(&f).unwrap();
        }
        self.k += 1;
        took
    }
}

fn bridge_cycle(c: &mut Criterion) {
    let mut g = c.benchmark_group("bridge_cycle");
    for kind in ControllerKind::ALL {
        g.bench_function(kind.name(), |b| {
            let mut rig = Rig::new(kind);
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    if rig.k >= PASS {
                        rig = Rig::new(kind);
                    }
                    total += rig.cycle();
                }
                total
            });
            assert_eq!(rig.bridge.state(), SafetyState::Running, "{}", kind.name());
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(5));
    targets = bridge_cycle
}
criterion_main!(benches);
