//! A counting global allocator: the live heap bytes of the whole process and their peak since the
//! last `start_measuring`, so the harness can see what one read allocated. It counts every thread
//! (the readers use rayon), so reads are measured one at a time.
//!
//! An allocation that would take the live bytes past the hard limit is not attempted: the
//! process prints the label of the input being read (its reader, seed and mutations) and aborts,
//! which is the only way to report it (a global allocator must not unwind, and a failed
//! allocation aborts without saying which input caused it).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

pub struct CountingAllocator;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static HARD_LIMIT: AtomicUsize = AtomicUsize::new(usize::MAX);

const LABEL_BYTES: usize = 1024;

/// The label printed on abort, kept in a fixed buffer: the allocator cannot allocate to print it.
struct Label {
    bytes: UnsafeCell<[u8; LABEL_BYTES]>,
    len: AtomicUsize,
}

// Written only by the harness between reads (`start_measuring`), read only on the way to abort.
unsafe impl Sync for Label {}

static LABEL: Label = Label { bytes: UnsafeCell::new([0; LABEL_BYTES]), len: AtomicUsize::new(0) };

fn grow(size: usize) {
    let live = LIVE.fetch_add(size, Relaxed) + size;
    PEAK.fetch_max(live, Relaxed);
}

fn refuse_past_limit(size: usize) {
    let live = LIVE.load(Relaxed);
    if live.saturating_add(size) > HARD_LIMIT.load(Relaxed) {
        let write = |b: &[u8]| unsafe {
            libc::write(2, b.as_ptr().cast(), b.len());
        };
        write(b"\nfuzz: a read asked for more heap than the hard limit, aborting; the input was:\n");
        let len = LABEL.len.load(Relaxed).min(LABEL_BYTES);
        write(unsafe { &(&*LABEL.bytes.get())[..len] });
        write(b"\n");
        std::process::abort();
    }
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        refuse_past_limit(layout.size());
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grow(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        refuse_past_limit(layout.size());
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grow(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > layout.size() {
            refuse_past_limit(new_size - layout.size());
        }
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            if new_size > layout.size() {
                grow(new_size - layout.size());
            } else {
                LIVE.fetch_sub(layout.size() - new_size, Relaxed);
            }
        }
        p
    }
}

/// Starts measuring one read: the peak restarts from the bytes live now, allocations past
/// `hard_limit` more than that abort with `label`. Returns the live bytes at the start.
pub fn start_measuring(label: &str, hard_limit: usize) -> usize {
    let bytes = label.as_bytes();
    let n = bytes.len().min(LABEL_BYTES);
    unsafe { (&mut *LABEL.bytes.get())[..n].copy_from_slice(&bytes[..n]) };
    LABEL.len.store(n, Relaxed);
    let live = LIVE.load(Relaxed);
    PEAK.store(live, Relaxed);
    HARD_LIMIT.store(live.saturating_add(hard_limit), Relaxed);
    live
}

/// The peak live bytes since `start_measuring`, and lifts the hard limit.
pub fn stop_measuring() -> usize {
    HARD_LIMIT.store(usize::MAX, Relaxed);
    PEAK.load(Relaxed)
}
