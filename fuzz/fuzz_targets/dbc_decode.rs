//! The wire decoders on arbitrary frames: both generated codecs (quartet.dbc, cia402.dbc),
//! expedited SDO, the ds402 statusword, and candump's `ID#HEX` notation.
//! Invariants: nothing panics; a frame decodes only when its id is in the DBC and its length
//! is the message's DLC; candump notation that parses prints back to text that parses to
//! the same frame.
#![no_main]
use libfuzzer_sys::fuzz_target;
use quartet_canopen::{ds402, sdo};
use quartet_dbc::{cia402, CanFrame, QUARTET};

fuzz_target!(|input: &[u8]| {
    if input.len() >= 2 {
        let id = u16::from_le_bytes([input[0], input[1]]) & 0x7ff;
        let data = &input[2..input.len().min(10)];
        for p in [&QUARTET, &cia402::PROTOCOL] {
            let known = p.by_id(id).is_some_and(|m| m.dlc == data.len());
            let decoded = if std::ptr::eq(p, &QUARTET) {
                quartet_dbc::decode(id, data).is_ok()
            } else {
                cia402::decode(id, data).is_ok()
            };
            assert!(
                !decoded || known,
                "{} decoded {id:#x} with {} bytes",
                p.dbc,
                data.len()
            );
        }
        let _ = sdo::Request::decode(data);
        let _ = sdo::Response::decode(data);
        let _ = ds402::State::from_statusword(u16::from_le_bytes([input[0], input[1]]));
        let _ = ds402::emcy_meaning(u16::from_le_bytes([input[0], input[1]]));
    }
    if let Ok(text) = std::str::from_utf8(input) {
        if let Ok(f) = text.parse::<CanFrame>() {
            let again: CanFrame = f.to_string().parse().expect("printed frame parses");
            assert_eq!(again, f, "{text:?} -> {f}");
        }
    }
});
