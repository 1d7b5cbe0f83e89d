use skelcache::synth::retarget;
use std::path::PathBuf;
fn capture(name: &str) -> PathBuf { PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/bvh").join(name) }
#[test]
fn debug_nan() {
    let p = capture("test_mocapbank.bvh");
    let m = skelcache::formats::bvh::read_motion(&p).unwrap();
    eprintln!("{:?} {:?} {}", m.channels[0], m.end_sites, m.frame_count());
    let w = m.world_transforms(0);
    eprintln!("{:?}", w[1]);
    let r = retarget::retarget(&m, &p, 3).unwrap();
    eprintln!("{:?}", r.mapping);
    for j in 0..17 { eprintln!("{j} {:?}", r.joint_world[j]); }
}
