//! NPY reader on arbitrary bytes: a typed error or an array whose element count matches its
//! shape, and which writes and reads back bit for bit.
#![no_main]

use libfuzzer_sys::fuzz_target;
use motion::io::npy::read_npy;

fuzz_target!(|data: &[u8]| {
    let Ok(a) = read_npy(data) else { return };
    assert_eq!(a.shape.iter().product::<usize>(), a.data.len());
    let _ = a.to_poses();
    let b = read_npy(&a.to_bytes()).expect("a written array reads back");
    assert_eq!(a.shape, b.shape);
    assert!(a.data.iter().zip(&b.data).all(|(x, y)| x.to_bits() == y.to_bits()));
});
