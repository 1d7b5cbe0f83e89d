//! The readers fuzzed (tests/fuzz/): a fixed-seed run of at least 20,000 mutated inputs across
//! every reader (here, in `cargo test`), a longer run with a random seed (`make fuzz`: the ignored
//! `long_fuzz_run`), and the defects the fuzzer found, each as a regression case.

mod fuzz;

use std::time::{Duration, Instant};

use fuzz::targets::{shared, targets, Corpus};
use fuzz::{glb, measured, report, run_input, with_quiet_panics, Failure, Tally, Workspace, SERIAL};
use skelcache::formats::{gltf, ReadOptions};

#[global_allocator]
static ALLOCATOR: fuzz::alloc::CountingAllocator = fuzz::alloc::CountingAllocator;

/// The seed of the run in `cargo test`: fixed, so that CI always tries the same inputs.
const CI_SEED: u64 = 0x5eed_0018;

fn listing(failures: &[Failure]) -> String {
    failures.iter().take(20).map(|f| format!("{f}\n")).collect()
}

#[test]
fn mutated_inputs_of_every_reader_are_refused_cleanly() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let corpus = Corpus::load();
    let targets = targets();
    let work = Workspace::new();
    let mut tallies = vec![Tally::default(); targets.len()];
    let mut failures = Vec::new();
    let started = Instant::now();
    with_quiet_panics(|| {
        for (target, tally) in targets.iter().zip(&mut tallies) {
            for index in 0..target.ci_inputs as u64 {
                failures.extend(run_input(&corpus, target, CI_SEED, index, &work, tally));
            }
        }
    });
    println!("fuzz: seed {CI_SEED:#x}, {:.1} s\n{}", started.elapsed().as_secs_f64(), report(&targets, &tallies));
    let inputs: u64 = tallies.iter().map(|t| t.inputs).sum();
    assert!(inputs >= 20_000, "only {inputs} inputs");
    assert!(failures.is_empty(), "{} of {inputs} inputs failed:\n{}", failures.len(), listing(&failures));
}

fn env_number(name: &str) -> Option<u64> {
    let text = std::env::var(name).ok()?;
    let parsed = match text.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => text.parse(),
    };
    Some(parsed.unwrap_or_else(|_| panic!("{name}={text} is not a number")))
}

/// The long run: `FUZZ_SECONDS` (600 by default) or `FUZZ_INPUTS` inputs, whichever ends first,
/// from `FUZZ_SEED` (random by default, printed), the readers interleaved in the proportions of
/// the CI run; `FUZZ_READERS=gltf,bvh` keeps some; `FUZZ_REPLAY=gltf:1234,...` reruns inputs.
#[test]
#[ignore = "the long run, started by `make fuzz`"]
fn long_fuzz_run() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let seed = env_number("FUZZ_SEED").unwrap_or_else(|| {
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap();
        now.as_nanos() as u64 ^ std::process::id() as u64
    });
    let budget = Duration::from_secs(env_number("FUZZ_SECONDS").unwrap_or(600));
    let most = env_number("FUZZ_INPUTS").unwrap_or(u64::MAX);
    let only: Option<Vec<String>> = std::env::var("FUZZ_READERS").ok().map(|s| s.split(',').map(str::to_string).collect());
    let targets: Vec<_> = targets().into_iter().filter(|t| only.as_ref().is_none_or(|o| o.iter().any(|n| n == t.name))).collect();
    println!("fuzz: seed {seed:#x} (replay any input with FUZZ_SEED={seed:#x})");
    let corpus = Corpus::load();
    let work = Workspace::new();
    let mut tallies = vec![Tally::default(); targets.len()];
    let mut failures = Vec::new();

    if let Ok(replay) = std::env::var("FUZZ_REPLAY") {
        with_quiet_panics(|| {
            for item in replay.split(',') {
                let (name, index) = item.split_once(':').unwrap_or_else(|| panic!("FUZZ_REPLAY item {item:?} is not reader:number"));
                let i = targets.iter().position(|t| t.name == name).unwrap_or_else(|| panic!("no reader named {name}"));
                let index: u64 = index.parse().unwrap_or_else(|_| panic!("{index:?} is not an input number"));
                match run_input(&corpus, &targets[i], seed, index, &work, &mut tallies[i]) {
                    Some(failure) => println!("{failure}"),
                    None => println!("{name} input {index}: no problem"),
                }
            }
        });
        return;
    }

    let started = Instant::now();
    let mut next = vec![0u64; targets.len()];
    let mut total = 0u64;
    let mut last_print = Instant::now();
    with_quiet_panics(|| {
        'run: loop {
            // One round: each reader in proportion to its share of the CI run.
            for (i, target) in targets.iter().enumerate() {
                for _ in 0..(target.ci_inputs / 500).max(1) {
                    if started.elapsed() >= budget || total >= most {
                        break 'run;
                    }
                    if let Some(failure) = run_input(&corpus, target, seed, next[i], &work, &mut tallies[i]) {
                        println!("{failure}");
                        failures.push(failure);
                    }
                    next[i] += 1;
                    total += 1;
                }
            }
            if last_print.elapsed() > Duration::from_secs(60) {
                println!("fuzz: {total} inputs in {:.0} s, {} failures", started.elapsed().as_secs_f64(), failures.len());
                last_print = Instant::now();
            }
        }
    });
    println!("fuzz: seed {seed:#x}, {total} inputs in {:.1} s\n{}", started.elapsed().as_secs_f64(), report(&targets, &tallies));
    assert!(failures.is_empty(), "{} of {total} inputs failed:\n{}", failures.len(), listing(&failures));
}

#[test]
fn a_clip_of_few_vertices_under_many_nodes_is_capped_by_all_that_it_holds() {
    // The cap on a glTF evaluation counted positions only, while every frame also holds a world
    // matrix per node and per skin joint: Fox cut to 3 unskinned vertices at a million frames per
    // second passed it (10 million positions) and went on to allocate 11 GB of poses.
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let bytes = std::fs::read(shared("gltf/Fox.glb")).unwrap();
    let (json, bin) = glb::split(&bytes).unwrap();
    let mut doc: serde_json::Value = serde_json::from_slice(&json).unwrap();
    doc["nodes"][1].as_object_mut().unwrap().remove("skin");
    doc["accessors"][0]["count"] = serde_json::json!(3);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("few.glb");
    std::fs::write(&path, glb::join(doc.to_string().as_bytes(), bin.as_deref())).unwrap();
    let options = ReadOptions { fps: Some(1e6), ..Default::default() };
    let (result, used) = measured("few.glb at 1e6 fps", 1 << 30, || gltf::read(&path, &options).map(drop));
    let m = result.unwrap_err().to_string();
    assert!(m.contains("few.glb") && m.contains("of 3 vertices and 50 transforms, more than the 3 GiB"), "{m}");
    assert!(used < 16 << 20, "{used} bytes allocated before refusing");
}

#[test]
fn a_bvh_capture_is_read_without_tokenizing_its_motion() {
    // The reader needs the HIERARCHY only, yet tokenized the whole file: 12 times the size of a
    // long capture's MOTION section, kept while the hierarchy was parsed.
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let text = std::fs::read_to_string(shared("bvh/test_mocapbank.bvh")).unwrap();
    let motion = text.find("MOTION").unwrap();
    let frames = text[motion..].lines().nth(3).unwrap();
    let mut long = text[..motion].to_string() + "MOTION\nFrames: 100000\nFrame Time: 0.0333333\n";
    while long.len() < 40 << 20 {
        long.push_str(frames);
        long.push('\n');
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.bvh");
    std::fs::write(&path, &long).unwrap();
    let (skeleton, used) = measured("long.bvh", 1 << 30, || skelcache::formats::bvh::read_skeleton(&path));
    assert_eq!(skeleton.unwrap().joint_count(), 19);
    // The file itself, and little more.
    assert!(used < long.len() + (1 << 20), "{used} bytes for a {}-byte file", long.len());
}
