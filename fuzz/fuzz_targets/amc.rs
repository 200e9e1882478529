//! ASF/AMC reader on arbitrary bytes: the input is an ASF skeleton and an AMC motion separated by
//! the first NUL byte (both read as UTF-8, invalid sequences replaced). Parsing must return a typed
//! error or a skeleton and motion whose frames all pose and import onto the 22 joints without
//! panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;
use motion::io::amc::{cmu_pose, import_asf_amc, parse_amc, parse_asf};

fuzz_target!(|data: &[u8]| {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let asf_text = String::from_utf8_lossy(&data[..split]);
    let amc_text = String::from_utf8_lossy(data.get(split + 1..).unwrap_or(&[]));
    let Ok(asf) = parse_asf(&asf_text) else { return };
    let _ = asf.metres_per_unit();
    if let Ok(amc) = parse_amc(&amc_text, &asf) {
        for f in 0..amc.frames.min(4) {
            let _ = cmu_pose(&asf, &amc, f);
        }
    }
    let _ = import_asf_amc(&asf_text, &amc_text);
});
