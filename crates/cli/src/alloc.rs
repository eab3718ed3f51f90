//! The `l0flow` binary's allocator: the system's, with large blocks marked for
//! transparent huge pages.
//!
//! Why: a registration or an in-between allocates fields of tens to hundreds of megabytes
//! and touches each page once or a few times, so much of the time they cost is page faults
//! (14 % of the 64⁴ in-between in `perf`). Backed by 2 MiB pages they fault 512× less
//! often (measured 2026-12-23: the 64⁴ in-between and the 32⁴ registration
//! about 5 % faster, the same peak memory; glibc's `glibc.malloc.hugetlb=1` does the same,
//! but only from the environment of a process being started). The hint changes no byte of
//! any result, and where the system's huge pages are off (`/sys/kernel/mm/
//! transparent_hugepage/enabled` = `never`) it does nothing. `L0FLOW_HUGE_PAGES=0` in the
//! environment turns it off (where the kernel's compaction for huge pages stalls, as it
//! can on a machine whose memory is fragmented).
//!
//! It is the binary's choice (`main.rs`), not the library's: a tool that links
//! `l0flow_cli` keeps its own allocator unless it declares this one:
//!
//! ```
//! #[global_allocator]
//! static GLOBAL: l0flow_cli::alloc::HugePageHint = l0flow_cli::alloc::HugePageHint;
//! # fn main() { assert_eq!(vec![1u8; 8 << 20].iter().map(|&v| v as usize).sum::<usize>(), 8 << 20); }
//! ```

use std::alloc::{GlobalAlloc, Layout, System};

/// [`System`], with blocks of at least [`LARGE`] bytes advised `MADV_HUGEPAGE` (Linux).
pub struct HugePageHint;

/// The smallest block advised: two huge pages, so that at least one aligned 2 MiB page
/// lies inside it.
pub const LARGE: usize = 4 << 20;

// SAFETY: every method forwards to `System` with the caller's arguments unchanged and
// returns what `System` returned, so `System`'s guarantees (a block of the layout's size
// and alignment, or null; dealloc and realloc of what it allocated) are this allocator's.
// The added call only advises the kernel about pages of a block just returned ([`hint`]).
unsafe impl GlobalAlloc for HugePageHint {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded as is (above).
        let p = unsafe { System.alloc(layout) };
        hint(p, layout.size());
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded as is (above).
        let p = unsafe { System.alloc_zeroed(layout) };
        hint(p, layout.size());
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as is (above).
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: forwarded as is (above).
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        hint(p, new_size);
        p
    }
}

/// Whether the hint is on: not when `L0FLOW_HUGE_PAGES=0`. Read once, with `getenv`
/// (`std::env` allocates, and this runs inside the allocator): 0 unread, 1 on, 2 off.
#[cfg(target_os = "linux")]
fn enabled() -> bool {
    use std::sync::atomic::{AtomicU8, Ordering::Relaxed};
    static STATE: AtomicU8 = AtomicU8::new(0);
    match STATE.load(Relaxed) {
        1 => true,
        2 => false,
        _ => {
            // SAFETY: the name is a NUL-terminated literal; getenv returns null or a
            // NUL-terminated string owned by the environment, read here at once and not
            // kept (a race with a thread's setenv is the caller's, as for every getenv).
            let off = unsafe {
                let v = libc::getenv(c"L0FLOW_HUGE_PAGES".as_ptr());
                !v.is_null() && std::ffi::CStr::from_ptr(v).to_bytes() == b"0"
            };
            STATE.store(if off { 2 } else { 1 }, Relaxed);
            !off
        }
    }
}

/// Advises the whole pages inside the block `p .. p + size` for huge pages, if the block
/// is large; a hint, whose failure changes nothing.
#[inline]
fn hint(p: *mut u8, size: usize) {
    #[cfg(target_os = "linux")]
    if !p.is_null() && size >= LARGE && enabled() {
        const PAGE: usize = 4096;
        let start = (p as usize).next_multiple_of(PAGE);
        let end = (p as usize + size) & !(PAGE - 1);
        if end > start {
            // SAFETY: `start .. end` lies inside the block of `size` bytes at `p` that the
            // allocator has just handed out (rounded inwards to whole pages), so the range
            // is mapped and this process's; MADV_HUGEPAGE only changes how the kernel may
            // back those pages, never their contents, and touches no memory itself.
            unsafe {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (p, size);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Blocks below, at and above the threshold, grown across it and zeroed: each holds
    /// what was written, at its alignment (the hint moves no byte).
    #[test]
    fn blocks_keep_their_bytes_across_the_threshold() {
        for (size, grown, align) in [
            (1000, LARGE + 12_345, 8),
            (LARGE - 1, 3 * LARGE, 64),
            (LARGE, LARGE + 1, 4096),
            (3 * LARGE + 7, 100, 16),
        ] {
            let layout = Layout::from_size_align(size, align).unwrap();
            // SAFETY: the layouts have non-zero sizes; every pointer is checked non-null,
            // used within the size it was allocated with, and freed once with its layout.
            unsafe {
                let z = HugePageHint.alloc_zeroed(layout);
                assert!(!z.is_null() && (z as usize).is_multiple_of(align));
                assert!(std::slice::from_raw_parts(z, size).iter().all(|&b| b == 0));
                HugePageHint.dealloc(z, layout);
                let p = HugePageHint.alloc(layout);
                assert!(!p.is_null() && (p as usize).is_multiple_of(align));
                for i in 0..size {
                    *p.add(i) = (i % 251) as u8;
                }
                let q = HugePageHint.realloc(p, layout, grown);
                assert!(!q.is_null() && (q as usize).is_multiple_of(align));
                let kept = size.min(grown);
                let bytes = std::slice::from_raw_parts(q, kept);
                assert!(bytes.iter().enumerate().all(|(i, &b)| b == (i % 251) as u8));
                HugePageHint.dealloc(q, Layout::from_size_align(grown, align).unwrap());
            }
        }
    }
}
