//! Widening compact weights (the page downloads them: untrusted bytes): a typed error, or a plain
//! safetensors buffer that parses, holds no quantisation left-overs and no more values than the
//! limit; widening it again changes nothing.
#![no_main]

use libfuzzer_sys::fuzz_target;
use safetensors::tensor::{Dtype, SafeTensors};

fuzz_target!(|data: &[u8]| {
    let Ok(wide) = quant::widen(data.to_vec(), Dtype::F16, "fuzz") else { return };
    if !quant::is_quantized(data) {
        assert_eq!(wide, data, "a buffer that is not compact passes unchanged");
        return;
    }
    let st = SafeTensors::deserialize(&wide).expect("a widened buffer parses");
    let values: usize = st.tensors().iter().map(|(_, v)| v.shape().iter().product::<usize>()).sum();
    assert!(values <= quant::MAX_WIDE_VALUES + data.len());
    assert!(!quant::is_quantized(&wide));
    assert_eq!(quant::widen(wide.clone(), Dtype::F16, "again").expect("plain passes"), wide);
});
