//! The allocator kept from giving memory back: a process that works on camera images allocates
//! and frees image-sized buffers (a 640 × 480 distance map is 1.2 MB) for every frame. glibc
//! serves such a buffer with `mmap` and unmaps it when it is freed (or trims the top of its heap
//! past 128 KiB), so the next one faults every page in again from the kernel, zeroed: a tenth
//! of `dlograsp reconstruct`'s time, and page faults in every cycle of the graph's processes
//! (issue 14). [`keep_freed_memory`] has the heap serve buffers up to
//! [`MMAP_THRESHOLD_BYTES`] and never trim, so a freed buffer is reused as it is. The resident
//! memory then stays at the process' peak, which a process with a fixed working set reaches
//! within its first frames.
//!
//! The peak itself still has to be faulted in once: some 23 MB for `reconstruct`'s six views,
//! 5 900 faults of 4 KiB pages, which cost about a seventh of that command's time.
//! [`reserve_heap_on_huge_pages`] grows the heap by [`HUGE_PAGE_HEAP_BYTES`] at once and advises
//! the kernel to back that range with transparent huge pages (`madvise(MADV_HUGEPAGE)`), so a
//! working set of that size is faulted in 2 MiB at a time: a few dozen faults instead of
//! thousands. The kernel decides: where THP is off (`/sys/kernel/mm/transparent_hugepage/enabled`
//! is `never`) or no huge page is free, the range is faulted in with small pages as before. With
//! THP's `defrag` set to `madvise` (the usual default), a fault in the range may compact memory
//! to find a huge page; the graph's processes fault their working set in during their first
//! cycles and then reuse it, so that happens at start-up, not in a cycle.

/// Allocations up to this size come from the heap, not from their own `mmap`: glibc's largest
/// allowed threshold on 64-bit targets (`DEFAULT_MMAP_THRESHOLD_MAX`, 32 MiB).
pub const MMAP_THRESHOLD_BYTES: i32 = 32 << 20;

/// The heap range that [`reserve_heap_on_huge_pages`] advises for huge pages: twice
/// `reconstruct`'s peak working set, address space only until it is touched.
pub const HUGE_PAGE_HEAP_BYTES: usize = 64 << 20;

/// A transparent huge page on x86-64 and on aarch64 with 4 KiB base pages.
const HUGE_PAGE_BYTES: usize = 2 << 20;

/// glibc's default `M_TOP_PAD` (`DEFAULT_TOP_PAD`), restored once the heap has grown.
const DEFAULT_TOP_PAD_BYTES: i32 = 128 << 10;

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

/// Grows the heap by [`HUGE_PAGE_HEAP_BYTES`] now and advises that range for transparent huge
/// pages; returns the bytes advised (0 where nothing was: off glibc, off the main thread, or
/// where a step fails). Applies [`keep_freed_memory`]'s settings first, without which the grown
/// heap would be trimmed again at once. Call it first in `main`, on the main thread: only the
/// main arena grows by `brk`.
///
/// How: with `M_TOP_PAD` raised, an allocation just larger than the heap's free top makes glibc
/// extend the heap by the pad; freed at once, it leaves the extension as the heap's free top,
/// from which the following allocations are carved. The advised range is that extension's
/// whole 2 MiB pages above the allocation, up to the heap's end (`sbrk(0)`). The stretch below
/// the first of them (at most 2 MiB and the heap's former top) is allocated once and never
/// freed nor touched, so that the heap's next buffers start on a huge page.
pub fn reserve_heap_on_huge_pages() -> usize {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        if !keep_freed_memory() {
            return 0;
        }
        // SAFETY: mallopt, mallinfo2, malloc, free and sbrk(0) are called as glibc documents
        // (sbrk(0) only reads the break); madvise gets whole pages inside the heap's mapping,
        // which the process owns, and MADV_HUGEPAGE changes no memory's contents.
        unsafe {
            if libc::mallopt(libc::M_TOP_PAD, HUGE_PAGE_HEAP_BYTES as i32) != 1 {
                return 0;
            }
            let top = libc::mallinfo2().keepcost;
            let probe = libc::malloc(top + 4096);
            libc::mallopt(libc::M_TOP_PAD, DEFAULT_TOP_PAD_BYTES);
            if probe.is_null() {
                return 0;
            }
            let start = probe as usize;
            libc::free(probe);
            let end = libc::sbrk(0) as usize;
            // the probe must have come from the main arena's grown heap: its end lies a pad's
            // length beyond it (a thread's arena, or an mmap, would not)
            if end < start + HUGE_PAGE_HEAP_BYTES
                || end > start + HUGE_PAGE_HEAP_BYTES + top + (1 << 20)
            {
                return 0;
            }
            // glibc wrote the heap's new top header at the probe's end: the huge pages start
            // above it, where nothing has been touched (a small page faulted in within a 2 MiB
            // range keeps the whole range on small pages)
            let from = (start + top + 4096 + 64).next_multiple_of(HUGE_PAGE_BYTES);
            let to = end / HUGE_PAGE_BYTES * HUGE_PAGE_BYTES;
            if to <= from
                || libc::madvise(from as *mut libc::c_void, to - from, libc::MADV_HUGEPAGE) != 0
            {
                return 0;
            }
            // The heap's free top starts at the probe, below the first untouched huge page: a
            // filler kept for the process' life takes that stretch (its pages are not touched
            // again), so that the next allocation starts at `from`. A chunk of a request r spans r + 8
            // bytes rounded up to 16; `from − start` is a multiple of 16 (both are aligned).
            if from - start >= 64 {
                // black_box: an allocation never read could be optimised away
                let filler = std::hint::black_box(libc::malloc(from - start - 8));
                debug_assert!(filler.is_null() || filler as usize == start);
            }
            to - from
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        0
    }
}
