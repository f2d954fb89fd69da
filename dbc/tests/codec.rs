//! Round trips of every message and every signal through the generated codec, the generic
//! metadata codec, decode errors, rounding and range checks.

use proptest::prelude::*;
use quartet_dbc::e2e::frame_crc;
use quartet_dbc::{
    decode, CurrentCommand, CurrentEnable, DecodeError, DriveControl, DriveEmergency,
    DriveFeedback, DriveHeartbeat, DriveState, EncodeError, FaultCode, Message, MessageDef,
    Request, SignalDef, MESSAGES,
};

/// Every raw value a signal may carry (within the DBC range and the bit field).
fn raw_range(s: &SignalDef) -> (i64, i64) {
    let (lo, hi) = s.raw_limits();
    let rmin = ((s.min - s.offset) / s.factor).round() as i64;
    let rmax = ((s.max - s.offset) / s.factor).round() as i64;
    (rmin.max(lo), rmax.min(hi))
}

fn encode_raws(
    m: &MessageDef,
    pick: impl Fn(&SignalDef) -> i64,
    counter: u8,
) -> quartet_dbc::CanFrame {
    m.encode_with(|s| (!s.is_e2e()).then(|| s.raw_to_phys(pick(s))), counter)
        .unwrap()
}

fn check_decodes_to(
    m: &MessageDef,
    frame: &quartet_dbc::CanFrame,
    pick: impl Fn(&SignalDef) -> i64,
    counter: u8,
) {
    assert_eq!(frame.id(), m.id as u32);
    assert_eq!(frame.len(), m.dlc);
    for s in m.signals.iter().filter(|s| !s.is_e2e()) {
        assert_eq!(s.raw(frame.data()), pick(s), "{}.{}", m.name, s.name);
    }
    assert_eq!(
        m.counter_signal().unwrap().raw(frame.data()),
        counter as i64
    );
    assert_eq!(m.crc_ok(frame.data()), Some(true));
    let typed = decode(m.id, frame.data()).unwrap_or_else(|e| panic!("{}: {e}", m.name));
    assert_eq!(typed.id(), m.id);
    assert_eq!(typed.def().name, m.name);
    assert_eq!(typed.data(), frame.data());
}

#[test]
fn every_message_round_trips_at_min_max_and_zero() {
    for m in &MESSAGES {
        for (k, pick) in [
            (
                "min",
                Box::new(|s: &SignalDef| raw_range(s).0) as Box<dyn Fn(&SignalDef) -> i64>,
            ),
            ("max", Box::new(|s: &SignalDef| raw_range(s).1)),
            (
                "zero",
                Box::new(|s: &SignalDef| 0i64.clamp(raw_range(s).0, raw_range(s).1)),
            ),
        ] {
            let counter = (m.id as u8).wrapping_add(k.len() as u8) & 0x0F;
            let f = encode_raws(m, &pick, counter);
            check_decodes_to(m, &f, &pick, counter);
        }
    }
}

fn message_and_raws() -> impl Strategy<Value = (usize, Vec<i64>, u8)> {
    (0..MESSAGES.len()).prop_flat_map(|i| {
        let ranges: Vec<_> = MESSAGES[i]
            .signals
            .iter()
            .map(|s| {
                let (lo, hi) = raw_range(s);
                lo..=hi
            })
            .collect();
        (Just(i), ranges, 0u8..16)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_values_round_trip_exactly((i, raws, counter) in message_and_raws()) {
        let m = &MESSAGES[i];
        let pick = |s: &SignalDef| raws[m.signals.iter().position(|x| x.name == s.name).unwrap()];
        let f = encode_raws(m, pick, counter);
        check_decodes_to(m, &f, pick, counter);
    }

    #[test]
    fn physical_values_round_to_the_nearest_step((i, raws, _c) in message_and_raws(), frac in -0.49f64..0.49) {
        // A physical value off the grid by less than half a step encodes to the nearest raw
        // value (dbc-codegen would truncate towards zero).
        let m = &MESSAGES[i];
        for (s, &raw) in m.signals.iter().zip(&raws) {
            let (lo, hi) = raw_range(s);
            let step = frac * s.factor;
            if (raw == lo && step < 0.0) || (raw == hi && step > 0.0) {
                continue; // off the grid beyond the range's end: covered by the range tests
            }
            let v = s.raw_to_phys(raw) + step;
            let got = s.phys_to_raw(v).map_err(|e| e.to_string());
            let ctx = format!("{}.{} = {v}", m.name, s.name);
            prop_assert_eq!(got, Ok(raw), "{}", ctx);
        }
    }

    #[test]
    fn any_corrupted_byte_is_caught_by_the_crc(i in 0..MESSAGES.len(), byte in 0usize..8, flip in 1u8..=255) {
        let m = &MESSAGES[i];
        let f = encode_raws(m, |s| raw_range(s).0, 5);
        let mut d = f.data().to_vec();
        let b = byte % d.len();
        d[b] ^= flip;
        // A single corrupted byte always changes a CRC-8 (the CRC detects every burst <= 8 bits).
        let bad_crc = matches!(decode(m.id, &d), Err(DecodeError::BadCrc { .. }));
        prop_assert!(bad_crc, "{} byte {} ^ {:#04x} not caught", m.name, b, flip);
    }
}

#[test]
fn typed_messages_encode_what_they_are_told() {
    let mut cmd = CurrentCommand::new();
    cmd.set_current_setpoint1_a(1.25)
        .unwrap()
        .set_current_setpoint2_a(-10.0)
        .unwrap()
        .set_current_setpoint3_a(10.0)
        .unwrap()
        .set_current_setpoint_a(4, -0.005)
        .unwrap()
        .set_current_enable1(CurrentEnable::ApplySetpoint)
        .set_current_enable(3, CurrentEnable::ApplySetpoint)
        .unwrap();
    let f = cmd.seal(9);
    let data = f.data();
    // Raw values: 250, -2000, 2000, -1 in 12-bit two's complement, enable bits 0b0101,
    // counter 9, then the CRC over 00 01 + bytes 0..6.
    let word = u64::from_le_bytes(data.try_into().unwrap());
    assert_eq!(word & 0xFFF, 250);
    assert_eq!((word >> 12) & 0xFFF, (-2000i64 as u64) & 0xFFF);
    assert_eq!((word >> 24) & 0xFFF, 2000);
    assert_eq!((word >> 36) & 0xFFF, 0xFFF);
    assert_eq!((word >> 48) & 0xF, 0b0101);
    assert_eq!((word >> 52) & 0xF, 9);
    assert_eq!(data[7], frame_crc(0x100, data, 7));
    let Message::CurrentCommand(back) = decode(0x100, data).unwrap() else {
        panic!()
    };
    assert_eq!(back.current_setpoint1_a(), 1.25);
    assert_eq!(back.current_setpoint_a(2), Some(-10.0));
    assert_eq!(back.current_setpoint_a(4), Some(-0.005));
    assert_eq!(back.current_setpoint_a(5), None);
    assert_eq!(back.current_enable2(), CurrentEnable::ZeroCurrent);
    assert_eq!(back.current_enable(3), Some(CurrentEnable::ApplySetpoint));
    assert_eq!(back.alive_counter(), 9);
    assert!(back.crc_ok());
}

#[test]
fn setters_round_to_nearest_and_reject_out_of_range_without_changing_the_message() {
    let mut cmd = CurrentCommand::new();
    cmd.set_current_setpoint1_a(0.0099).unwrap(); // 1.98 steps -> 2 (truncation would give 1)
    assert_eq!(cmd.current_setpoint1_raw(), 2);
    cmd.set_current_setpoint1_a(-0.0126).unwrap(); // -2.52 -> -3
    assert_eq!(cmd.current_setpoint1_raw(), -3);
    let before = cmd;
    let e = cmd.set_current_setpoint1_a(10.01).unwrap_err();
    assert_eq!(
        e,
        EncodeError::OutOfRange {
            signal: "CurrentSetpoint1",
            value: 10.01,
            min: -10.0,
            max: 10.0
        }
    );
    assert!(cmd.set_current_setpoint2_a(f64::NAN).is_err());
    assert!(cmd.set_current_setpoint_a(0, 1.0).is_err());
    assert_eq!(cmd, before);

    let mut fb = DriveFeedback::new(2).unwrap();
    fb.set_encoder_counts((1 << 20) - 1).unwrap();
    assert!(fb.set_encoder_counts(1 << 20).is_err());
    assert_eq!(fb.encoder_counts(), (1 << 20) - 1);
    assert!(DriveFeedback::new(5).is_none());
}

#[test]
fn families_carry_their_node_and_identifier() {
    for (node, id) in [(1u8, 0x181u16), (2, 0x182), (3, 0x183), (4, 0x184)] {
        let mut fb = DriveFeedback::new(node).unwrap();
        fb.set_encoder_counts(1000 * node as u32)
            .unwrap()
            .set_motor_current_a(-1.5)
            .unwrap()
            .set_status_enabled(true);
        let f = fb.seal(node);
        assert_eq!(f.id(), id as u32);
        let Message::DriveFeedback(back) = decode(id, f.data()).unwrap() else {
            panic!()
        };
        assert_eq!(back.node(), node);
        assert_eq!(back.def().name, format!("DriveFeedback{node}"));
        assert_eq!(back.encoder_counts(), 1000 * node as u32);
        assert_eq!(back.motor_current_a(), -1.5);
        assert!(back.status_enabled() && !back.status_fault() && !back.status_watchdog());
        // The CRC covers the identifier: the same payload under another drive's ID fails.
        let other = DriveFeedback::IDS[(node as usize) % 4];
        assert!(matches!(
            decode(other, f.data()),
            Err(DecodeError::BadCrc { .. })
        ));
    }
    let mut hb = DriveHeartbeat::new(3).unwrap();
    hb.set_drive_state(DriveState::Fault)
        .set_fault_code(FaultCode::I2tOvertemperature)
        .set_i2t_load_pct(100.5)
        .unwrap()
        .set_supply_voltage_v(24.0)
        .unwrap();
    let f = hb.seal(0);
    let Message::DriveHeartbeat(b) = decode(0x703, f.data()).unwrap() else {
        panic!()
    };
    assert_eq!(
        (b.drive_state(), b.fault_code()),
        (DriveState::Fault, FaultCode::I2tOvertemperature)
    );
    assert_eq!(b.i2t_load_pct(), 100.5);
    assert!((b.supply_voltage_v() - 24.0).abs() < 1e-12);

    let mut em = DriveEmergency::new(1).unwrap();
    em.set_fault_code(FaultCode::Other(0x99))
        .set_fault_current_a(-12.345)
        .unwrap()
        .set_uptime_ms(123_456)
        .unwrap();
    let Message::DriveEmergency(e) = decode(0x081, em.seal(1).data()).unwrap() else {
        panic!()
    };
    assert_eq!(e.fault_code(), FaultCode::Other(0x99));
    assert_eq!(e.fault_code().label(), "Other");
    assert_eq!(e.fault_current_a(), -12.345);
    assert_eq!(e.uptime_ms(), 123_456);

    let mut ctl = DriveControl::new();
    ctl.set_target_node(0)
        .unwrap()
        .set_request(Request::ClearFault);
    let Message::DriveControl(c) = decode(0x010, ctl.seal(15).data()).unwrap() else {
        panic!()
    };
    assert_eq!(
        (c.target_node(), c.request(), c.alive_counter()),
        (0, Request::ClearFault, 15)
    );
    assert!(ctl.set_target_node(5).is_err());
}

#[test]
fn decode_errors_name_the_problem() {
    assert_eq!(
        decode(0x123, &[0; 8]),
        Err(DecodeError::UnknownId { id: 0x123 })
    );
    assert_eq!(
        decode(0x181, &[0; 5]),
        Err(DecodeError::WrongLength {
            message: "DriveFeedback1",
            id: 0x181,
            expected: 6,
            actual: 5
        })
    );
    assert_eq!(
        decode(0x100, &[0; 8]).unwrap_err().to_string(),
        format!(
            "bad CRC in CurrentCommand (0x100): computed {:#04x}, frame carries 0x00",
            frame_crc(0x100, &[0; 8], 7)
        )
    );
    // DriveState raw 7 is outside [0, 3]; with a valid CRC the range check catches it.
    let mut d = [0u8; 8];
    d[0] = 7;
    d[7] = frame_crc(0x701, &d, 7);
    assert_eq!(
        decode(0x701, &d),
        Err(DecodeError::OutOfRange {
            message: "DriveHeartbeat1",
            signal: "DriveState",
            raw: 7
        })
    );
    // A current setpoint of raw 2047 (10.235 A) exceeds the command's 10 A.
    let mut d = [0u8; 8];
    d[0] = 0xFF;
    d[1] = 0x07;
    d[7] = frame_crc(0x100, &d, 7);
    assert!(matches!(
        decode(0x100, &d),
        Err(DecodeError::OutOfRange {
            signal: "CurrentSetpoint1",
            raw: 2047,
            ..
        })
    ));
}

#[test]
fn metadata_follows_the_dbc() {
    let cmd = quartet_dbc::message_by_name("CurrentCommand").unwrap();
    assert_eq!(
        (cmd.id, cmd.dlc, cmd.cycle_time_ms, cmd.crc_byte),
        (0x100, 8, Some(1), Some(7))
    );
    let fb = quartet_dbc::message_by_id(0x184).unwrap();
    assert_eq!(
        (fb.name, fb.dlc, fb.cycle_time_ms, fb.crc_byte),
        ("DriveFeedback4", 6, Some(1), Some(5))
    );
    let enc = fb.signal("EncoderCounts").unwrap();
    assert_eq!(
        (enc.start_bit, enc.size, enc.signed, enc.unit),
        (0, 20, false, "counts")
    );
    assert_eq!(
        quartet_dbc::message_by_id(0x701).unwrap().cycle_time_ms,
        Some(100)
    );
    assert_eq!(
        quartet_dbc::message_by_id(0x010).unwrap().cycle_time_ms,
        None
    );
    assert_eq!(quartet_dbc::BITRATE, 1_000_000);
    assert!(MESSAGES.windows(2).all(|w| w[0].id < w[1].id));
    assert!(
        MESSAGES.iter().all(|m| !m.comment.is_empty()),
        "every message has a CM_ comment"
    );
}

#[test]
fn the_cia402_profile_fits_66_percent_and_decodes_its_frames() {
    use quartet_dbc::cia402::{self, DriveTpdo, Message as M, TargetTorques};
    let (_, worst, _) = quartet_dbc::busload::bus_load(&cia402::MESSAGES, cia402::BITRATE);
    assert!((worst - 65.26).abs() < 0.005, "worst case {worst:.2} %");
    // The shared RPDO: drive n's int16 slot at bytes 2(n-1).
    let mut t = TargetTorques::new();
    for (n, v) in [(1, -1000i16), (2, 5), (3, 0), (4, 250)] {
        t.set_target_torque(n, v).unwrap();
    }
    let f = t.to_frame();
    assert_eq!(
        (f.id(), f.data()),
        (0x200, &[0x18, 0xFC, 5, 0, 0, 0, 0xFA, 0][..])
    );
    assert!(
        t.set_target_torque(1, 5001).is_err(),
        "beyond the DBC's range"
    );
    // A TPDO of drive 3: statusword 0x0637 (operation enabled), position -5 increments.
    match cia402::decode(0x183, &[0x37, 0x06, 0xFB, 0xFF, 0xFF, 0xFF]).unwrap() {
        M::DriveTpdo(p) => {
            assert_eq!(
                (p.node(), p.statusword(), p.position_actual()),
                (3, 0x0637, -5)
            );
            assert_eq!(DriveTpdo::node_of(0x184), Some(4));
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(cia402::decode(0x080, &[]), Ok(M::Sync(_))));
    assert!(
        cia402::decode(0x183, &[0; 8]).is_err(),
        "a TPDO has 6 bytes"
    );
}
