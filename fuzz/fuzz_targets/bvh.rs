//! BVH reader on arbitrary bytes (read as UTF-8, invalid sequences replaced): parsing must
//! return a typed error or a file whose forward kinematics, import onto the 22 joints and
//! re-export all work without panicking; an exported motion must parse again, and so must the
//! motion written back onto the file's own skeleton (`bvh_rig::export_on_rig`, the file as the rig).
#![no_main]

use libfuzzer_sys::fuzz_target;
use motion::io::bvh::{bvh_to_motion, parse_bvh};
use motion::io::bvh_export::export_bvh;
use motion::io::bvh_rig::{export_on_rig, RigOptions};

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(bvh) = parse_bvh(&text) else { return };
    assert_eq!(bvh.data.len(), bvh.frames * bvh.num_channels());
    if bvh.frames > 0 {
        let n = bvh.joints.len();
        assert_eq!(bvh.global_positions(0).len(), n);
        assert_eq!(bvh.global_positions(bvh.frames - 1).len(), n);
    }
    if let Ok((m, _map)) = bvh_to_motion(&bvh) {
        let out = export_bvh(&m);
        let again = parse_bvh(&out).expect("an exported motion parses");
        assert_eq!(again.frames, m.len());
        if let Ok(on_rig) = export_on_rig(&m, &bvh, &RigOptions { fps: Some(20.0) }) {
            let back = parse_bvh(&on_rig.text).expect("a motion written on the rig parses");
            assert_eq!(back.joints.len(), bvh.joints.len());
        }
    }
});
