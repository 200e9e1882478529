//! NumPy `.npy` arrays of `float32`, the format HumanML3D stores features (`T×263`), joint
//! positions (`T×22×3`) and statistics (`263`) in.
//!
//! Reading accepts format versions 1.0, 2.0 and 3.0, C order, dtypes `<f4`, `>f4`, `<f8`, `>f8`
//! (`f8` is converted to `f32`). Every size is checked against the bytes actually present before
//! anything is allocated, so a hostile header cannot make the reader allocate more than the input
//! justifies. Writing produces version 1.0 (2.0 when the header would not fit), `<f4`, C order,
//! exactly as `numpy.save` lays it out (header padded to a multiple of 64 bytes).

use std::path::Path;

use crate::skeleton::{Pose, NUM_JOINTS};
use crate::{MotionError, Result};

const FORMAT: &str = "npy";
const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// numpy itself refuses more than 64 dimensions; nothing we read has more than 3.
const MAX_NDIM: usize = 32;
/// Longest header we accept (numpy writes a few hundred bytes at most).
const MAX_HEADER_LEN: usize = 1 << 20;

/// A dense array of `f32` in C (row-major) order.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl NpyArray {
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Result<Self> {
        let n = element_count(&shape)?;
        if n != data.len() {
            return Err(MotionError::invalid(
                FORMAT,
                format!("shape {shape:?} holds {n} values but {} were given", data.len()),
            ));
        }
        Ok(NpyArray { shape, data })
    }

    /// Interprets a `T×22×3` array as joint positions (one pose per frame).
    pub fn to_poses(&self) -> Result<Vec<Pose>> {
        if self.shape.len() != 3 || self.shape[1] != NUM_JOINTS || self.shape[2] != 3 {
            return Err(MotionError::invalid(
                FORMAT,
                format!("expected joint positions of shape (T, {NUM_JOINTS}, 3), found {:?}", self.shape),
            ));
        }
        Ok(self
            .data
            .chunks_exact(NUM_JOINTS * 3)
            .map(|f| std::array::from_fn(|j| [f[3 * j], f[3 * j + 1], f[3 * j + 2]]))
            .collect())
    }

    /// Interprets a `T×D` array as `T` rows of `D` values (`D` = `N`).
    pub fn to_rows<const N: usize>(&self) -> Result<Vec<[f32; N]>> {
        if self.shape.len() != 2 || self.shape[1] != N {
            return Err(MotionError::invalid(
                FORMAT,
                format!("expected an array of shape (T, {N}), found {:?}", self.shape),
            ));
        }
        Ok(self.data.chunks_exact(N).map(|r| std::array::from_fn(|i| r[i])).collect())
    }

    /// Joint positions as a `T×22×3` array.
    pub fn from_poses(poses: &[Pose]) -> Self {
        let data = poses.iter().flat_map(|p| p.iter().flat_map(|v| v.iter().copied())).collect();
        NpyArray { shape: vec![poses.len(), NUM_JOINTS, 3], data }
    }

    /// Rows of `N` values as a `T×N` array.
    pub fn from_rows<const N: usize>(rows: &[[f32; N]]) -> Self {
        let data = rows.iter().flat_map(|r| r.iter().copied()).collect();
        NpyArray { shape: vec![rows.len(), N], data }
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        write_npy(&self.shape, &self.data)
    }
}

fn element_count(shape: &[usize]) -> Result<usize> {
    shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| MotionError::invalid(FORMAT, format!("shape {shape:?}: element count overflows")))
}

fn header_err(expected: impl Into<String>, found: impl Into<String>) -> MotionError {
    // The header is the file's one text line.
    MotionError::parse(FORMAT, 1, expected, found)
}

#[derive(Clone, Copy)]
enum Dtype {
    F32 { big: bool },
    F64 { big: bool },
}

impl Dtype {
    fn size(self) -> usize {
        match self {
            Dtype::F32 { .. } => 4,
            Dtype::F64 { .. } => 8,
        }
    }
}

/// Parses an `.npy` file held in memory.
pub fn read_npy(bytes: &[u8]) -> Result<NpyArray> {
    if bytes.len() < 8 {
        return Err(header_err(
            "the 8-byte npy preamble (magic \\x93NUMPY + version)",
            format!("{} bytes", bytes.len()),
        ));
    }
    if &bytes[..6] != MAGIC {
        return Err(header_err("magic string \\x93NUMPY", format!("{:?}", String::from_utf8_lossy(&bytes[..6]))));
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (len_size, utf8) = match major {
        1 => (2usize, false),
        2 => (4, false),
        3 => (4, true),
        _ => return Err(header_err("format version 1.0, 2.0 or 3.0", format!("{major}.{minor}"))),
    };
    let start = 8 + len_size;
    if bytes.len() < start {
        return Err(header_err("the header length field", format!("end of file after {} bytes", bytes.len())));
    }
    let header_len = if len_size == 2 {
        u16::from_le_bytes([bytes[8], bytes[9]]) as usize
    } else {
        u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize
    };
    if header_len > MAX_HEADER_LEN {
        return Err(header_err(format!("a header of at most {MAX_HEADER_LEN} bytes"), format!("{header_len} bytes")));
    }
    let data_start = start + header_len;
    if bytes.len() < data_start {
        return Err(header_err(
            format!("a header of {header_len} bytes"),
            format!("only {} bytes after the preamble (truncated)", bytes.len() - start),
        ));
    }
    let raw = &bytes[start..data_start];
    let text = if utf8 {
        std::str::from_utf8(raw).map_err(|_| header_err("a UTF-8 header", "invalid UTF-8"))?
    } else {
        if !raw.is_ascii() {
            return Err(header_err("an ASCII header", "non-ASCII bytes"));
        }
        std::str::from_utf8(raw).map_err(|_| header_err("an ASCII header", "invalid bytes"))?
    };
    let header = parse_header(text)?;
    let count = element_count(&header.shape)?;
    let size = header.dtype.size();
    let nbytes = count
        .checked_mul(size)
        .ok_or_else(|| MotionError::invalid(FORMAT, format!("shape {:?}: byte count overflows", header.shape)))?;
    let data = &bytes[data_start..];
    if data.len() != nbytes {
        return Err(MotionError::invalid(
            FORMAT,
            format!(
                "shape {:?} needs {nbytes} data bytes after the header (byte {data_start}), file has {}{}",
                header.shape,
                data.len(),
                if data.len() < nbytes { " (truncated)" } else { " (trailing bytes)" }
            ),
        ));
    }
    // `count` is now bounded by the input length.
    let values: Vec<f32> = match header.dtype {
        Dtype::F32 { big } => data
            .chunks_exact(4)
            .map(|c| {
                let b = [c[0], c[1], c[2], c[3]];
                if big {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                }
            })
            .collect(),
        Dtype::F64 { big } => data
            .chunks_exact(8)
            .map(|c| {
                let b = [c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]];
                (if big { f64::from_be_bytes(b) } else { f64::from_le_bytes(b) }) as f32
            })
            .collect(),
    };
    Ok(NpyArray { shape: header.shape, data: values })
}

/// Reads an `.npy` file from disk.
pub fn read_npy_file(path: &Path) -> Result<NpyArray> {
    let bytes = std::fs::read(path).map_err(|e| MotionError::io(path.display().to_string(), e))?;
    read_npy(&bytes).map_err(|e| match e {
        MotionError::Parse { format, line, expected, found } => {
            MotionError::Parse { format, line, expected, found: format!("{found} in {}", path.display()) }
        }
        MotionError::Invalid { format, message } => {
            MotionError::Invalid { format, message: format!("{}: {message}", path.display()) }
        }
        other => other,
    })
}

/// Serialises a C-order `f32` array as `.npy` (`<f4`, version 1.0, or 2.0 for huge headers).
///
/// `data.len()` must equal the product of `shape`; a mismatch is a programming error and panics.
pub fn write_npy(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let n: usize = shape.iter().product();
    assert_eq!(n, data.len(), "write_npy: shape {shape:?} does not match {} values", data.len());
    let shape_txt = match shape.len() {
        0 => "()".to_string(),
        1 => format!("({},)", shape[0]),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // Preamble + header (with the final '\n') is padded with spaces to a multiple of 64.
    let mut pre = 10;
    let mut total = (pre + dict.len() + 1).div_ceil(64) * 64;
    let mut major = 1u8;
    if total - pre > u16::MAX as usize {
        pre = 12;
        total = (pre + dict.len() + 1).div_ceil(64) * 64;
        major = 2;
    }
    let header_len = total - pre;
    let mut out = Vec::with_capacity(total + 4 * data.len());
    out.extend_from_slice(MAGIC);
    out.push(major);
    out.push(0);
    if major == 1 {
        out.extend_from_slice(&(header_len as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(header_len as u32).to_le_bytes());
    }
    out.extend_from_slice(dict.as_bytes());
    out.resize(total - 1, b' ');
    out.push(b'\n');
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Writes a C-order `f32` array to disk as `.npy`.
pub fn write_npy_file(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let n = element_count(shape)?;
    if n != data.len() {
        return Err(MotionError::invalid(
            FORMAT,
            format!("{}: shape {shape:?} holds {n} values but {} were given", path.display(), data.len()),
        ));
    }
    std::fs::write(path, write_npy(shape, data)).map_err(|e| MotionError::io(path.display().to_string(), e))
}

struct Header {
    dtype: Dtype,
    shape: Vec<usize>,
}

/// A tiny parser for the Python dict literal numpy writes:
/// `{'descr': '<f4', 'fortran_order': False, 'shape': (170, 263), }` (padding spaces, final `\n`).
fn parse_header(text: &str) -> Result<Header> {
    let mut p = Cursor { s: text.as_bytes(), i: 0 };
    p.ws();
    p.expect(b'{', "'{' opening the header dict")?;
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    loop {
        p.ws();
        if p.eat(b'}') {
            break;
        }
        let key = p.string()?;
        p.ws();
        p.expect(b':', "':' after a header key")?;
        p.ws();
        match key.as_str() {
            "descr" => descr = Some(p.string()?),
            "fortran_order" => fortran = Some(p.boolean()?),
            "shape" => shape = Some(p.tuple()?),
            other => return Err(header_err("one of the keys 'descr', 'fortran_order', 'shape'", format!("'{other}'"))),
        }
        p.ws();
        if p.eat(b',') {
            continue;
        }
        p.ws();
        p.expect(b'}', "',' or '}' in the header dict")?;
        break;
    }
    p.ws();
    if p.i != p.s.len() {
        return Err(header_err("only padding after the header dict", format!("{:?}", p.rest(20))));
    }
    let descr = descr.ok_or_else(|| header_err("a 'descr' key", "none"))?;
    let fortran = fortran.ok_or_else(|| header_err("a 'fortran_order' key", "none"))?;
    let shape = shape.ok_or_else(|| header_err("a 'shape' key", "none"))?;
    if fortran {
        return Err(MotionError::invalid(FORMAT, "fortran_order True is not supported (C order needed)"));
    }
    let dtype = match descr.as_str() {
        "<f4" => Dtype::F32 { big: false },
        ">f4" => Dtype::F32 { big: true },
        "<f8" => Dtype::F64 { big: false },
        ">f8" => Dtype::F64 { big: true },
        other => {
            return Err(MotionError::invalid(
                FORMAT,
                format!("dtype '{other}' is not supported (float32 '<f4'/'>f4' or float64 '<f8'/'>f8' needed)"),
            ))
        }
    };
    Ok(Header { dtype, shape })
}

struct Cursor<'a> {
    s: &'a [u8],
    i: usize,
}

impl Cursor<'_> {
    fn peek(&self) -> Option<u8> {
        self.s.get(self.i).copied()
    }
    fn rest(&self, n: usize) -> String {
        let end = (self.i + n).min(self.s.len());
        String::from_utf8_lossy(&self.s[self.i..end]).into_owned()
    }
    fn found(&self) -> String {
        match self.peek() {
            None => "end of header".to_string(),
            Some(_) => format!("{:?}", self.rest(12)),
        }
    }
    fn ws(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            self.i += 1;
        }
    }
    fn eat(&mut self, c: u8) -> bool {
        if self.peek() == Some(c) {
            self.i += 1;
            true
        } else {
            false
        }
    }
    fn expect(&mut self, c: u8, what: &str) -> Result<()> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(header_err(what, self.found()))
        }
    }
    fn string(&mut self) -> Result<String> {
        let q = match self.peek() {
            Some(q @ (b'\'' | b'"')) => q,
            _ => return Err(header_err("a quoted string", self.found())),
        };
        self.i += 1;
        let start = self.i;
        while let Some(c) = self.peek() {
            if c == q {
                let s = String::from_utf8_lossy(&self.s[start..self.i]).into_owned();
                self.i += 1;
                return Ok(s);
            }
            if c == b'\\' {
                return Err(header_err("a plain string without escapes", self.found()));
            }
            self.i += 1;
        }
        Err(header_err("a closing quote", "end of header"))
    }
    fn boolean(&mut self) -> Result<bool> {
        for (word, v) in [(&b"True"[..], true), (&b"False"[..], false)] {
            if self.s[self.i..].starts_with(word) {
                self.i += word.len();
                return Ok(v);
            }
        }
        Err(header_err("True or False", self.found()))
    }
    fn tuple(&mut self) -> Result<Vec<usize>> {
        self.expect(b'(', "'(' opening the shape tuple")?;
        let mut dims = Vec::new();
        loop {
            self.ws();
            if self.eat(b')') {
                break;
            }
            let start = self.i;
            while matches!(self.peek(), Some(b'0'..=b'9')) {
                self.i += 1;
            }
            if start == self.i {
                return Err(header_err("a non-negative integer dimension", self.found()));
            }
            let txt = std::str::from_utf8(&self.s[start..self.i]).unwrap_or("");
            let d: usize = txt.parse().map_err(|_| header_err("a dimension that fits in usize", txt.to_string()))?;
            if dims.len() == MAX_NDIM {
                return Err(header_err(format!("at most {MAX_NDIM} dimensions"), "more"));
            }
            dims.push(d);
            self.ws();
            if self.eat(b',') {
                continue;
            }
            self.ws();
            self.expect(b')', "',' or ')' in the shape tuple")?;
            break;
        }
        Ok(dims)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_header(major: u8, dict: &str, data: &[u8]) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.push(major);
        out.push(0);
        let mut h = dict.to_string();
        let pre = if major == 1 { 10 } else { 12 };
        while !(pre + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        if major == 1 {
            out.extend_from_slice(&(h.len() as u16).to_le_bytes());
        } else {
            out.extend_from_slice(&(h.len() as u32).to_le_bytes());
        }
        out.extend_from_slice(h.as_bytes());
        out.extend_from_slice(data);
        out
    }

    fn f32s(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn round_trip_shapes_like_humanml3d() {
        for shape in [vec![263], vec![4, 263], vec![3, 22, 3], vec![0, 263], vec![]] {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = (0..n).map(|i| i as f32 * 0.25 - 3.0).collect();
            let bytes = write_npy(&shape, &data);
            assert_eq!(bytes.len() % 64, (4 * n) % 64, "header padded to 64");
            assert!(bytes[..bytes.len() - 4 * n].ends_with(b"\n"));
            let a = read_npy(&bytes).unwrap();
            assert_eq!(a.shape, shape);
            assert_eq!(a.data, data);
        }
    }

    #[test]
    fn header_matches_numpy_layout() {
        let bytes = write_npy(&[170, 263], &vec![0.0; 170 * 263]);
        let h = std::str::from_utf8(&bytes[10..128]).unwrap();
        assert_eq!(&bytes[..10], b"\x93NUMPY\x01\x00\x76\x00");
        assert!(h.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (170, 263), }"));
    }

    #[test]
    fn reads_v2_v3_big_endian_and_f64() {
        let v = [1.5f32, -2.0, 3.25];
        let a =
            read_npy(&with_header(2, "{'descr': '<f4', 'fortran_order': False, 'shape': (3,), }", &f32s(&v))).unwrap();
        assert_eq!(a.data, v);
        let a =
            read_npy(&with_header(3, "{\"descr\": \"<f4\", \"fortran_order\": False, \"shape\": (1, 3)}", &f32s(&v)))
                .unwrap();
        assert_eq!(a.shape, vec![1, 3]);
        let be: Vec<u8> = v.iter().flat_map(|x| x.to_be_bytes()).collect();
        let a = read_npy(&with_header(1, "{'descr': '>f4', 'fortran_order': False, 'shape': (3,), }", &be)).unwrap();
        assert_eq!(a.data, v);
        let d: Vec<u8> = v.iter().flat_map(|x| (*x as f64).to_le_bytes()).collect();
        let a = read_npy(&with_header(1, "{'shape': (3,), 'fortran_order': False, 'descr': '<f8'}", &d)).unwrap();
        assert_eq!(a.data, v);
    }

    fn is_parse(r: Result<NpyArray>) -> bool {
        matches!(r, Err(MotionError::Parse { .. }))
    }
    fn is_invalid(r: Result<NpyArray>) -> bool {
        matches!(r, Err(MotionError::Invalid { .. }))
    }

    #[test]
    fn wrong_magic_and_empty() {
        assert!(is_parse(read_npy(b"")));
        assert!(is_parse(read_npy(b"\x93NUMP")));
        let mut b = write_npy(&[2], &[1.0, 2.0]);
        b[1] = b'X';
        assert!(is_parse(read_npy(&b)));
        let mut b = write_npy(&[2], &[1.0, 2.0]);
        b[6] = 9;
        assert!(is_parse(read_npy(&b)));
    }

    #[test]
    fn truncated_header() {
        let b = write_npy(&[2], &[1.0, 2.0]);
        for cut in [8, 9, 10, 40, 127] {
            assert!(is_parse(read_npy(&b[..cut])), "cut at {cut}");
        }
        // Declared header longer than anything allowed.
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&[2, 0]);
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(is_parse(read_npy(&b)));
    }

    #[test]
    fn unsupported_dtypes_and_order() {
        for descr in ["<i4", "<f2", "|u1", "<c8", "O"] {
            let b =
                with_header(1, &format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': (1,), }}"), &[0; 4]);
            assert!(is_invalid(read_npy(&b)), "{descr}");
        }
        let b = with_header(1, "{'descr': '<f4', 'fortran_order': True, 'shape': (1,), }", &f32s(&[1.0]));
        assert!(is_invalid(read_npy(&b)));
    }

    #[test]
    fn malformed_dicts() {
        for dict in [
            "{'descr': '<f4', 'shape': (1,), }",
            "{'descr': '<f4', 'fortran_order': Maybe, 'shape': (1,), }",
            "{'descr': '<f4', 'fortran_order': False, 'shape': (1,-2), }",
            "{'descr': '<f4', 'fortran_order': False, 'shape': (1,, }",
            "{'descr': '<f4', 'fortran_order': False, 'shape': [1], }",
            "{'descr': '<f4', 'fortran_order': False, 'shape': (1,), 'extra': 1}",
            "{'descr': '<f4 , 'fortran_order': False, 'shape': (1,)}",
            "'descr': '<f4', 'fortran_order': False, 'shape': (1,)}",
            "{'descr': '<f4', 'fortran_order': False, 'shape': (1,)} trailing",
            "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999999,)}",
        ] {
            assert!(is_parse(read_npy(&with_header(1, dict, &f32s(&[1.0])))), "{dict}");
        }
        let dims = vec!["1"; 40].join(",");
        let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({dims}), }}");
        assert!(is_parse(read_npy(&with_header(1, &dict, &f32s(&[1.0])))));
    }

    #[test]
    fn sizes_must_match_the_data() {
        let dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }";
        assert!(is_invalid(read_npy(&with_header(1, dict, &f32s(&[1.0; 5])))));
        assert!(is_invalid(read_npy(&with_header(1, dict, &f32s(&[1.0; 7])))));
        assert!(is_invalid(read_npy(&with_header(1, dict, &[0u8; 23]))));
        assert!(read_npy(&with_header(1, dict, &f32s(&[1.0; 6]))).is_ok());
        // Overflowing element count and byte count; absurd but representable shapes.
        let big = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}), }}", usize::MAX, 3);
        assert!(is_invalid(read_npy(&with_header(1, &big, &[]))));
        let big = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({},), }}", usize::MAX / 4);
        assert!(is_invalid(read_npy(&with_header(1, &big, &[]))));
        let absurd = "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000, 263), }";
        assert!(is_invalid(read_npy(&with_header(1, absurd, &f32s(&[1.0; 4])))));
    }

    #[test]
    fn typed_conversions() {
        let a = NpyArray::new(vec![2, 22, 3], (0..132).map(|i| i as f32).collect()).unwrap();
        let poses = a.to_poses().unwrap();
        assert_eq!(poses.len(), 2);
        assert_eq!(poses[1][1], [69.0, 70.0, 71.0]);
        assert_eq!(NpyArray::from_poses(&poses), a);
        assert!(a.to_rows::<263>().is_err());
        let r = NpyArray::new(vec![2, 4], vec![0.0; 8]).unwrap();
        assert_eq!(r.to_rows::<4>().unwrap().len(), 2);
        assert!(r.to_poses().is_err());
        assert!(NpyArray::new(vec![2, 4], vec![0.0; 7]).is_err());
    }
}
