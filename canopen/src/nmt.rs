//! Network management (CiA 301 §7.2.8): the master's commands on COB-ID 0x000, the states a
//! node reports, and its boot-up and heartbeat messages on 0x700 + node.
//!
//! ```
//! use quartet_canopen::nmt::{self, Command, State};
//!
//! // "Reset communication" to every node, as a master sends it before the start-up.
//! let f = nmt::command_frame(Command::ResetCommunication, 0);
//! assert_eq!((f.id(), f.data()), (0x000, &[130u8, 0][..]));
//! // Node 20 hears it (node 0 addresses everyone); node 20's boot-up follows.
//! assert_eq!(nmt::command_for(f.data(), 20), Some(Command::ResetCommunication));
//! let boot = nmt::heartbeat(20, State::BootUp);
//! assert_eq!(nmt::heartbeat_of(boot.id() as u16, boot.data()), Some((20, State::BootUp)));
//! ```

use quartet_can::CanFrame;

/// COB-ID of NMT commands.
pub const COMMAND_ID: u16 = 0x000;
/// COB-ID base of boot-up and heartbeat messages (plus the node id).
pub const HEARTBEAT_BASE: u16 = 0x700;

/// NMT states as a heartbeat reports them (CiA 301 table 41).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Boot-up (only in the boot-up message).
    BootUp = 0,
    /// Stopped: only NMT and heartbeat.
    Stopped = 4,
    /// Operational: PDOs run.
    Operational = 5,
    /// Pre-operational: SDO, no PDOs.
    PreOperational = 127,
}

impl State {
    /// The state of a heartbeat's byte (bit 7, the toggle of node guarding, ignored).
    pub fn of_byte(b: u8) -> Option<State> {
        Some(match b & 0x7F {
            0 => State::BootUp,
            4 => State::Stopped,
            5 => State::Operational,
            127 => State::PreOperational,
            _ => return None,
        })
    }
}

/// An NMT command (CiA 301 table 40, the command specifier).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// Start remote node: to Operational.
    Start = 1,
    /// Stop remote node: to Stopped.
    Stop = 2,
    /// Enter pre-operational.
    EnterPreOperational = 128,
    /// Reset node: the whole dictionary to its defaults, then boot-up.
    ResetNode = 129,
    /// Reset communication: the communication objects to their defaults, then boot-up.
    ResetCommunication = 130,
}

impl Command {
    /// The command of a specifier.
    pub fn of_specifier(cs: u8) -> Option<Command> {
        Some(match cs {
            1 => Command::Start,
            2 => Command::Stop,
            128 => Command::EnterPreOperational,
            129 => Command::ResetNode,
            130 => Command::ResetCommunication,
            _ => return None,
        })
    }
}

/// The command frame for `node` (0: every node).
pub fn command_frame(cmd: Command, node: u8) -> CanFrame {
    CanFrame::from_std(COMMAND_ID, &[cmd as u8, node])
}

/// The command an NMT frame's data gives node `me`, if it is addressed to it (its id or 0)
/// and well formed (2 bytes, a known specifier).
pub fn command_for(data: &[u8], me: u8) -> Option<Command> {
    match data {
        [cs, node] if *node == 0 || *node == me => Command::of_specifier(*cs),
        _ => None,
    }
}

/// Node `node`'s heartbeat in `state` (its boot-up with [`State::BootUp`]).
pub fn heartbeat(node: u8, state: State) -> CanFrame {
    CanFrame::from_std(HEARTBEAT_BASE + node as u16, &[state as u8])
}

/// The node and state of a heartbeat (or boot-up) frame: identifier 0x701..=0x77F, 1 byte.
pub fn heartbeat_of(id: u16, data: &[u8]) -> Option<(u8, State)> {
    let node = id
        .checked_sub(HEARTBEAT_BASE)
        .filter(|n| (1..=127).contains(n))?;
    match data {
        [b] => Some((node as u8, State::of_byte(*b)?)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_reach_their_node_or_everyone() {
        assert_eq!(command_for(&[1, 0], 7), Some(Command::Start));
        assert_eq!(command_for(&[2, 7], 7), Some(Command::Stop));
        assert_eq!(command_for(&[2, 8], 7), None);
        assert_eq!(command_for(&[3, 0], 7), None, "no such specifier");
        assert_eq!(command_for(&[1], 7), None);
        assert_eq!(command_for(&[1, 0, 0], 7), None);
        for cs in [1, 2, 128, 129, 130] {
            let c = Command::of_specifier(cs).unwrap();
            assert_eq!(command_frame(c, 9).data(), [cs, 9]);
        }
    }

    #[test]
    fn heartbeats_name_node_and_state() {
        let f = heartbeat(127, State::PreOperational);
        assert_eq!((f.id(), f.data()), (0x77F, &[127u8][..]));
        assert_eq!(
            heartbeat_of(0x77F, &[0x85]),
            Some((127, State::Operational)),
            "toggle bit"
        );
        assert_eq!(heartbeat_of(0x700, &[0]), None, "node 0 does not exist");
        assert_eq!(heartbeat_of(0x780, &[0]), None);
        assert_eq!(heartbeat_of(0x705, &[0, 0]), None);
        assert_eq!(heartbeat_of(0x705, &[3]), None);
    }
}
