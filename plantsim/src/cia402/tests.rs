//! The CiA 402 nodes driven frame by frame as a master would (lockstep: one period per
//! SYNC), without a bus.

use quartet_canopen::sdo::{AbortCode, Address, Request, Response, Value};
use quartet_dbc::CanFrame;
use quartet_model::Description;

use super::od::{self, OBJECTS};
use super::*;
use crate::faults::FaultPlan;
use quartet_canopen::od::Access;

fn plant(ids: [u8; 4]) -> (Cia402Plant, Vec<CanFrame>) {
    plant_with(ids, FaultPlan::default())
}

fn plant_with(ids: [u8; 4], plan: FaultPlan) -> (Cia402Plant, Vec<CanFrame>) {
    let core = PlantCore::new(&Description::default_robot(), PlantConfig::default(), plan).unwrap();
    let mut p = Cia402Plant::new(core, ids).unwrap();
    p.power_up();
    let mut out = vec![];
    p.take_due(f64::INFINITY, &mut out);
    (p, out)
}

/// What a lockstep runner does with one frame.
fn send(p: &mut Cia402Plant, f: &CanFrame) -> Vec<CanFrame> {
    let mut out = vec![];
    let sync = p.handle(f).unwrap();
    p.take_due(f64::INFINITY, &mut out);
    if sync {
        let t = p.time() + p.config().period_s;
        p.advance_to(t).unwrap();
        p.take_due(f64::INFINITY, &mut out);
    }
    out
}

fn sdo(p: &mut Cia402Plant, node: u8, r: Request) -> Response {
    let f = CanFrame::new(0x600 + node as u32, &r.encode()).unwrap();
    let out = send(p, &f);
    let resp: Vec<&CanFrame> = out
        .iter()
        .filter(|f| f.id() == 0x580 + node as u32)
        .collect();
    assert_eq!(resp.len(), 1, "one answer to {r:?}: {out:?}");
    Response::decode(resp[0].data()).unwrap()
}

fn at(index: u16, sub: u8) -> Address {
    Address { index, sub }
}

fn write(
    p: &mut Cia402Plant,
    node: u8,
    index: u16,
    sub: u8,
    value: Value,
) -> Result<(), AbortCode> {
    match sdo(
        p,
        node,
        Request::Download {
            at: at(index, sub),
            value,
        },
    ) {
        Response::Downloaded { at: a } if a == at(index, sub) => Ok(()),
        Response::Abort { code, .. } => Err(code),
        other => panic!("{other:?}"),
    }
}

fn read(p: &mut Cia402Plant, node: u8, index: u16, sub: u8) -> Result<Value, AbortCode> {
    match sdo(p, node, Request::Upload { at: at(index, sub) }) {
        Response::Uploaded { value, .. } => Ok(value),
        Response::Abort { code, .. } => Err(code),
        other => panic!("{other:?}"),
    }
}

fn nmt(p: &mut Cia402Plant, cs: u8, node: u8) -> Vec<CanFrame> {
    send(p, &CanFrame::new(0, &[cs, node]).unwrap())
}

/// The start-up the daemon will do: the shared RPDO (slot i for drive i), TPDO on every
/// SYNC, event timer 20 ms, CST, operational, enabled.
fn start(p: &mut Cia402Plant, ids: [u8; 4]) {
    for (slot, &id) in ids.iter().enumerate() {
        write(
            p,
            id,
            0x1400,
            1,
            Value::u32(0x8000_0000 | (0x200 + id as u32)),
        )
        .unwrap();
        write(p, id, 0x1600, 0, Value::u8(0)).unwrap();
        for k in 0..4 {
            let e = if k == slot { 0x6071_0010 } else { 0x0003_0010 };
            write(p, id, 0x1600, k as u8 + 1, Value::u32(e)).unwrap();
        }
        write(p, id, 0x1600, 0, Value::u8(4)).unwrap();
        write(p, id, 0x1400, 1, Value::u32(0x200)).unwrap();
        write(p, id, 0x1400, 2, Value::u8(1)).unwrap();
        write(p, id, 0x1400, 5, Value::u16(20)).unwrap();
        write(p, id, 0x6060, 0, Value::i8(10)).unwrap();
    }
    nmt(p, 1, 0);
    for &id in &ids {
        for cw in [0x06, 0x07, 0x0F] {
            write(p, id, 0x6040, 0, Value::u16(cw)).unwrap();
        }
    }
}

fn torques(t: [i16; 4]) -> CanFrame {
    let mut d = [0u8; 8];
    for (i, v) in t.iter().enumerate() {
        d[2 * i..2 * i + 2].copy_from_slice(&v.to_le_bytes());
    }
    CanFrame::new(0x200, &d).unwrap()
}

#[test]
fn nodes_boot_and_beat_at_their_heartbeat_time() {
    let ids = [5, 9, 17, 127];
    let (mut p, boot) = plant(ids);
    let seen: Vec<(u32, Vec<u8>)> = boot.iter().map(|f| (f.id(), f.data().to_vec())).collect();
    assert_eq!(
        seen,
        ids.map(|id| (0x700 + id as u32, vec![0u8])).to_vec(),
        "one boot-up message per node"
    );
    for id in ids {
        write(&mut p, id, 0x1017, 0, Value::u16(100)).unwrap();
    }
    p.advance_to(0.35).unwrap();
    let mut out = vec![];
    p.take_due(f64::INFINITY, &mut out);
    let hb: Vec<&CanFrame> = out.iter().filter(|f| f.id() == 0x705).collect();
    assert_eq!(hb.len(), 3, "{out:?}");
    assert!(hb.iter().all(|f| f.data() == [127]), "pre-operational");
}

#[test]
fn the_sdo_server_serves_every_object_and_aborts_as_cia_301_says() {
    let (mut p, _) = plant([1, 2, 3, 4]);
    for e in OBJECTS {
        let v = read(&mut p, 2, e.index, e.sub)
            .unwrap_or_else(|c| panic!("{:04X}:{}: {c}", e.index, e.sub));
        assert_eq!(v.len(), e.ty.size(), "{:04X}:{}", e.index, e.sub);
        if e.access != Access::Rw {
            assert_eq!(
                write(&mut p, 2, e.index, e.sub, v),
                Err(AbortCode::READ_ONLY)
            );
        }
    }
    assert_eq!(read(&mut p, 2, 0x1000, 0).unwrap().as_u32(), 0x0002_0192);
    assert_eq!(
        read(&mut p, 2, 0x1018, 4).unwrap().as_u32(),
        2,
        "serial = node id"
    );
    assert_eq!(read(&mut p, 2, 0x1400, 1).unwrap().as_u32(), 0x202);
    assert_eq!(
        read(&mut p, 2, 0x6076, 0).unwrap().as_u32(),
        47,
        "Kt 0.0234 N m/A × 2 A"
    );
    assert_eq!(read(&mut p, 2, 0x2000, 0), Err(AbortCode::NO_OBJECT));
    assert_eq!(read(&mut p, 2, 0x1018, 9), Err(AbortCode::NO_SUB));
    assert_eq!(
        write(&mut p, 2, 0x6060, 0, Value::i8(9)),
        Err(AbortCode::INVALID_VALUE),
        "CSV refused"
    );
    assert_eq!(
        write(&mut p, 2, 0x6060, 0, Value::u16(10)),
        Err(AbortCode::LENGTH)
    );
    assert_eq!(write(&mut p, 2, 0x6060, 0, Value::i8(10)), Ok(()));
    assert_eq!(read(&mut p, 2, 0x6060, 0).unwrap().as_i32(), 10);
    assert_eq!(
        p.stats().sdo_aborts,
        OBJECTS.iter().filter(|e| e.access != Access::Rw).count() as u64 + 4
    );
}

#[test]
fn pdo_mapping_follows_the_procedure_of_cia_301() {
    let (mut p, _) = plant([1, 2, 3, 4]);
    // The COB-ID of a valid PDO may not change; entries only with the count at 0.
    assert_eq!(
        write(&mut p, 1, 0x1400, 1, Value::u32(0x200)),
        Err(AbortCode::INVALID_VALUE)
    );
    assert_eq!(
        write(&mut p, 1, 0x1600, 1, Value::u32(0x6071_0010)),
        Err(AbortCode::DEVICE_STATE)
    );
    write(&mut p, 1, 0x1600, 0, Value::u8(0)).unwrap();
    assert_eq!(
        write(&mut p, 1, 0x1600, 1, Value::u32(0x6041_0010)),
        Err(AbortCode::NOT_MAPPABLE),
        "a TPDO object"
    );
    assert_eq!(
        write(&mut p, 1, 0x1600, 1, Value::u32(0x6071_0020)),
        Err(AbortCode::NOT_MAPPABLE),
        "wrong length"
    );
    assert_eq!(
        write(&mut p, 1, 0x1600, 1, Value::u32(0x0003_0020)),
        Err(AbortCode::NOT_MAPPABLE),
        "dummy of the wrong size"
    );
    write(&mut p, 1, 0x1A00, 0, Value::u8(0)).unwrap();
    for k in 1..=3 {
        write(&mut p, 1, 0x1A00, k, Value::u32(0x6064_0020)).unwrap();
    }
    assert_eq!(
        write(&mut p, 1, 0x1A00, 0, Value::u8(3)),
        Err(AbortCode::PDO_TOO_LONG),
        "96 bits"
    );
    assert_eq!(
        write(&mut p, 1, 0x1A00, 0, Value::u8(4)),
        Err(AbortCode::INCOMPATIBLE),
        "entry 4 empty"
    );
    assert_eq!(
        write(&mut p, 1, 0x1800, 2, Value::u8(255)),
        Err(AbortCode::INVALID_VALUE),
        "event-driven TPDO"
    );
}

#[test]
fn started_drives_follow_the_shared_rpdo_and_answer_every_sync() {
    let ids = [1, 2, 3, 4];
    let (mut p, _) = plant(ids);
    start(&mut p, ids);
    for id in ids {
        assert_eq!(
            read(&mut p, id, 0x6041, 0).unwrap().as_u32(),
            0x1237,
            "operation enabled, remote, following the target (CST)"
        );
    }
    let mut last = vec![];
    for _ in 0..200 {
        send(&mut p, &torques([500, -250, 0, 1000]));
        last = send(&mut p, &CanFrame::new(0x80, &[]).unwrap());
    }
    let tpdo: Vec<&CanFrame> = last
        .iter()
        .filter(|f| (0x181..=0x184).contains(&f.id()))
        .collect();
    assert_eq!(tpdo.len(), 4, "{last:?}");
    for f in &tpdo {
        assert_eq!(f.len(), 6);
        assert_eq!(u16::from_le_bytes([f.data()[0], f.data()[1]]), 0x1237);
    }
    // 500 ‰ of the rated torque is half the continuous current (2 A): 1 A in the winding.
    let core = p.core();
    for (n, want) in [(1, 1.0), (2, -0.5), (3, 0.0), (4, 2.0)] {
        let i = core.current(n);
        assert!((i - want).abs() < 0.15, "drive {n}: {i:.3} A for {want} A");
    }
    // The TPDO's position is what 0x6064 reads.
    let pos = i32::from_le_bytes(tpdo[0].data()[2..6].try_into().unwrap());
    assert_eq!(read(&mut p, 1, 0x6064, 0).unwrap().as_i32(), pos);
}

#[test]
fn a_silent_master_trips_the_event_timer_and_a_fault_reset_clears_it() {
    let ids = [1, 2, 3, 4];
    let (mut p, _) = plant(ids);
    start(&mut p, ids);
    for _ in 0..10 {
        send(&mut p, &torques([100; 4]));
        send(&mut p, &CanFrame::new(0x80, &[]).unwrap());
    }
    // No RPDO, no SYNC for 30 ms: the 20 ms event timer trips every drive.
    let t = p.time() + 0.030;
    p.advance_to(t).unwrap();
    let mut out = vec![];
    p.take_due(f64::INFINITY, &mut out);
    let emcy: Vec<(u32, u16, u8)> = out
        .iter()
        .filter(|f| (0x81..=0x84).contains(&f.id()))
        .map(|f| {
            (
                f.id(),
                u16::from_le_bytes([f.data()[0], f.data()[1]]),
                f.data()[2],
            )
        })
        .collect();
    assert_eq!(
        emcy,
        (1..=4)
            .map(|n| (0x80 + n, 0x8250, 0x11))
            .collect::<Vec<_>>(),
        "RPDO timeout: error register generic and communication (bits 0, 4)"
    );
    assert_eq!(
        read(&mut p, 3, 0x6041, 0).unwrap().as_u32(),
        0x0208,
        "fault"
    );
    assert_eq!(read(&mut p, 3, 0x1001, 0).unwrap().as_u32(), 0x11);
    // Fault reset (rising edge of bit 7): switch on disabled, an EMCY "error reset".
    write(&mut p, 3, 0x6040, 0, Value::u16(0x0000)).unwrap();
    let f = CanFrame::new(
        0x603,
        &Request::Download {
            at: at(0x6040, 0),
            value: Value::u16(0x0080),
        }
        .encode(),
    )
    .unwrap();
    let out = send(&mut p, &f);
    assert!(
        out.iter()
            .any(|f| f.id() == 0x83 && f.data()[..3] == [0, 0, 0]),
        "{out:?}"
    );
    assert_eq!(read(&mut p, 3, 0x6041, 0).unwrap().as_u32(), 0x0240);
}

#[test]
fn nmt_commands_govern_pdos_and_resets_restore_the_defaults() {
    let ids = [1, 2, 3, 4];
    let (mut p, _) = plant(ids);
    start(&mut p, ids);
    // Pre-operational: no TPDOs, and an enabled drive is disabled (no stale torque).
    nmt(&mut p, 128, 2);
    send(&mut p, &torques([100; 4]));
    let out = send(&mut p, &CanFrame::new(0x80, &[]).unwrap());
    let ids_seen: Vec<u32> = out.iter().map(|f| f.id()).collect();
    assert!(
        !ids_seen.contains(&0x182) && ids_seen.contains(&0x181),
        "{ids_seen:x?}"
    );
    assert_eq!(p.node(1).state, State::SwitchOnDisabled);
    // Reset node: boot-up again, dictionary at its defaults.
    let out = nmt(&mut p, 129, 2);
    assert!(
        out.iter().any(|f| f.id() == 0x702 && f.data() == [0]),
        "{out:?}"
    );
    assert_eq!(read(&mut p, 2, 0x6060, 0).unwrap().as_i32(), 0);
    assert_eq!(read(&mut p, 2, 0x1400, 1).unwrap().as_u32(), 0x202);
    // Stopped: the node answers no SDO.
    nmt(&mut p, 2, 2);
    let f = CanFrame::new(0x602, &Request::Upload { at: at(0x1000, 0) }.encode()).unwrap();
    assert!(send(&mut p, &f).iter().all(|f| f.id() != 0x582));
}

#[test]
fn the_eds_in_the_repository_is_the_dictionary() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cia402.eds");
    let want = od::eds();
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "plantsim/cia402.eds differs from the dictionary: UPDATE_SNAPSHOTS=1 cargo test -p quartet-plantsim cia402 and review"
    );
}

#[test]
fn the_eds_reads_back_as_the_dictionary_with_quartet_canopen() {
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cia402.eds"),
    )
    .unwrap();
    let eds = quartet_canopen::eds::parse(&text).unwrap();
    assert_eq!(eds.product_name, "quartet-plantsim CiA 402 drive");
    assert_eq!(eds.entries.len(), OBJECTS.len());
    for (got, want) in eds.entries.iter().zip(OBJECTS) {
        assert_eq!(
            (got.index, got.sub, got.name.as_str(), got.ty, got.access),
            (want.index, want.sub, want.name, Some(want.ty), want.access)
        );
        assert_eq!(got.default, want.default, "{:04X}:{}", want.index, want.sub);
        assert_eq!(
            got.pdo_mapping,
            want.map != quartet_canopen::od::PdoMapping::No
        );
    }
    let records: Vec<u16> = eds.records.iter().map(|r| r.0).collect();
    assert_eq!(records, od::RECORDS.map(|r| r.0));
    // And it has every object the daemon's start-up uses, as the start-up uses it.
    assert_eq!(
        quartet_canopen::master::eds_shortfalls(&eds),
        Vec::<String>::new()
    );
}

#[test]
fn node_ids_are_checked() {
    let core = || {
        PlantCore::new(
            &Description::default_robot(),
            PlantConfig::default(),
            FaultPlan::default(),
        )
        .unwrap()
    };
    assert_eq!(
        Cia402Plant::new(core(), [1, 2, 2, 4]).err().unwrap(),
        "node id 2 given twice"
    );
    assert_eq!(
        Cia402Plant::new(core(), [1, 2, 3, 128]).err().unwrap(),
        "node id 128 of drive 4: must be 1..=127"
    );
}

#[test]
fn a_planned_bus_silence_silences_the_nodes_both_ways_and_a_heartbeat_loss_one_drive() {
    let ids = [1, 2, 3, 4];
    let plan = FaultPlan::parse(
        "[[bus_silence]]\nfrom_s = 0.5\nduration_s = 0.05\n\
         [[heartbeat_loss]]\ndrive = 2\nfrom_s = 0.7\nduration_s = 0.25\n",
    )
    .unwrap();
    let (mut p, _) = plant_with(ids, plan);
    start(&mut p, ids);
    for id in ids {
        write(&mut p, id, 0x1017, 0, Value::u16(20)).unwrap();
    }
    let sync = CanFrame::new(0x80, &[]).unwrap();
    // One SYNC per period up to 1 s: what came from the nodes, and when.
    let mut seen: Vec<(f64, CanFrame)> = vec![];
    let mut sdo_in_silence = None;
    while p.time() < 1.0 {
        send(&mut p, &torques([0; 4]));
        let t = p.time();
        seen.extend(send(&mut p, &sync).into_iter().map(|f| (t, f)));
        if (0.52..0.521).contains(&t) {
            // An SDO request in the silence: nobody hears it, nobody answers.
            let req = Request::Upload { at: at(0x6041, 0) };
            let f = CanFrame::new(0x601, &req.encode()).unwrap();
            sdo_in_silence = Some(send(&mut p, &f).len());
        }
    }
    assert_eq!(sdo_in_silence, Some(0), "no answer in the silence");
    let count = |id: u32, t0: f64, t1: f64| {
        seen.iter()
            .filter(|(t, f)| f.id() == id && *t >= t0 && *t < t1)
            .count()
    };
    // Nothing at all in [0.5, 0.55): no TPDO, no heartbeat, no EMCY.
    assert_eq!(
        seen.iter().filter(|(t, _)| (0.5..0.55).contains(t)).count(),
        0
    );
    let silenced = p.core().injected().silenced;
    assert!(silenced >= 2 * 50 + 4 * 2, "{silenced} frames silenced");
    // The silence outlasted the 20 ms event timers: every drive tripped in it (its EMCY
    // lost with everything else, as the plant's native frames are) and reports Fault in
    // its first TPDO after it.
    assert_eq!(count(0x81, 0.5, 1.0), 0);
    let (t, tpdo) = seen
        .iter()
        .find(|(t, f)| *t >= 0.55 && f.id() == 0x181)
        .unwrap();
    assert!(*t < 0.552, "first TPDO after the silence at {t}");
    assert_eq!(u16::from_le_bytes([tpdo.data()[0], tpdo.data()[1]]), 0x0208);
    // Drive u2's heartbeats (every 20 ms) missing in [0.7, 0.95), the others' not.
    assert_eq!(count(0x702, 0.7, 0.95), 0);
    assert_eq!(count(0x701, 0.7, 0.95), 12);
    assert!(count(0x702, 0.95, 1.0) >= 2);
    // Each one lost is counted: u2 sent exactly that many fewer than u1.
    let lost = count(0x701, 0.0, 1.0) - count(0x702, 0.0, 1.0);
    assert!((12..=13).contains(&lost), "{lost}");
    assert_eq!(p.core().injected().heartbeats_lost, [0, lost as u64, 0, 0]);
}

#[test]
fn the_rpdo_deadline_trips_while_sync_goes_on() {
    let ids = [1, 2, 3, 4];
    let (mut p, _) = plant(ids);
    start(&mut p, ids);
    let sync = CanFrame::new(0x80, &[]).unwrap();
    for _ in 0..10 {
        send(&mut p, &torques([100; 4]));
        send(&mut p, &sync);
    }
    let last_rpdo = p.time() - p.config().period_s;
    // SYNC every period, no RPDO: the 20 ms event timer runs out while SYNC still comes.
    let mut emcy_at = None;
    for _ in 0..40 {
        let out = send(&mut p, &sync);
        if emcy_at.is_none()
            && out
                .iter()
                .any(|f| f.id() == 0x81 && f.data()[..2] == 0x8250u16.to_le_bytes())
        {
            emcy_at = Some(p.time());
        }
    }
    let after_ms = (emcy_at.expect("an RPDO-timeout EMCY") - last_rpdo) * 1e3;
    assert!(
        (20.0..=22.0).contains(&after_ms),
        "{after_ms} ms after the last RPDO"
    );
    assert_eq!(
        read(&mut p, 2, 0x6041, 0).unwrap().as_u32(),
        0x0208,
        "fault"
    );
}

/// The nodes that sent an RPDO-timeout EMCY (0x8250) among `out`.
fn rpdo_timeouts(out: &[CanFrame]) -> Vec<u32> {
    out.iter()
        .filter(|f| (0x81..=0xFF).contains(&f.id()) && f.data()[..2] == 0x8250u16.to_le_bytes())
        .map(|f| f.id() - 0x80)
        .collect()
}

#[test]
fn each_node_keeps_its_own_rpdo_deadline() {
    // Issue 30, D1: one watchdog for all four, set by whichever node's 0x1400:05 was
    // written last, and armed at power-up although 0x1400:05 read 0: a node at 1000 ms
    // tripped at 30 ms because another's 30 ms was written after it, and a node with its
    // timer off faulted when SYNC stopped.
    let ids = [1, 2, 3, 4];
    let (mut p, _) = plant(ids);
    start(&mut p, ids);
    write(&mut p, 1, 0x1400, 5, Value::u16(1000)).unwrap();
    write(&mut p, 2, 0x1400, 5, Value::u16(1000)).unwrap();
    write(&mut p, 4, 0x1400, 5, Value::u16(0)).unwrap();
    write(&mut p, 3, 0x1400, 5, Value::u16(30)).unwrap(); // last written
    assert_eq!(read(&mut p, 4, 0x1400, 5).unwrap().as_u32(), 0);
    let sync = CanFrame::new(0x80, &[]).unwrap();
    for _ in 0..10 {
        send(&mut p, &torques([0; 4])); // the mechanism at rest: node 4 holds it for seconds
        send(&mut p, &sync);
    }
    // The master falls silent: at 100 ms only node 3 (30 ms) has faulted …
    let mut out = vec![];
    let t0 = p.time();
    p.advance_to(t0 + 0.1).unwrap();
    p.take_due(f64::INFINITY, &mut out);
    assert_eq!(rpdo_timeouts(&out), [3]);
    // … at 1.1 s nodes 1 and 2 (1000 ms) too; node 4 (off) never, not after 5 s.
    out.clear();
    p.advance_to(t0 + 1.1).unwrap();
    p.take_due(f64::INFINITY, &mut out);
    let mut late = rpdo_timeouts(&out);
    late.sort();
    assert_eq!(late, [1, 2]);
    out.clear();
    p.advance_to(t0 + 5.0).unwrap();
    p.take_due(f64::INFINITY, &mut out);
    assert_eq!(rpdo_timeouts(&out), Vec::<u32>::new());
    assert_eq!(
        read(&mut p, 4, 0x6041, 0).unwrap().as_u32() & 0x6F,
        0x27,
        "node 4 still enabled"
    );
}

#[test]
fn a_node_is_not_monitored_before_its_first_rpdo() {
    // Powered up and enabled without a single RPDO: nothing trips, whatever the timer.
    let ids = [1, 2, 3, 4];
    let (mut p, _) = plant(ids);
    start(&mut p, ids);
    let mut out = vec![];
    let t0 = p.time();
    p.advance_to(t0 + 1.0).unwrap();
    p.take_due(f64::INFINITY, &mut out);
    assert_eq!(rpdo_timeouts(&out), Vec::<u32>::new());
}

#[test]
fn transmission_types_and_cob_ids_as_cia_301_allows_them() {
    // Issue 30, D2: 255, the RPDO's own default, was refused on write (only 1..=240), so
    // canopen's rpdo.read(); rpdo.save() failed with 0x06090030 after disabling the RPDO.
    // D3: restricted COB-IDs were accepted (node 30 sent a boot-up for node 20).
    let ids = [10, 20, 30, 40];
    let (mut p, _) = plant(ids);
    assert_eq!(read(&mut p, 10, 0x1400, 2).unwrap().as_u32(), 255);
    for t in [255, 254, 1, 240] {
        assert_eq!(
            write(&mut p, 10, 0x1400, 2, Value::u8(t)),
            Ok(()),
            "RPDO type {t}"
        );
        assert_eq!(read(&mut p, 10, 0x1400, 2).unwrap().as_u32(), t as u32);
    }
    for t in [0, 241, 252, 253] {
        assert_eq!(
            write(&mut p, 10, 0x1400, 2, Value::u8(t)),
            Err(AbortCode::INVALID_VALUE),
            "RPDO type {t}"
        );
    }
    assert_eq!(
        write(&mut p, 10, 0x1800, 2, Value::u8(255)),
        Err(AbortCode::INVALID_VALUE),
        "an event-driven TPDO: not implemented, refused"
    );
    // Restricted CAN-IDs, for the RPDO and the TPDO alike (disabled, then enabled).
    for id in [
        0x000, 0x001, 0x07F, 0x101, 0x180, 0x581, 0x5FF, 0x601, 0x67F, 0x6E0, 0x6FF, 0x701, 0x714,
        0x77F, 0x780, 0x7FF,
    ] {
        for (index, node) in [(0x1400, 30), (0x1800, 30)] {
            assert_eq!(
                write(&mut p, node, index, 1, Value::u32(0x8000_0000 | id)),
                Err(AbortCode::INVALID_VALUE),
                "{index:#x} COB-ID {id:#x}"
            );
        }
    }
    // What is left is allowed: a PDO's own range, moved to another node's free slot.
    assert_eq!(
        write(&mut p, 30, 0x1800, 1, Value::u32(0x8000_0000 | 0x281)),
        Ok(())
    );
    assert_eq!(write(&mut p, 30, 0x1800, 1, Value::u32(0x281)), Ok(()));
    assert_eq!(AbortCode::INVALID_VALUE.0, 0x0609_0030);
}

#[test]
fn a_pdo_read_then_saved_back_round_trips_on_every_node() {
    // What canopen's node.pdo.read(); node.pdo.save() does, on the objects the EDS names:
    // each parameter and mapping read; then the PDO disabled, the count 0, the entries,
    // the count, the transmission type, the event timer (RPDO), the COB-ID enabled again.
    let ids = [127, 1, 64, 2];
    let (mut p, _) = plant(ids);
    for &id in &ids {
        for (param, map) in [(0x1400u16, 0x1600u16), (0x1800, 0x1A00)] {
            let cob = read(&mut p, id, param, 1).unwrap().as_u32();
            let ttype = read(&mut p, id, param, 2).unwrap().as_u32() as u8;
            let n = read(&mut p, id, map, 0).unwrap().as_u32() as u8;
            let entries: Vec<u32> = (1..=4)
                .map(|k| read(&mut p, id, map, k).unwrap().as_u32())
                .collect();
            let timer = (param == 0x1400).then(|| read(&mut p, id, param, 5).unwrap().as_u32());
            write(&mut p, id, param, 1, Value::u32(cob | 0x8000_0000)).unwrap();
            write(&mut p, id, map, 0, Value::u8(0)).unwrap();
            for (k, e) in entries.iter().enumerate() {
                write(&mut p, id, map, k as u8 + 1, Value::u32(*e)).unwrap();
            }
            write(&mut p, id, map, 0, Value::u8(n)).unwrap();
            write(&mut p, id, param, 2, Value::u8(ttype))
                .unwrap_or_else(|c| panic!("node {id} {param:#x}:02 = {ttype}: {c}"));
            if let Some(t) = timer {
                write(&mut p, id, param, 5, Value::u16(t as u16)).unwrap();
            }
            write(&mut p, id, param, 1, Value::u32(cob)).unwrap();
            assert_eq!(read(&mut p, id, param, 1).unwrap().as_u32(), cob);
            assert_eq!(read(&mut p, id, param, 2).unwrap().as_u32(), ttype as u32);
            assert_eq!(read(&mut p, id, map, 0).unwrap().as_u32(), n as u32);
        }
    }
}

#[test]
fn quick_stop_active_is_a_state_of_its_own_with_its_ways_out() {
    // Issue 30, D6: the node went straight to Switch on disabled, so canopen's
    // BaseNode402 `state = 'QUICK STOP ACTIVE'` timed out.
    let ids = [1, 2, 3, 4];
    let (mut p, _) = plant(ids);
    start(&mut p, ids);
    let sw = |p: &mut Cia402Plant| read(p, 2, 0x6041, 0).unwrap().as_u32();
    write(&mut p, 2, 0x6040, 0, Value::u16(0x0002)).unwrap(); // quick stop (11)
    assert_eq!(
        sw(&mut p),
        0x0217,
        "quick stop active, voltage enabled, remote"
    );
    for _ in 0..100 {
        send(&mut p, &torques([300; 4]));
        send(&mut p, &CanFrame::new(0x80, &[]).unwrap());
    }
    assert_eq!(sw(&mut p), 0x0217, "it stays, at zero torque");
    assert_eq!(p.core().drive_state(2), quartet_dbc::DriveState::Disabled);
    write(&mut p, 2, 0x6040, 0, Value::u16(0x000F)).unwrap(); // enable operation (16)
    assert_eq!(sw(&mut p), 0x1237, "operation enabled again");
    write(&mut p, 2, 0x6040, 0, Value::u16(0x0002)).unwrap();
    write(&mut p, 2, 0x6040, 0, Value::u16(0x0000)).unwrap(); // disable voltage (12)
    assert_eq!(sw(&mut p), 0x0240, "switch on disabled");
}

#[test]
fn every_sync_is_answered_whether_or_not_an_rpdo_came_before_it() {
    // With the kernel's SYNC the master's RPDO may miss a period: the nodes answer every
    // SYNC all the same (at a 10 ms period, as the vcan drills with the kernel's SYNC run).
    let ids = [1, 2, 3, 4];
    let core = PlantCore::new(
        &Description::default_robot(),
        PlantConfig {
            period_s: 0.01,
            ..PlantConfig::default()
        },
        FaultPlan::default(),
    )
    .unwrap();
    let mut p = Cia402Plant::new(core, ids).unwrap();
    p.power_up();
    p.take_due(f64::INFINITY, &mut vec![]);
    start(&mut p, ids);
    let sync = CanFrame::new(0x80, &[]).unwrap();
    let mut answered = vec![];
    for i in 0..20 {
        if i % 3 != 1 {
            send(&mut p, &torques([10, 10, 10, 10]));
        }
        let out = send(&mut p, &sync);
        let mut nodes: Vec<u32> = out
            .iter()
            .filter(|f| (0x181..=0x184).contains(&f.id()))
            .map(|f| f.id())
            .collect();
        nodes.sort();
        answered.push(nodes);
    }
    assert!(
        answered.iter().all(|a| a == &[0x181, 0x182, 0x183, 0x184]),
        "{answered:?}"
    );
}
