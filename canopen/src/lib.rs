//! CANopen as quartet's CiA 402 drives and their master speak it, usable on its own:
//!
//! - CiA 301: the object dictionary ([`od`]) and its EDS, written and read ([`eds`]); the
//!   expedited SDO protocol with its abort codes, client and server ([`sdo`],
//!   [`master::SdoClient`]); NMT with boot-up and heartbeat ([`nmt`]); PDO parameters and
//!   mapping ([`pdo`]); emergency messages ([`emcy`]).
//! - CiA 402: the drive state machine with its controlword and statusword ([`ds402`]), and
//!   the master's start-up of four drives in cyclic synchronous torque ([`master`]), with
//!   what it needs of a drive checked against the drive's EDS ([`master::eds_shortfalls`]).
//!
//! The daemon's CiA 402 profile (quartet-runtime) is the master built on it, the emulated
//! CiA 402 nodes (quartet-plantsim) the slaves; the frames travel on quartet-can's
//! transports (SocketCAN, or the embedded bus of the examples below).
//!
//! A slave: a device with a two-object dictionary that answers SDO requests on the embedded
//! bus with [`sdo::serve`], after its boot-up message.
//!
//! ```
//! use std::time::Duration;
//! use quartet_can::transport::{embedded::EmbeddedBus, Bus, Received};
//! use quartet_can::CanFrame;
//! use quartet_canopen::od::{self, Access, DataType, Entry, PdoMapping};
//! use quartet_canopen::sdo::{self, AbortCode, Address, ObjectServer, Request, Response, Value};
//! use quartet_canopen::nmt;
//!
//! const TABLE: &[Entry] = &[
//!     Entry::new(0x1000, 0, "Device type", DataType::U32, Access::Const, PdoMapping::No, "0x00020192"),
//!     Entry::new(0x1017, 0, "Producer heartbeat time", DataType::U16, Access::Rw, PdoMapping::No, "0"),
//! ];
//! struct Device { heartbeat_ms: u16 }
//! impl ObjectServer for Device {
//!     fn upload(&mut self, at: Address) -> Result<Value, AbortCode> {
//!         let e = od::entry(TABLE, at)?;
//!         Ok(match at.index {
//!             0x1017 => Value::u16(self.heartbeat_ms),
//!             _ => Value::new(od::parse_default(e.default, 5).unwrap() as u32, e.ty.size()),
//!         })
//!     }
//!     fn download(&mut self, at: Address, v: Value) -> Result<(), AbortCode> {
//!         od::check_download(od::entry(TABLE, at)?, v)?;
//!         self.heartbeat_ms = v.as_u32() as u16;
//!         Ok(())
//!     }
//! }
//!
//! let bus = EmbeddedBus::new(1 << 6);
//! let (mut master, mut slave) = (bus.node("master"), bus.node("node 5"));
//! slave.send(&nmt::heartbeat(5, nmt::State::BootUp))?;
//! let mut device = Device { heartbeat_ms: 0 };
//! let write = Request::Download { at: Address { index: 0x1017, sub: 0 }, value: Value::u16(100) };
//! master.send(&CanFrame::new(0x605, &write.encode())?)?;
//! // The device's loop: one request in, its response out on 0x580 + node.
//! while let Some(Received::Frame(rx)) = slave.recv(Duration::from_millis(100))? {
//!     if rx.frame.id() == 0x605 {
//!         let answer = sdo::serve(&mut device, rx.frame.data()).expect("not an abort");
//!         slave.send(&CanFrame::new(0x585, &answer.encode())?)?;
//!         break;
//!     }
//! }
//! assert_eq!(device.heartbeat_ms, 100);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! A master: an SDO client reading a drive's device type, and refusing a write the drive
//! aborts, with drive, node, object and abort code in the message (the drive here is a
//! thread serving its dictionary as above).
//!
//! ```
//! use std::time::Duration;
//! use quartet_can::transport::{embedded::EmbeddedBus, Bus, Received};
//! use quartet_can::CanFrame;
//! use quartet_canopen::master::SdoClient;
//! use quartet_canopen::od::{self, Access, DataType, Entry, PdoMapping};
//! use quartet_canopen::sdo::{self, AbortCode, Address, ObjectServer, Value};
//!
//! const TABLE: &[Entry] = &[
//!     Entry::new(0x1000, 0, "Device type", DataType::U32, Access::Const, PdoMapping::No, "0x00020192"),
//! ];
//! struct Device;
//! impl ObjectServer for Device {
//!     fn upload(&mut self, at: Address) -> Result<Value, AbortCode> {
//!         let e = od::entry(TABLE, at)?;
//!         Ok(Value::new(od::parse_default(e.default, 7).unwrap() as u32, e.ty.size()))
//!     }
//!     fn download(&mut self, at: Address, v: Value) -> Result<(), AbortCode> {
//!         od::check_download(od::entry(TABLE, at)?, v)
//!     }
//! }
//!
//! let bus = EmbeddedBus::new(1 << 6);
//! let (mut master, mut drive) = (bus.node("master"), bus.node("drive"));
//! let server = std::thread::spawn(move || {
//!     for _ in 0..2 {
//!         while let Ok(Some(Received::Frame(rx))) = drive.recv(Duration::from_secs(5)) {
//!             if rx.frame.id() == 0x607 {
//!                 let answer = sdo::serve(&mut Device, rx.frame.data()).unwrap();
//!                 drive.send(&CanFrame::new(0x587, &answer.encode()).unwrap()).unwrap();
//!                 break;
//!             }
//!         }
//!     }
//! });
//! let mut client = SdoClient::new(&mut master, 1, 7, Duration::from_secs(1));
//! assert_eq!(client.read(0x1000, 0)?.as_u32(), 0x0002_0192);
//! let refused = client.write(0x1000, 0, Value::u32(0)).unwrap_err();
//! assert_eq!(
//!     refused.to_string(),
//!     "drive u1 (node 7) aborted the SDO write of 0x1000:00: 0x06010002 (attempt to write a read only object)"
//! );
//! server.join().unwrap();
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod ds402;
pub mod eds;
pub mod emcy;
pub mod master;
pub mod nmt;
pub mod od;
pub mod pdo;
pub mod sdo;
