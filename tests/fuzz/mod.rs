//! A fuzz harness for the readers on stable Rust: every input is a valid shipped file mutated by
//! a seeded generator (`targets`, `mutate`), written to a scratch folder and read through the
//! reader's public entry point. Three properties are checked on every input:
//!
//! - no panic (caught, with the panic's message and place);
//! - the peak heap the read allocates stays within `allowance` (a multiple of the input's size,
//!   plus, for glTF, of its JSON and of the evaluation its clip asks for), measured by the
//!   counting allocator;
//! - an error is one line that names the file (or, for a folder or a mesh given as topology, one
//!   of the files read), and is not an internal error.
//!
//! Each input is made from (seed, reader, input number) alone, so a failure is replayed with
//! `FUZZ_SEED=<seed> FUZZ_REPLAY=<reader>:<number> make fuzz`; the failing input is also saved.

pub mod alloc;
pub mod glb;
pub mod mutate;
pub mod rng;
pub mod targets;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use rng::Rng;
use targets::{Case, Corpus, Target};

/// The peak heap a read may take: `INPUT_FACTOR` times the bytes of the files it reads, plus
/// what a reader's own structures justify beyond that (`Target::extra_allowance`: glTF), plus `SLACK`.
///
/// 48x the input: a reader holds the file (1x) and what it decodes from it. The densest decode is
/// BVH's tokens: a 2-byte token ("a ") becomes a 24-byte (offset, slice) entry, 12x, and a Vec
/// holds its old and new buffers while it grows (3x its length): 36x, plus the file. A JSON number
/// of 2 bytes becomes an 8-byte f64 (4x, 12x while growing); binary caches decode 12 bytes into 12.
/// A header that makes a reader allocate for what it claims rather than for what the file holds
/// (a count of u32::MAX) passes this by orders of magnitude, which is what the bound is there to catch.
pub const INPUT_FACTOR: usize = 48;
/// glTF's JSON is parsed into gltf-json's structures: a 3-byte `{},` node is a 240-byte `Node`,
/// 80x, 3x that while the Vec grows.
pub const GLTF_JSON_FACTOR: usize = 256;
/// A glTF clip is evaluated at a rate for its length, which the file's size does not bound (two
/// keys make an hour): the reader's own account of the positions, poses and joint transforms it
/// holds over the frames (`gltf::evaluation_bytes`, capped at 3 GiB), and as much again for the
/// growth of the joint transforms' Vec and each thread's working copies of the mesh.
pub const EVALUATION_FACTOR: usize = 2;
/// Fixed costs independent of the input: rayon's pool, lazily built tables, error messages.
pub const SLACK: usize = 2 << 20;
/// Beyond this (over the allowance) a read is stopped before it allocates, and the input reported.
pub const HARD_LIMIT: usize = 2 << 30;

pub fn allowance(input_bytes: usize, extra: usize) -> usize {
    INPUT_FACTOR * input_bytes + extra + SLACK
}

/// An input still being read after this long stops the run, its label printed: a read that
/// hangs or runs away with the time is a finding as much as a panic is.
pub const WATCHDOG: Duration = Duration::from_secs(60);

/// The input being read, and since when (for the watchdog).
static READING: Mutex<Option<(Instant, String)>> = Mutex::new(None);

fn start_watchdog() {
    static STARTED: std::sync::Once = std::sync::Once::new();
    STARTED.call_once(|| {
        std::thread::spawn(|| loop {
            std::thread::sleep(Duration::from_secs(1));
            if let Some((since, label)) = &*READING.lock().unwrap_or_else(|e| e.into_inner()) {
                if since.elapsed() > WATCHDOG {
                    eprintln!("\nfuzz: a read has run for over {} s, aborting; the input was:\n{label}", WATCHDOG.as_secs());
                    std::process::abort();
                }
            }
        });
    });
}

/// The harness's panic hook keeps the last panic's message here instead of printing it.
static LAST_PANIC: Mutex<Option<String>> = Mutex::new(None);

/// Tests of this binary share the counting allocator and the panic hook: one at a time.
pub static SERIAL: Mutex<()> = Mutex::new(());

/// What went wrong with one input.
pub struct Failure {
    pub target: &'static str,
    pub seed: u64,
    pub index: u64,
    pub problem: String,
    pub log: Vec<String>,
    pub saved: PathBuf,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{} input {} (seed {:#x}): {}", self.target, self.index, self.seed, self.problem)?;
        writeln!(f, "  mutations: {}", self.log.join("; "))?;
        writeln!(f, "  input saved in {}", self.saved.display())?;
        write!(f, "  replay: FUZZ_SEED={:#x} FUZZ_REPLAY={}:{} make fuzz", self.seed, self.target, self.index)
    }
}

/// Counts of one reader's inputs.
#[derive(Default, Clone)]
pub struct Tally {
    pub inputs: u64,
    pub accepted: u64,
    pub refused: u64,
    pub failures: u64,
    /// Time in the reader, and in all (making, writing, reading and judging the input).
    pub read_time: Duration,
    pub total_time: Duration,
    /// The largest peak heap of one read, and the largest share of an input's allowance (and
    /// which input that was).
    pub peak: usize,
    pub worst_share: f64,
    pub worst_input: u64,
}

/// The scratch folder inputs are written to, and where failing inputs are kept.
pub struct Workspace {
    scratch: tempfile::TempDir,
    failures: PathBuf,
}

impl Workspace {
    pub fn new() -> Workspace {
        let failures = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-failures");
        // Inputs are written and removed by the thousand: in memory where the system has it.
        let shm = Path::new("/dev/shm");
        let scratch = if shm.is_dir() { tempfile::tempdir_in(shm) } else { tempfile::tempdir() };
        Workspace { scratch: scratch.expect("a scratch folder"), failures }
    }
}

fn write_case(dir: &Path, case: &Case) {
    if dir.exists() {
        std::fs::remove_dir_all(dir).expect("clear the input folder");
    }
    std::fs::create_dir_all(dir).expect("the input folder");
    for (name, bytes) in &case.files {
        let path = dir.join(name);
        if let Some(folder) = name.strip_suffix('/') {
            std::fs::create_dir_all(dir.join(folder)).expect("a folder of the input");
            continue;
        }
        std::fs::create_dir_all(path.parent().unwrap()).expect("the input's folder");
        std::fs::write(&path, bytes).expect("write the input");
    }
}

/// The problem with a read's outcome, if any: a panic, a peak heap of `used` bytes over `limit`,
/// an error that is internal, of several lines, or names none of the input's files.
fn judge(case: &Case, outcome: &std::thread::Result<Result<(), skelcache::Error>>, used: usize, limit: usize) -> Option<String> {
    let result = match outcome {
        Err(payload) => {
            let message = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            let hooked = LAST_PANIC.lock().unwrap_or_else(|e| e.into_inner()).take();
            return Some(format!("panic: {}", hooked.unwrap_or(message).replace('\n', " ")));
        }
        Ok(result) => result,
    };
    if used > limit {
        return Some(format!("allocated {used} bytes at its peak, over the {limit} allowed for {} bytes of input", case.input_bytes()));
    }
    let Err(error) = result else { return None };
    let message = error.to_string();
    if matches!(error, skelcache::Error::Internal(_)) {
        return Some(format!("an internal error for bad input: {message}"));
    }
    if message.contains('\n') {
        return Some(format!("an error of several lines: {message:?}"));
    }
    if !case.names.iter().any(|n| message.contains(n.as_str())) {
        return Some(format!("the error does not name the file ({}): {message}", case.names.join(" or ")));
    }
    None
}

/// Runs `read` with the allocator measuring: its result, and the peak heap it took over what was
/// live before. Past `hard_limit` more, the process aborts, printing `label`.
pub fn measured<T>(label: &str, hard_limit: usize, read: impl FnOnce() -> T) -> (T, usize) {
    let live = alloc::start_measuring(label, hard_limit);
    let result = read();
    let peak = alloc::stop_measuring();
    (result, peak.saturating_sub(live))
}

/// Makes, writes, reads and judges input `index` of `target` under `seed`.
pub fn run_input(corpus: &Corpus, target: &Target, seed: u64, index: u64, work: &Workspace, tally: &mut Tally) -> Option<Failure> {
    let begun = Instant::now();
    let mut rng = Rng::for_input(seed, target.name, index);
    let case = (target.make)(corpus, &mut rng);
    let dir = work.scratch.path().join("input");
    write_case(&dir, &case);

    let label = format!("{} input {index} (seed {seed:#x}): {}", target.name, case.log.join("; "));
    // Computed before the measured read (it may read the input itself).
    let extra = target.extra_allowance.map_or(0, |extra| extra(&dir, &case));
    let limit = allowance(case.input_bytes(), extra);
    let hard_limit = limit + HARD_LIMIT;
    let started = Instant::now();
    *READING.lock().unwrap_or_else(|e| e.into_inner()) = Some((started, label.clone()));
    let (outcome, used) = measured(&label, hard_limit, || catch_unwind(AssertUnwindSafe(|| (target.read)(corpus, &dir, &case))));
    *READING.lock().unwrap_or_else(|e| e.into_inner()) = None;
    tally.read_time += started.elapsed();
    tally.inputs += 1;

    tally.peak = tally.peak.max(used);
    let share = used as f64 / limit as f64;
    if share > tally.worst_share {
        tally.worst_share = share;
        tally.worst_input = index;
    }
    match &outcome {
        Ok(Ok(_)) => tally.accepted += 1,
        Ok(Err(_)) => tally.refused += 1,
        Err(_) => {}
    }
    let problem = judge(&case, &outcome, used, limit);
    tally.total_time += begun.elapsed();
    let problem = problem?;
    tally.failures += 1;
    let saved = work.failures.join(format!("{}-{seed:x}-{index}", target.name));
    write_case(&saved, &case);
    Some(Failure { target: target.name, seed, index, problem, log: case.log, saved })
}

/// Runs `body` with the harness's panic hook (a read's panics kept for the report, not printed).
/// (The watchdog starts with it.)
pub fn with_quiet_panics<T>(body: impl FnOnce() -> T) -> T {
    start_watchdog();
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        // Quiet only inside a read: a panic of the harness itself is printed.
        if READING.lock().unwrap_or_else(|e| e.into_inner()).is_none() {
            eprintln!("{info}");
        }
        *LAST_PANIC.lock().unwrap_or_else(|e| e.into_inner()) = Some(info.to_string());
    }));
    let result = body();
    std::panic::set_hook(previous);
    result
}

/// One row per reader: inputs, accepted and refused, failures, time, peak heap.
pub fn report(targets: &[Target], tallies: &[Tally]) -> String {
    let mut out = format!(
        "{:<16} {:>9} {:>9} {:>9} {:>7} {:>8} {:>8} {:>9} {:>10} {:>9}\n",
        "reader", "inputs", "accepted", "refused", "failed", "read s", "total s", "peak MiB", "peak/bound", "(input)"
    );
    for (t, c) in targets.iter().zip(tallies) {
        out += &format!(
            "{:<16} {:>9} {:>9} {:>9} {:>7} {:>8.1} {:>8.1} {:>9.1} {:>10.2} {:>9}\n",
            t.name,
            c.inputs,
            c.accepted,
            c.refused,
            c.failures,
            c.read_time.as_secs_f64(),
            c.total_time.as_secs_f64(),
            c.peak as f64 / (1 << 20) as f64,
            c.worst_share,
            c.worst_input
        );
    }
    let sum = |f: &dyn Fn(&Tally) -> f64| tallies.iter().map(f).sum::<f64>();
    out += &format!(
        "{:<16} {:>9} {:>9} {:>9} {:>7} {:>8.1} {:>8.1}\n",
        "all",
        sum(&|c| c.inputs as f64),
        sum(&|c| c.accepted as f64),
        sum(&|c| c.refused as f64),
        sum(&|c| c.failures as f64),
        sum(&|c| c.read_time.as_secs_f64()),
        sum(&|c| c.total_time.as_secs_f64())
    );
    out
}
