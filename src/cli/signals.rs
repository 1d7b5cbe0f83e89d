//! One behaviour when the user or a farm stops a command (SIGINT: Ctrl-C; SIGTERM: a scheduler):
//! the temporaries are removed, nothing appears under an output's final name, and the process
//! exits 130 / 143 (128 + the signal), wherever it was (Rust, Python, pxr).
//!
//! A handler that only writes the signal's number to a pipe (all a handler may safely do), and a
//! thread that reads the pipe and does the rest in ordinary code: whichever thread the signal
//! lands on (rayon's, pxr's, numpy's BLAS threads started before us), and whatever handler Python
//! had installed (which would have turned SIGINT into a KeyboardInterrupt after the work).

use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::{Mutex, Once};

/// Processes this one started for its work (a batch's shots): a stop is passed on to them, and
/// waited for, so that they remove their own temporaries before this process ends.
static CHILDREN: Mutex<Vec<i32>> = Mutex::new(Vec::new());

pub fn track_child(pid: i32) {
    CHILDREN.lock().unwrap_or_else(|p| p.into_inner()).push(pid);
}

pub fn untrack_child(pid: i32) {
    CHILDREN.lock().unwrap_or_else(|p| p.into_inner()).retain(|&c| c != pid);
}

/// Like any Unix filter: a closed pipe (`skelcache info --json | head`) ends the process quietly
/// (Python ignores SIGPIPE, and the next print would fail as an internal error).
pub fn quiet_on_closed_pipe() {
    // SAFETY: restoring the default disposition of SIGPIPE.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Installs the stop (once per process); call it first thing in an entry point.
pub fn stop_on_signals() {
    #[cfg(unix)]
    {
        static INSTALL: Once = Once::new();
        INSTALL.call_once(install);
    }
}

/// The pipe's write end, for the handler.
static SIGNAL_PIPE: AtomicI32 = AtomicI32::new(-1);

#[cfg(unix)]
extern "C" fn forward(signal: libc::c_int) {
    let byte = signal as u8;
    // SAFETY: write(2) is async-signal-safe; the fd stays open for the life of the process.
    unsafe { libc::write(SIGNAL_PIPE.load(Ordering::Relaxed), (&byte as *const u8).cast(), 1) };
}

#[cfg(unix)]
fn install() {
    let mut fds = [0 as libc::c_int; 2];
    // SAFETY: pipe(2) on a two-element array.
    if unsafe { libc::pipe(fds.as_mut_ptr()) } != 0 {
        return; // the signals keep the action they had
    }
    SIGNAL_PIPE.store(fds[1], Ordering::Relaxed);
    let read_end = fds[0];
    let spawned = std::thread::Builder::new().name("skelcache-signals".into()).spawn(move || loop {
        let mut byte = 0u8;
        // SAFETY: read(2) of one byte into a local.
        if unsafe { libc::read(read_end, (&mut byte as *mut u8).cast(), 1) } != 1 {
            continue;
        }
        stop(byte as libc::c_int);
    });
    if spawned.is_err() {
        return;
    }
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction with a valid handler and an empty mask.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = forward as extern "C" fn(libc::c_int) as usize;
            action.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
}

/// Removes the temporaries and ends the process with 128 + `signal`.
#[cfg(unix)]
fn stop(signal: libc::c_int) -> ! {
    let children = CHILDREN.lock().unwrap_or_else(|p| p.into_inner()).clone();
    for &child in &children {
        // SAFETY: kill(2) of a process this one started.
        unsafe { libc::kill(child, signal) };
    }
    // Up to 10 s for them to clean up; a child reaped elsewhere (ECHILD) is gone too.
    for _ in 0..200 {
        // SAFETY: waitpid(2) without blocking.
        let running = children.iter().filter(|&&c| unsafe { libc::waitpid(c, std::ptr::null_mut(), libc::WNOHANG) } == 0).count();
        if running == 0 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // Held until the process ends: no output is committed after this point.
    let _no_more_commits = crate::formats::atomic::remove_temporaries();
    let message: &[u8] = if signal == libc::SIGINT { b"\nskelcache: interrupted (SIGINT): unfinished outputs removed\n" } else { b"\nskelcache: terminated (SIGTERM): unfinished outputs removed\n" };
    // SAFETY: write(2) to stderr and _exit(2) need no lock another thread could hold.
    unsafe {
        libc::write(2, message.as_ptr().cast(), message.len());
        libc::_exit(128 + signal)
    }
}
