//! quartet's own fault codes (quartet.dbc's `FaultCode`) as CiA 402 emergency codes and
//! back: what a CiA 402 emulation of quartet's drives sends in its EMCY frames, and how the
//! daemon names the fault of an EMCY it receives.

/// The EMCY error code (CiA 301 table 21, CiA 402 device codes) that reports a quartet
/// fault code.
pub fn emcy_code(f: crate::FaultCode) -> u16 {
    use crate::FaultCode::*;
    match f {
        NoFault => 0x0000,
        CommandWatchdog => 0x8250,    // RPDO timeout
        Overcurrent => 0x2310,        // continuous overcurrent
        I2tOvertemperature => 0x4310, // drive temperature
        SupplyUndervoltage => 0x3220,
        SupplyOvervoltage => 0x3210,
        EncoderFault => 0x7305,       // incremental sensor 1
        CurrentSensorFault => 0x5210, // measurement circuit
        InternalFault => 0x6100,
        Other(_) => 0xFF00, // device specific
    }
}

/// The quartet fault code closest to an EMCY error code: the class (first digit) decides
/// where the code itself is not one [`emcy_code`] sends.
pub fn fault_of_emcy(code: u16) -> crate::FaultCode {
    use crate::FaultCode::*;
    match code {
        0x0000 => NoFault,
        0x8250..=0x8254 => CommandWatchdog,
        0x3220 => SupplyUndervoltage,
        0x3210 => SupplyOvervoltage,
        0x7305 => EncoderFault,
        0x5210 => CurrentSensorFault,
        _ => match code >> 12 {
            0x2 => Overcurrent,
            0x4 => I2tOvertemperature,
            0x3 => SupplyUndervoltage,
            0x7 => EncoderFault,
            _ => InternalFault,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn emcy_codes_map_back_to_the_fault() {
        use crate::FaultCode::*;
        for f in [
            NoFault,
            CommandWatchdog,
            Overcurrent,
            I2tOvertemperature,
            SupplyUndervoltage,
            SupplyOvervoltage,
            EncoderFault,
            CurrentSensorFault,
            InternalFault,
        ] {
            assert_eq!(fault_of_emcy(emcy_code(f)), f, "{f:?}");
        }
        // A drive's own codes: by class.
        assert_eq!(fault_of_emcy(0x2320), Overcurrent, "short circuit");
        assert_eq!(fault_of_emcy(0x8611), InternalFault, "following error");
    }
}
