//! Progress for long work: a bar with ETA on a terminal, nothing under --quiet, --json or a pipe.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::{ProgressBar, ProgressStyle};

static QUIET: AtomicBool = AtomicBool::new(false);

/// Silences every progress bar of this process (set by --quiet and --json).
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

/// A progress bar over `len` steps, hidden when quiet or when stderr is not a terminal.
pub fn bar(len: u64, label: &str) -> ProgressBar {
    if QUIET.load(Ordering::Relaxed) || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(label.to_string());
    bar
}

/// The wall time of one named phase of a flow (`--json`'s `phases`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Phase {
    pub name: &'static str,
    pub seconds: f64,
    /// The process's peak resident memory so far, in MB, when the phase last ended (Linux's
    /// VmHWM; None elsewhere): where it jumps is the phase that needed the memory.
    pub peak_mb: Option<f64>,
}

/// The process's peak resident set size so far in MB, from /proc/self/status (Linux only).
pub fn peak_resident_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

thread_local! {
    /// The phases recorded by the innermost `timed` call on this thread, if any.
    static PHASES: std::cell::RefCell<Option<Vec<Phase>>> = const { std::cell::RefCell::new(None) };
}

/// Runs `work` as phase `name`: its time is added to the phase of that name of the enclosing
/// `timed` call on this thread (nothing is recorded outside one, or on a rayon worker). Phases are
/// leaves: a phase inside another would be counted twice.
pub fn phase<T>(name: &'static str, work: impl FnOnce() -> T) -> T {
    let start = std::time::Instant::now();
    let out = work();
    let seconds = start.elapsed().as_secs_f64();
    PHASES.with(|phases| {
        if let Some(list) = phases.borrow_mut().as_mut() {
            let peak_mb = peak_resident_mb();
            match list.iter_mut().find(|p| p.name == name) {
                Some(p) => {
                    p.seconds += seconds;
                    p.peak_mb = peak_mb;
                }
                None => list.push(Phase { name, seconds, peak_mb }),
            }
        }
    });
    out
}

/// Runs `work`, returning what it returns and the phases it ran, in first-run order, with an
/// `other` phase for the time outside them.
pub fn timed<T>(work: impl FnOnce() -> T) -> (T, Vec<Phase>) {
    let start = std::time::Instant::now();
    let outer = PHASES.with(|phases| phases.borrow_mut().replace(Vec::new()));
    let out = work();
    let mut list = PHASES.with(|phases| std::mem::replace(&mut *phases.borrow_mut(), outer)).unwrap_or_default();
    let inside: f64 = list.iter().map(|p| p.seconds).sum();
    list.push(Phase { name: "other", seconds: (start.elapsed().as_secs_f64() - inside).max(0.0), peak_mb: peak_resident_mb() });
    (out, list)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_add_up_by_name_and_other_takes_the_rest() {
        let sleep = |ms| std::thread::sleep(std::time::Duration::from_millis(ms));
        let (value, phases) = timed(|| {
            phase("a", || sleep(20));
            phase("b", || sleep(10));
            phase("a", || sleep(20));
            sleep(15);
            7
        });
        assert_eq!(value, 7);
        let names: Vec<_> = phases.iter().map(|p| p.name).collect();
        assert_eq!(names, ["a", "b", "other"]);
        assert!(phases[0].seconds >= 0.040 && phases[1].seconds >= 0.010 && phases[2].seconds >= 0.015, "{phases:?}");
        // Outside `timed` nothing is recorded, and a nested `timed` does not leak into the outer one.
        phase("lost", || ());
        let (_, outer) = timed(|| {
            let (_, inner) = timed(|| phase("inner", || ()));
            assert_eq!(inner[0].name, "inner");
            phase("outer", || ());
        });
        assert_eq!(outer.iter().map(|p| p.name).collect::<Vec<_>>(), ["outer", "other"]);
    }
}
