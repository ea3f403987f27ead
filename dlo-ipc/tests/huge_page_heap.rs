//! `reserve_heap_on_huge_pages` tunes the whole process' heap, so this test has a binary of its
//! own and runs on the main thread (`harness = false`: glibc's main arena, as in a process'
//! `main`).

use dlo_ipc::memory::{reserve_heap_on_huge_pages, HUGE_PAGE_HEAP_BYTES};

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

/// The system's THP mode, the bracketed word of `/sys/kernel/mm/transparent_hugepage/enabled`.
fn thp_mode() -> Option<String> {
    let text = std::fs::read_to_string("/sys/kernel/mm/transparent_hugepage/enabled").ok()?;
    let start = text.find('[')? + 1;
    let end = start + text[start..].find(']')?;
    Some(text[start..end].to_owned())
}

/// A working set of 1.2 MB buffers (a 640 × 480 distance map each), 24 MB in all.
const BUFFER: usize = 640 * 480 * 4;
const BUFFERS: usize = 20;
const SMALL_PAGES: i64 = (BUFFER * BUFFERS / 4096) as i64;

fn main() {
    let advised = reserve_heap_on_huge_pages();
    if !cfg!(all(target_os = "linux", target_env = "gnu")) {
        assert_eq!(advised, 0, "a huge-page heap claimed off glibc");
        println!("huge_page_heap: not glibc, nothing advised");
        return;
    }
    // the whole reserve but the huge pages cut at its two ends and the heap's former top
    assert!(
        (HUGE_PAGE_HEAP_BYTES - (6 << 20)..=HUGE_PAGE_HEAP_BYTES).contains(&advised),
        "advised {advised} bytes of a {HUGE_PAGE_HEAP_BYTES}-byte reserve"
    );
    let before = minor_faults();
    let buffers: Vec<Vec<u8>> = (0..BUFFERS).map(|i| vec![i as u8 | 1; BUFFER]).collect();
    std::hint::black_box(&buffers);
    let faults = minor_faults() - before;
    match thp_mode().as_deref() {
        Some("always" | "madvise") => assert!(
            faults < SMALL_PAGES / 8,
            "{faults} faults for a fresh {} MB working set ({SMALL_PAGES} small pages): not on \
             huge pages",
            (BUFFER * BUFFERS) >> 20
        ),
        // THP off or absent: the advice changes nothing, and the pages come one by one
        mode => assert!(
            faults >= SMALL_PAGES / 2,
            "THP {mode:?}, yet only {faults} faults for {SMALL_PAGES} small pages"
        ),
    }
    println!(
        "huge_page_heap: {advised} bytes advised, {faults} faults for a fresh {} MB working set \
         ({SMALL_PAGES} small pages)",
        (BUFFER * BUFFERS) >> 20
    );
}
