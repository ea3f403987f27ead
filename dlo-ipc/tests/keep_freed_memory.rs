//! `keep_freed_memory` tunes the whole process' allocator, so this test has a binary of its own
//! and runs on the main thread (`harness = false`: glibc's main arena, as in a process' `main`).

use dlo_ipc::memory::keep_freed_memory;

/// Minor page faults of this thread so far.
fn minor_faults() -> i64 {
    // SAFETY: a zeroed rusage is a valid value, and getrusage writes the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    assert_eq!(
        unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut usage) },
        0
    );
    usage.ru_minflt
}

const CHUNK: usize = 100 << 10;
const CHUNKS: usize = 24;
const PAGES: i64 = (CHUNK * CHUNKS / 4096) as i64;

/// Faults of allocating, filling and freeing 2.4 MB in 100 KiB buffers (each below glibc's
/// initial mmap threshold, so from the heap, whose freed top glibc trims past 128 KiB).
fn faults_of_a_working_set() -> i64 {
    let before = minor_faults();
    let buffers: Vec<Vec<u8>> = (0..CHUNKS).map(|i| vec![i as u8 | 1; CHUNK]).collect();
    std::hint::black_box(&buffers);
    drop(buffers);
    minor_faults() - before
}

fn main() {
    if !cfg!(all(target_os = "linux", target_env = "gnu")) {
        // no glibc, no mallopt: the tuning says it changed nothing
        assert!(
            !keep_freed_memory(),
            "keep_freed_memory claims a tuning off glibc"
        );
        println!("keep_freed_memory: not glibc, nothing tuned");
        return;
    }
    // glibc's defaults: the freed top of the heap goes back to the kernel, and every new working
    // set faults its pages in again
    for round in 0..3 {
        let faults = faults_of_a_working_set();
        assert!(
            faults >= PAGES / 2,
            "untuned round {round}: only {faults} faults"
        );
    }
    assert!(keep_freed_memory(), "mallopt refused the settings");
    faults_of_a_working_set(); // the last trim left the heap short: it grows once more
    for round in 0..3 {
        let faults = faults_of_a_working_set();
        assert!(
            faults < PAGES / 10,
            "tuned round {round}: {faults} faults for a working set freed just before ({PAGES} pages)"
        );
    }
    println!("keep_freed_memory: a freed working set is reused without faulting its pages in");
}
