//! One drive as a node on the bus: its state machine (Disabled → Enabled on request, Fault on
//! a watchdog, overcurrent, I²t or injected fault, ClearFault back to Disabled), its status
//! bits, the setpoint it applies, its E2E receive checkers and alive counters, and the
//! frames it builds (feedback, heartbeat, emergency). The physics it drives (current loop,
//! sensor, thermal model) are [`crate::drive`]'s; when frames go out is [`crate::core`]'s.

use quartet_dbc::e2e::{AliveCounter, CounterChecker};
use quartet_dbc::unwrap::wrap;
use quartet_dbc::{
    CanFrame, DriveEmergency, DriveFeedback, DriveHeartbeat, DriveState, FaultCode, Request,
};

use crate::drive::{CurrentLoop, CurrentSensor, MotorParams, Thermal};

/// Width of the encoder signal in the feedback frame (bits).
pub const ENCODER_BITS: u32 = 20;

/// A drive node.
pub(crate) struct Node {
    /// Node id 1..4.
    pub node: u8,
    pub state: DriveState,
    pub fault: FaultCode,
    pub watchdog_bit: bool,
    pub overcurrent_bit: bool,
    /// The current setpoint (A) and whether the command said to apply it.
    pub setpoint: f64,
    pub apply: bool,
    /// Time of the last valid command (s): what the watchdog measures from.
    pub last_valid_cmd: f64,
    pub cmd_checker: CounterChecker,
    pub ctl_checker: CounterChecker,
    pub rx_crc_errors: u64,
    pub rx_counter_errors: u64,
    fb_counter: AliveCounter,
    hb_counter: AliveCounter,
    em_counter: AliveCounter,
    pub current_loop: CurrentLoop,
    pub sensor: CurrentSensor,
    pub thermal: Thermal,
    /// The encoder counts last sent (a stuck encoder repeats them).
    pub last_counts: i64,
}

impl Node {
    /// Node `node`, Disabled, no fault.
    pub fn new(node: u8, motor: MotorParams, sensor: CurrentSensor) -> Self {
        Node {
            node,
            state: DriveState::Disabled,
            fault: FaultCode::NoFault,
            watchdog_bit: false,
            overcurrent_bit: false,
            setpoint: 0.0,
            apply: false,
            last_valid_cmd: 0.0,
            cmd_checker: CounterChecker::new(4),
            ctl_checker: CounterChecker::new(4),
            rx_crc_errors: 0,
            rx_counter_errors: 0,
            fb_counter: AliveCounter::default(),
            hb_counter: AliveCounter::default(),
            em_counter: AliveCounter::default(),
            current_loop: CurrentLoop::new(motor),
            sensor,
            thermal: Thermal::default(),
            last_counts: 0,
        }
    }

    /// The setpoint the current loop follows (A): the commanded one when enabled and told
    /// to apply it, else none.
    pub fn setpoint_in_force(&self) -> f64 {
        if self.state == DriveState::Enabled && self.apply {
            self.setpoint
        } else {
            0.0
        }
    }

    /// A DriveControl request at time `t`; true when the state changed (a heartbeat is due).
    pub fn request(&mut self, r: Request, t: f64) -> bool {
        let before = self.state;
        match (r, self.state) {
            (Request::Enable, DriveState::Disabled) => {
                self.state = DriveState::Enabled;
                self.last_valid_cmd = t;
                self.setpoint = 0.0;
                self.apply = false;
            }
            (Request::Disable, DriveState::Enabled) => {
                self.state = DriveState::Disabled;
                self.setpoint = 0.0;
            }
            (Request::ClearFault, DriveState::Fault) => {
                self.state = DriveState::Disabled;
                self.fault = FaultCode::NoFault;
                self.watchdog_bit = false;
                self.overcurrent_bit = false;
                self.thermal.load = self.thermal.load.min(0.9);
            }
            _ => {}
        }
        self.state != before
    }

    /// Enters Fault with `code` (the setpoint dropped, the status bit set); false when it
    /// is in Fault already (the first fault stands).
    pub fn fault(&mut self, code: FaultCode) -> bool {
        if self.state == DriveState::Fault {
            return false;
        }
        self.state = DriveState::Fault;
        self.fault = code;
        self.setpoint = 0.0;
        match code {
            FaultCode::CommandWatchdog => self.watchdog_bit = true,
            FaultCode::Overcurrent | FaultCode::I2tOvertemperature => self.overcurrent_bit = true,
            _ => {}
        }
        true
    }

    /// The emergency frame of the fault it is in: `current_code` the sensor's reading, `t`
    /// its uptime (s).
    pub fn emergency(&mut self, current_code: i64, t: f64) -> CanFrame {
        let mut em = DriveEmergency::new(self.node).expect("nodes 1..4");
        em.set_fault_code(self.fault)
            .set_drive_state(DriveState::Fault);
        let _ =
            em.set_fault_current_a((current_code as f64 * self.sensor.lsb).clamp(-32.768, 32.767));
        let _ = em.set_uptime_ms(((t * 1000.0) as u64 % (1 << 24)) as u32);
        em.seal(self.em_counter.next_value())
    }

    /// Its heartbeat: state, fault, I²t load, the supply `supply_v` (V), receive errors.
    pub fn heartbeat(&mut self, supply_v: f64) -> CanFrame {
        let mut hb = DriveHeartbeat::new(self.node).expect("nodes 1..4");
        hb.set_drive_state(self.state).set_fault_code(self.fault);
        let _ = hb.set_i2t_load_pct((self.thermal.load * 100.0).clamp(0.0, 127.5));
        let _ = hb.set_supply_voltage_v(supply_v.clamp(0.0, 51.0));
        let _ = hb.set_rx_crc_errors((self.rx_crc_errors % 256) as u8);
        let _ = hb.set_rx_counter_errors((self.rx_counter_errors % 256) as u8);
        hb.seal(self.hb_counter.next_value())
    }

    /// Its feedback frame: the encoder `counts` and the sensor's `current_code`, the status.
    pub fn feedback(&mut self, counts: i64, current_code: i64) -> CanFrame {
        let mut fb = DriveFeedback::new(self.node).expect("nodes 1..4");
        fb.set_encoder_counts(wrap(counts, ENCODER_BITS) as u32)
            .expect("20-bit value");
        fb.set_motor_current_a(current_code as f64 * self.sensor.lsb)
            .expect("12-bit code");
        fb.set_status_enabled(self.state == DriveState::Enabled)
            .set_status_watchdog(self.watchdog_bit)
            .set_status_overcurrent(self.overcurrent_bit)
            .set_status_fault(self.state == DriveState::Fault);
        fb.seal(self.fb_counter.next_value())
    }
}
