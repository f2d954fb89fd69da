//! Real-time scheduling of the calling thread, when the process is permitted it, and
//! absolute-time sleeps.

/// What a real-time thread asks of the kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority (1..=99).
    pub priority: i32,
    /// Pin the thread to this CPU.
    pub cpu: Option<usize>,
    /// Lock the process's memory (`mlockall`), so that no page fault stalls the thread.
    pub lock_memory: bool,
}

/// Asks for real-time scheduling of the calling thread; returns one warning per thing not
/// permitted (the thread then runs as it was, e.g. with normal scheduling).
pub fn make_realtime(req: &RtRequest) -> Vec<String> {
    let mut warn = vec![];
    if req.lock_memory {
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            warn.push(format!(
                "mlockall not permitted ({}): memory may page; grant CAP_IPC_LOCK / LimitMEMLOCK",
                std::io::Error::last_os_error()
            ));
        }
    }
    let param = libc::sched_param {
        sched_priority: req.priority,
    };
    // SAFETY: valid sched_param for the calling thread (pid 0).
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        warn.push(format!(
            "SCHED_FIFO priority {} not permitted ({}): running with normal scheduling; grant CAP_SYS_NICE / LimitRTPRIO",
            req.priority,
            std::io::Error::last_os_error()
        ));
    }
    if let Some(cpu) = req.cpu {
        if let Err(e) = pin_to(cpu) {
            warn.push(format!("cannot pin to CPU {cpu}: {e}"));
        }
    }
    warn
}

fn pin_to(cpu: usize) -> std::io::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(std::io::Error::from_raw_os_error(libc::EINVAL));
    }
    // SAFETY: a zeroed cpu_set_t is empty; CPU_SET writes within it (cpu < CPU_SETSIZE);
    // the call only reads it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Keeps the calling thread (and the threads it spawns after this) off `cpu`, the real-time
/// loop's: housekeeping threads in a system call are not preempted at once by a kernel
/// without PREEMPT_RT, and their writes then delay the loop's wake-up. Does nothing when
/// `cpu` is the only CPU the thread may use.
pub fn keep_off(cpu: usize) -> std::io::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(std::io::Error::from_raw_os_error(libc::EINVAL));
    }
    // SAFETY: a zeroed cpu_set_t is a valid (empty) set; sched_getaffinity writes at most
    // its size; CPU_CLR/CPU_COUNT stay within it (cpu < CPU_SETSIZE).
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let size = std::mem::size_of::<libc::cpu_set_t>();
        if libc::sched_getaffinity(0, size, &mut set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        libc::CPU_CLR(cpu, &mut set);
        if libc::CPU_COUNT(&set) == 0 {
            return Ok(());
        }
        if libc::sched_setaffinity(0, size, &set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// The CPUs the calling thread may run on.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: as in keep_off; CPU_ISSET reads within the set.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return vec![];
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|c| libc::CPU_ISSET(*c, &set))
            .collect()
    }
}

/// The calling thread's scheduling policy and priority, e.g. `(libc::SCHED_FIFO, 80)`.
pub fn current_policy() -> (i32, i32) {
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pid 0 is the calling thread; `param` is a valid, writable sched_param.
    let policy = unsafe { libc::sched_getscheduler(0) };
    // SAFETY: as above.
    unsafe { libc::sched_getparam(0, &mut param) };
    (policy, param.sched_priority)
}

/// Sleeps until `t_ns` on CLOCK_MONOTONIC (absolute, so that lateness never accumulates).
/// Real-time safe.
pub fn sleep_until(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; absolute sleep on CLOCK_MONOTONIC; no remainder needed.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            break;
        }
    }
}

/// Waits for `t_ns` (CLOCK_MONOTONIC): sleeps to `spin_ns` before it, then busy-waits, so
/// that the CPU does not halt into the deadline (a halted virtual CPU wakes late and cold);
/// returns when it woke (≥ `t_ns`). With `spin_ns` = 0 it is [`sleep_until`].
pub fn wait_until(t_ns: u64, spin_ns: u64) -> u64 {
    sleep_until(t_ns.saturating_sub(spin_ns));
    let mut now = crate::clock::monotonic_ns();
    while now < t_ns {
        std::hint::spin_loop();
        now = crate::clock::monotonic_ns();
    }
    now
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::monotonic_ns;

    #[test]
    fn sleep_until_never_wakes_early() {
        for d in [0u64, 200_000, 1_000_000] {
            let target = monotonic_ns() + d;
            sleep_until(target);
            assert!(monotonic_ns() >= target, "woke before the target ({d} ns)");
        }
        sleep_until(0); // the past: returns at once
    }

    #[test]
    fn wait_until_never_wakes_early_and_spins_only_the_last_stretch() {
        for (d, spin) in [
            (0u64, 0u64),
            (300_000, 0),
            (300_000, 200_000),
            (1_000_000, 2_000_000),
        ] {
            let target = monotonic_ns() + d;
            let woke = wait_until(target, spin);
            assert!(
                woke >= target && monotonic_ns() >= woke,
                "{d} ns, spin {spin} ns"
            );
        }
    }

    #[test]
    fn keep_off_leaves_the_loops_cpu_to_the_loop() {
        std::thread::spawn(|| {
            let all = allowed_cpus();
            assert!(!all.is_empty());
            keep_off(all[0]).unwrap();
            let now = allowed_cpus();
            if all.len() == 1 {
                assert_eq!(now, all, "the only CPU is kept");
            } else {
                assert_eq!(now, all[1..], "all but the loop's");
                // A thread spawned now inherits it.
                let child = std::thread::spawn(allowed_cpus).join().unwrap();
                assert_eq!(child, all[1..]);
            }
        })
        .join()
        .unwrap();
    }

    #[test]
    fn an_impossible_request_is_named_not_fatal() {
        // On a thread of its own, so that the test harness keeps its scheduling.
        let warn = std::thread::spawn(|| {
            make_realtime(&RtRequest {
                priority: 1000, // beyond 99: EINVAL even for root
                cpu: Some(100_000),
                lock_memory: false,
            })
        })
        .join()
        .unwrap();
        assert_eq!(warn.len(), 2, "{warn:?}");
        assert!(
            warn[0].starts_with("SCHED_FIFO priority 1000 not permitted"),
            "{}",
            warn[0]
        );
        assert!(
            warn[1].starts_with("cannot pin to CPU 100000"),
            "{}",
            warn[1]
        );
        assert_eq!(
            current_policy().0,
            libc::SCHED_OTHER,
            "the test thread is unchanged"
        );
    }
}
