//! The clocks: CLOCK_MONOTONIC, which every time in quartet is taken on (the loop's wake-ups,
//! the receive stamps of the transports, the recorded cycle and frame times), and a reading
//! of any other POSIX clock for the transports' kernel stamps.

/// CLOCK_MONOTONIC in nanoseconds. Real-time safe (vDSO, no syscall on Linux x86-64).
pub fn monotonic_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// `clock` (a POSIX clock id) in nanoseconds. Real-time safe for the vDSO clocks
/// (CLOCK_MONOTONIC, CLOCK_REALTIME).
pub fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; clock_gettime only writes to it.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_monotonic_clock_never_goes_back_and_matches_std_instant_s_pace() {
        let (t0, i0) = (monotonic_ns(), std::time::Instant::now());
        std::thread::sleep(std::time::Duration::from_millis(20));
        let (t1, d) = (monotonic_ns(), i0.elapsed());
        assert!(t1 > t0);
        // Instant is CLOCK_MONOTONIC on Linux: the same interval to within the two reads.
        let diff = (t1 - t0) as i128 - d.as_nanos() as i128;
        assert!(diff.abs() < 5_000_000, "{diff} ns apart");
    }
}
