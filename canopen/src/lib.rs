//! CANopen as quartet's CiA 402 drives and their master speak it: the expedited SDO
//! protocol with its abort codes (CiA 301, [`sdo`]), the drive state machine with its
//! controlword and statusword (CiA 402, [`ds402`]), and the master's start-up of four drives
//! in cyclic synchronous torque ([`master`]). The daemon's CiA 402 profile (quartet-runtime)
//! and the emulated CiA 402 nodes (quartet-plantsim) are built on it; the frames travel on
//! quartet-can's transports.
//!
//! ```
//! use quartet_canopen::ds402::{State, Command};
//! use quartet_canopen::sdo::{Address, Request, Response, Value};
//!
//! // A master's SDO read of the device type, and a drive's answer to it.
//! let at = Address { index: 0x1000, sub: 0 };
//! let req = Request::Upload { at };
//! let answer = Response::Uploaded { at, value: Value::u32(0x0002_0192) };
//! let frame = answer.encode();
//! let got = Response::decode(&frame)?;
//! assert!(got.answers(&req));
//! assert_eq!(got, answer);
//! // A statusword of Switch on disabled, and the command that leads on towards Operation enabled.
//! assert_eq!(State::from_statusword(0x0240), Some(State::SwitchOnDisabled));
//! assert!(matches!(quartet_canopen::ds402::towards_enabled(State::SwitchOnDisabled), Some(Command::Shutdown)));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod ds402;
pub mod master;
pub mod sdo;
