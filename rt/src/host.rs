//! What machine this is: its host name and kernel release (`uname(2)`), for a recording's
//! identity and `quartet doctor`.

/// The host name (`uname -n`); "unknown" where the kernel gives none.
pub fn host_name() -> String {
    uname().map_or_else(|| "unknown".into(), |u| field(&u.nodename))
}

/// The kernel release (`uname -r`); "unknown" where the kernel gives none.
pub fn kernel_release() -> String {
    uname().map_or_else(|| "unknown".into(), |u| field(&u.release))
}

fn uname() -> Option<libc::utsname> {
    // SAFETY: utsname is plain old data (arrays of c_char); zeroed is a valid value.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, writable utsname for the call's duration.
    (unsafe { libc::uname(&mut u) } == 0).then_some(u)
}

fn field(f: &[libc::c_char]) -> String {
    let bytes: Vec<u8> = f
        .iter()
        .take_while(|c| **c != 0)
        .map(|c| *c as u8)
        .collect();
    match String::from_utf8_lossy(&bytes).trim() {
        "" => "unknown".into(),
        s => s.to_string(),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn host_and_kernel_are_the_ones_proc_reports() {
        let proc = |f: &str| std::fs::read_to_string(f).unwrap().trim().to_string();
        assert_eq!(super::host_name(), proc("/proc/sys/kernel/hostname"));
        assert_eq!(super::kernel_release(), proc("/proc/sys/kernel/osrelease"));
    }
}
