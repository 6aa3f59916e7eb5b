//! The process's resident memory, for the performance report: its peak so far
//! (`VmHWM`) and a reset of that peak, so that one configuration's peak can be read
//! after another's. Linux only (`/proc/self`); elsewhere every reading is `None`.

use std::fs;

/// Resident set size now, bytes (`VmRSS`).
pub fn rss_bytes() -> Option<u64> {
    status_kib("VmRSS:").map(|k| k * 1024)
}

/// The peak resident set size since the process started or since the last successful
/// [`reset_peak`], bytes (`VmHWM`).
pub fn peak_rss_bytes() -> Option<u64> {
    status_kib("VmHWM:").map(|k| k * 1024)
}

/// Resets the peak to the current resident size (writes `5` to `/proc/self/clear_refs`,
/// Linux ≥ 4.0). `false` where the kernel or the sandbox does not allow it: the next
/// [`peak_rss_bytes`] is then the process's whole-life peak.
pub fn reset_peak() -> bool {
    fs::write("/proc/self/clear_refs", "5").is_ok()
}

fn status_kib(key: &str) -> Option<u64> {
    let s = fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(key))?;
    // "VmHWM:	  123456 kB"
    line[key.len()..]
        .trim()
        .strip_suffix("kB")?
        .trim()
        .parse()
        .ok()
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    #[test]
    fn the_peak_sees_a_touched_allocation_and_a_reset_forgets_it() {
        const MB: u64 = 1 << 20;
        let before = rss_bytes().expect("VmRSS on Linux");
        assert!(before > MB, "{before}");
        let reset = reset_peak();
        {
            // 256 MB written page by page: resident, not merely reserved.
            let mut v = vec![0u8; (256 * MB) as usize];
            for i in (0..v.len()).step_by(4096) {
                v[i] = 1;
            }
            std::hint::black_box(&v);
            let peak = peak_rss_bytes().unwrap();
            assert!(peak >= before + 250 * MB, "peak {peak}, before {before}");
        }
        // The large block went back to the kernel (glibc unmaps allocations this big).
        let after = rss_bytes().unwrap();
        assert!(after < before + 64 * MB, "after {after}, before {before}");
        if reset && reset_peak() {
            let peak = peak_rss_bytes().unwrap();
            assert!(peak < before + 64 * MB, "peak after reset {peak}");
        }
    }
}
