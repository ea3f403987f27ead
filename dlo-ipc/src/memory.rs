//! The allocator kept from giving memory back: a process that works on camera images allocates
//! and frees image-sized buffers (a 640 × 480 distance map is 1.2 MB) for every frame. glibc
//! serves such a buffer with `mmap` and unmaps it when it is freed (or trims the top of its heap
//! past 128 KiB), so the next one faults every page in again from the kernel, zeroed: a tenth
//! of `dlograsp reconstruct`'s time, and page faults in every cycle of the graph's processes
//! (issue 14). [`keep_freed_memory`] has the heap serve buffers up to
//! [`MMAP_THRESHOLD_BYTES`] and never trim, so a freed buffer is reused as it is. The resident
//! memory then stays at the process' peak, which a process with a fixed working set reaches
//! within its first frames.

/// Allocations up to this size come from the heap, not from their own `mmap`: glibc's largest
/// allowed threshold on 64-bit targets (`DEFAULT_MMAP_THRESHOLD_MAX`, 32 MiB).
pub const MMAP_THRESHOLD_BYTES: i32 = 32 << 20;

/// Tunes the C allocator (glibc's `mallopt`) to keep freed memory for reuse: call it first in
/// `main`, before the process allocates its working set. Returns whether both settings took;
/// elsewhere than glibc it changes nothing and returns `false`.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: mallopt only sets the allocator's parameters; glibc serialises it with the
        // arena lock, and both values are within its documented ranges.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}
