//! Progress for long work, one task per phase the user sees (read, rig fit, detail training,
//! prediction, write), in its real units (frames, iterations): on a terminal a bar redrawn at least
//! every 250 ms with the ETA where the length is known; otherwise one line per task when it ends,
//! for farm and CI logs; nothing under --quiet or --json.
//!
//! A task is started by the flow that knows the phase; the loops inside it (the optimiser's
//! iterations, the fit's alternations, frames in chunks) report through `advance` and `note`
//! without knowing which task, if any, is showing, so the library functions keep their signatures
//! and cost nothing under the Python API (quiet by default).

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

static QUIET: AtomicBool = AtomicBool::new(false);

/// The tasks running, innermost last: `advance` and `note` go to the innermost.
static TASKS: Mutex<Vec<Arc<TaskState>>> = Mutex::new(Vec::new());

/// Silences every progress bar and line of this process (set by --quiet and --json).
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// A progress bar over `len` steps, hidden when quiet or when stderr is not a terminal.
pub fn bar(len: u64, label: &str) -> ProgressBar {
    if quiet() || !std::io::stderr().is_terminal() {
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

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shown {
    /// A bar on the terminal.
    Bar,
    /// One line on stderr when the task ends.
    Line,
    Quiet,
}

struct TaskState {
    name: &'static str,
    unit: &'static str,
    bar: ProgressBar,
    shown: Shown,
    started: Instant,
}

/// One phase of a command's work as the user sees it. Finish it with `finish` when the phase
/// succeeded: a task dropped unfinished (an error) leaves no line, so a failing command's stderr
/// is its error.
pub struct Task {
    state: Arc<TaskState>,
}

/// Starts the task `name` of `len` units (None: not known ahead, no ETA), counted in `unit`
/// ("frames", "iterations"; "" for a phase without a unit of its own).
pub fn task(name: &'static str, len: Option<u64>, unit: &'static str) -> Task {
    let shown = if quiet() {
        Shown::Quiet
    } else if std::io::stderr().is_terminal() {
        Shown::Bar
    } else {
        Shown::Line
    };
    let bar = match (shown, len) {
        (Shown::Bar, Some(len)) => ProgressBar::new(len).with_style(style(
            "{prefix:>18} [{bar:30}] {pos}/{len} {unit}{msg} {elapsed_precise} eta {eta}",
            unit,
        )),
        (Shown::Bar, None) => ProgressBar::new_spinner().with_style(style("{prefix:>18} {spinner} {pos} {unit}{msg} {elapsed_precise}", unit)),
        // Hidden bars still count, for the line at the end.
        (_, len) => {
            let bar = ProgressBar::hidden();
            if let Some(len) = len {
                bar.set_length(len);
            }
            bar
        }
    };
    bar.set_prefix(name);
    if shown == Shown::Bar {
        // Redrawn even while a long step of the work does not move the count (elapsed, ETA).
        bar.enable_steady_tick(Duration::from_millis(250));
    }
    let state = Arc::new(TaskState { name, unit, bar, shown, started: Instant::now() });
    lock_tasks().push(state.clone());
    Task { state }
}

fn style(template: &str, unit: &str) -> ProgressStyle {
    let template = template.replace("{unit}", if unit.is_empty() { "" } else { unit });
    ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()).progress_chars("=> ")
}

fn lock_tasks() -> std::sync::MutexGuard<'static, Vec<Arc<TaskState>>> {
    // A panic while the lock was held leaves the list usable: it is only progress.
    TASKS.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Task {
    pub fn inc(&self, n: u64) {
        self.state.bar.inc(n);
    }

    /// The length once it is known (a fit that learns how many iterations it will run).
    pub fn set_length(&self, len: u64) {
        self.state.bar.set_length(len);
    }

    /// Counts the whole length as done (work that ran as one batch).
    pub fn complete(&self) {
        if let Some(len) = self.state.bar.length() {
            self.state.bar.set_position(len);
        }
    }

    pub fn position(&self) -> u64 {
        self.state.bar.position()
    }

    /// Ends the phase: the bar is cleared; without a terminal, its one line is printed
    /// ("skelcache: rig fit: 12 iterations in 3.4 s").
    pub fn finish(self) {
        let state = &self.state;
        if state.shown == Shown::Line {
            eprintln!("skelcache: {}", describe(state.name, state.bar.position(), state.bar.length(), state.unit, state.started.elapsed()));
        }
    }
}

impl Drop for Task {
    fn drop(&mut self) {
        self.state.bar.finish_and_clear();
        let mut tasks = lock_tasks();
        if let Some(at) = tasks.iter().rposition(|t| Arc::ptr_eq(t, &self.state)) {
            tasks.remove(at);
        }
    }
}

/// A finished task's line: its name, the units done (of how many, when short of the length) and
/// its time.
fn describe(name: &str, done: u64, len: Option<u64>, unit: &str, elapsed: Duration) -> String {
    let count = match (unit.is_empty(), len) {
        (true, _) => String::new(),
        (false, Some(len)) if len != done => format!("{done}/{len} {unit} "),
        (false, _) => format!("{done} {unit} "),
    };
    format!("{name}: {count}in {:.2} s", elapsed.as_secs_f64())
}

/// Adds `n` units to the innermost running task when it counts in `unit` (nothing otherwise, or
/// when none runs): what the loops inside a phase call, from any thread. The unit keeps a shared
/// loop (an optimiser inside a prediction, skinning inside a fit) from counting in another task.
pub fn advance(unit: &str, n: u64) {
    if let Some(task) = lock_tasks().last().filter(|t| t.unit == unit) {
        task.bar.inc(n);
    }
}

/// Runs `work` as the task `name` (`task`), finished with its line when `work` returns Ok.
pub fn try_task<T, E>(name: &'static str, len: Option<u64>, unit: &'static str, work: impl FnOnce(&Task) -> Result<T, E>) -> Result<T, E> {
    let task = task(name, len, unit);
    let out = work(&task)?;
    task.finish();
    Ok(out)
}

/// Says what the innermost running task is doing now (the fit's sub-step), after its count.
pub fn note(text: &'static str) {
    if let Some(task) = lock_tasks().last() {
        if task.shown == Shown::Bar {
            task.bar.set_message(format!(" ({text})"));
        }
    }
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
    fn a_finished_task_is_described_by_its_units_and_time() {
        let second = Duration::from_millis(1500);
        assert_eq!(describe("rig fit", 12, None, "iterations", second), "rig fit: 12 iterations in 1.50 s");
        assert_eq!(describe("measure", 175, Some(175), "frames", second), "measure: 175 frames in 1.50 s");
        // A stop short of the length (the optimiser converged) says so.
        assert_eq!(describe("detail training", 40, Some(100), "iterations", second), "detail training: 40/100 iterations in 1.50 s");
        assert_eq!(describe("write", 0, None, "", second), "write: in 1.50 s");
    }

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
