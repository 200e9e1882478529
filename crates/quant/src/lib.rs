//! `quant`: compact storage of safetensors weights for the page's first visit, and their
//! widening back to a plain f16 or f32 safetensors buffer on load.
//!
//! Two schemes, both symmetric and weight-only (the network computes in f32 as before):
//!
//! | scheme | stored as | scales | bytes per weight |
//! |---|---|---|---|
//! | [`Scheme::Int8`] | `I8`, the tensor's own shape | one per row (`dims[0]`), f16 | ≈ 1 |
//! | [`Scheme::Int4`] | two values per `U8` (low nibble first), `q + 8` | one per group of `group` values along the row, f16 | ≈ 0.5 + 2/group |
//!
//! A quantised tensor `name` keeps its name; its scales are the tensor `name` + [`SCALE_SUFFIX`]
//! (its dtype says the scheme: `I8` int8, `U8` int4), and an int4 tensor's shape is the `I64`
//! tensor `name` + [`SHAPE_SUFFIX`]. The header metadata holds only [`FORMAT_KEY`] = [`FORMAT`]
//! (one key, so the bytes are the same on every run). Tensors left out (biases, norms, small or
//! integer tensors) are kept as they are. [`widen`] returns a buffer without any of this, so
//! the loaders of the model and of the text encoder read it like any other.
//!
//! The buffer of [`widen`] comes from the network: every shape and size is checked against the
//! header before anything is allocated, and a malformed buffer is an [`Error`], not a panic.
//!
//! It knows nothing of the models that use it.

use std::collections::HashMap;

use half::f16;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

/// Header metadata key that marks a quantised buffer.
pub const FORMAT_KEY: &str = "quant";
/// Its value.
pub const FORMAT: &str = "motionlab-quant/1";
/// Name suffix of a quantised tensor's scales.
pub const SCALE_SUFFIX: &str = ".qscale";
/// Name suffix of an int4 tensor's shape.
pub const SHAPE_SUFFIX: &str = ".qshape";
/// Most values a widened buffer may hold (4 Gi bytes of f32): a header that claims more is refused.
pub const MAX_WIDE_VALUES: usize = 1 << 30;

/// How one tensor is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scheme {
    /// One int8 value per weight, one scale per row.
    Int8,
    /// One int4 value per weight, one scale per `group` values of a row (`group` even, dividing
    /// the row length).
    Int4 { group: usize },
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{what}: not a safetensors buffer: {source}")]
    Safetensors { what: String, source: safetensors::SafeTensorError },
    #[error("{what}: tensor {tensor}: {message}")]
    Tensor { what: String, tensor: String, message: String },
}

pub type Result<T> = std::result::Result<T, Error>;

fn st_err(what: &str) -> impl Fn(safetensors::SafeTensorError) -> Error + '_ {
    move |source| Error::Safetensors { what: what.to_string(), source }
}

fn floats(view: &TensorView<'_>) -> Option<Vec<f32>> {
    let d = view.data();
    match view.dtype() {
        Dtype::F32 => Some(d.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()),
        Dtype::F16 => Some(d.chunks_exact(2).map(|c| f16::from_le_bytes([c[0], c[1]]).to_f32()).collect()),
        _ => None,
    }
}

/// The scale that maps the largest magnitude of `v` to `levels` (stored as f16, so the one
/// used to quantise is the f16 one the loader will see).
fn scale_of(v: &[f32], levels: f32) -> f16 {
    let m = v.iter().fold(0f32, |m, x| m.max(x.abs()));
    f16::from_f32(if m > 0.0 { m / levels } else { 0.0 })
}

/// The int4 scale of a group with the least squared error: the largest magnitude mapped to 7,
/// or a little less (clipping the largest values to round the many small ones more finely);
/// 16 candidates from 1.0 down to 0.625 of the largest magnitude.
fn best_int4_scale(g: &[f32]) -> f16 {
    let full = scale_of(g, 7.0);
    let mut best = (f64::INFINITY, full);
    for k in 0..16 {
        let s = f16::from_f32(full.to_f32() * (1.0 - 0.025 * k as f32));
        let err: f64 = g.iter().map(|&x| ((x - quant(x, s.to_f32(), 7.0) as f32 * s.to_f32()) as f64).powi(2)).sum();
        if err < best.0 {
            best = (err, s);
        }
    }
    best.1
}

fn quant(x: f32, s: f32, levels: f32) -> i32 {
    if s > 0.0 {
        (x / s).round().clamp(-levels, levels) as i32
    } else {
        0
    }
}

/// Re-encodes a safetensors buffer: every F32 or F16 tensor for which `choose(name, shape)` gives
/// a scheme is quantised, the others are kept (F32 ones stored as F16). `what` names the buffer
/// in errors. The result is deterministic.
pub fn quantize(bytes: &[u8], what: &str, choose: impl Fn(&str, &[usize]) -> Option<Scheme>) -> Result<Vec<u8>> {
    let st = SafeTensors::deserialize(bytes).map_err(st_err(what))?;
    let metadata = HashMap::from([(FORMAT_KEY.to_string(), FORMAT.to_string())]);
    let mut owned: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    let mut kept: Vec<(String, TensorView<'_>)> = Vec::new();
    let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
    names.sort();
    for name in names {
        let view = st.tensor(&name).map_err(st_err(what))?;
        let shape = view.shape().to_vec();
        let Some(values) = floats(&view) else {
            kept.push((name, view));
            continue;
        };
        let bad = |message: String| Error::Tensor { what: what.into(), tensor: name.clone(), message };
        let rows = shape.first().copied().unwrap_or(1);
        let row_len = values.len().checked_div(rows).unwrap_or(0);
        match choose(&name, &shape) {
            Some(_) if shape.len() < 2 || row_len == 0 => {
                return Err(bad(format!("shape {shape:?}: only tensors of rank 2 or more with values quantise")))
            }
            Some(Scheme::Int8) => {
                let mut q = Vec::with_capacity(values.len());
                let mut scales = Vec::with_capacity(rows * 2);
                for row in values.chunks_exact(row_len) {
                    let s = scale_of(row, 127.0);
                    q.extend(row.iter().map(|&x| quant(x, s.to_f32(), 127.0) as i8 as u8));
                    scales.extend(s.to_le_bytes());
                }
                owned.push((format!("{name}{SCALE_SUFFIX}"), Dtype::F16, vec![rows], scales));
                owned.push((name, Dtype::I8, shape, q));
            }
            Some(Scheme::Int4 { group }) => {
                if group == 0 || group % 2 != 0 || row_len % group != 0 {
                    return Err(bad(format!("int4 group {group} must be even and divide the row length {row_len}")));
                }
                let groups = values.len() / group;
                let mut q = Vec::with_capacity(values.len() / 2);
                let mut scales = Vec::with_capacity(groups * 2);
                for g in values.chunks_exact(group) {
                    let s = best_int4_scale(g);
                    for pair in g.chunks_exact(2) {
                        let lo = (quant(pair[0], s.to_f32(), 7.0) + 8) as u8;
                        let hi = (quant(pair[1], s.to_f32(), 7.0) + 8) as u8;
                        q.push(lo | (hi << 4));
                    }
                    scales.extend(s.to_le_bytes());
                }
                let dims: Vec<u8> = shape.iter().flat_map(|&d| (d as i64).to_le_bytes()).collect();
                owned.push((format!("{name}{SHAPE_SUFFIX}"), Dtype::I64, vec![shape.len()], dims));
                owned.push((format!("{name}{SCALE_SUFFIX}"), Dtype::F16, vec![groups], scales));
                owned.push((name, Dtype::U8, vec![values.len() / 2], q));
            }
            None => {
                let data: Vec<u8> = values.iter().flat_map(|&x| f16::from_f32(x).to_le_bytes()).collect();
                owned.push((name, Dtype::F16, shape, data));
            }
        }
    }
    let mut views: Vec<(String, TensorView<'_>)> = Vec::with_capacity(owned.len() + kept.len());
    for (name, dtype, shape, data) in &owned {
        views.push((name.clone(), TensorView::new(*dtype, shape.clone(), data).map_err(st_err(what))?));
    }
    views.extend(kept);
    safetensors::serialize(views, Some(metadata)).map_err(st_err(what))
}

/// Whether `bytes` is a buffer [`quantize`] wrote (a quick look at the header only).
pub fn is_quantized(bytes: &[u8]) -> bool {
    SafeTensors::read_metadata(bytes)
        .ok()
        .and_then(|(_, m)| m.metadata().as_ref().map(|m| m.get(FORMAT_KEY).map(String::as_str) == Some(FORMAT)))
        .unwrap_or(false)
}

/// A plain safetensors buffer from one [`quantize`] wrote: quantised tensors widened to `out`
/// (F16 or F32), every other tensor as stored, the quantisation metadata removed. A buffer that
/// is not quantised comes back unchanged.
pub fn widen(bytes: Vec<u8>, out: Dtype, what: &str) -> Result<Vec<u8>> {
    let (_, meta) = SafeTensors::read_metadata(&bytes).map_err(st_err(what))?;
    if meta.metadata().as_ref().and_then(|m| m.get(FORMAT_KEY)).map(String::as_str) != Some(FORMAT) {
        return Ok(bytes);
    }
    if out != Dtype::F16 && out != Dtype::F32 {
        return Err(Error::Tensor {
            what: what.into(),
            tensor: "-".into(),
            message: format!("cannot widen to {out:?}"),
        });
    }
    let st = SafeTensors::deserialize(&bytes).map_err(st_err(what))?;
    let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    let mut kept: Vec<(String, TensorView<'_>)> = Vec::new();
    let mut total = 0usize;
    let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
    names.sort();
    for name in names {
        let of =
            |suffix: &str| name.strip_suffix(suffix).filter(|base| st.tensor(&format!("{base}{SCALE_SUFFIX}")).is_ok());
        if of(SCALE_SUFFIX).is_some() || of(SHAPE_SUFFIX).is_some() {
            continue;
        }
        let view = st.tensor(&name).map_err(st_err(what))?;
        let Ok(scales_view) = st.tensor(&format!("{name}{SCALE_SUFFIX}")) else {
            kept.push((name, view));
            continue;
        };
        let bad = |message: String| Error::Tensor { what: what.into(), tensor: name.clone(), message };
        if scales_view.dtype() != Dtype::F16 {
            return Err(bad(format!("scales stored as {:?}, expected F16", scales_view.dtype())));
        }
        let scales: Vec<f32> =
            scales_view.data().chunks_exact(2).map(|c| f16::from_le_bytes([c[0], c[1]]).to_f32()).collect();
        let (shape, values): (Vec<usize>, Vec<f32>) = match view.dtype() {
            Dtype::I8 => {
                let shape = view.shape().to_vec();
                let rows = shape.first().copied().unwrap_or(0);
                if view.dtype() != Dtype::I8 || shape.len() < 2 || rows == 0 || scales.len() != rows {
                    return Err(bad(format!(
                        "int8 storage {:?} {shape:?} with {} scales does not fit",
                        view.dtype(),
                        scales.len()
                    )));
                }
                let row_len = view.data().len() / rows;
                let v = view
                    .data()
                    .chunks_exact(row_len)
                    .zip(&scales)
                    .flat_map(|(row, &s)| row.iter().map(move |&b| (b as i8) as f32 * s))
                    .collect();
                (shape, v)
            }
            Dtype::U8 => {
                let shape_view =
                    st.tensor(&format!("{name}{SHAPE_SUFFIX}")).map_err(|_| bad("its shape is missing".into()))?;
                if shape_view.dtype() != Dtype::I64 || shape_view.data().len() > 8 * 8 {
                    return Err(bad(format!("shape stored as {:?} {:?}", shape_view.dtype(), shape_view.shape())));
                }
                let dims: Vec<i64> = shape_view
                    .data()
                    .chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")))
                    .collect();
                let shape: Vec<usize> = dims.iter().map(|&d| usize::try_from(d).unwrap_or(usize::MAX)).collect();
                let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
                let group = if scales.is_empty() { 0 } else { n.unwrap_or(0) / scales.len() };
                let fits = n.is_some_and(|n| {
                    group >= 2
                        && group % 2 == 0
                        && n % group == 0
                        && n <= MAX_WIDE_VALUES
                        && view.data().len() * 2 == n
                        && scales.len() * group == n
                });
                if !fits || shape.len() < 2 {
                    return Err(bad(format!(
                        "int4 storage of {} bytes with {} scales does not fit the shape {shape:?} in groups of {group}",
                        view.data().len(),
                        scales.len()
                    )));
                }
                let v = view
                    .data()
                    .chunks_exact(group / 2)
                    .zip(&scales)
                    .flat_map(|(g, &s)| {
                        g.iter()
                            .flat_map(move |&b| [((b & 15) as i32 - 8) as f32 * s, ((b >> 4) as i32 - 8) as f32 * s])
                    })
                    .collect();
                (shape, v)
            }
            other => return Err(bad(format!("stored as {other:?} with scales: neither int8 nor int4"))),
        };
        total = total.saturating_add(values.len());
        if total > MAX_WIDE_VALUES {
            return Err(bad(format!("the widened buffer would hold more than {MAX_WIDE_VALUES} values")));
        }
        let data: Vec<u8> = match out {
            Dtype::F32 => values.iter().flat_map(|x| x.to_le_bytes()).collect(),
            _ => values.iter().flat_map(|&x| f16::from_f32(x).to_le_bytes()).collect(),
        };
        owned.push((name, shape, data));
    }
    let mut views: Vec<(String, TensorView<'_>)> = Vec::with_capacity(owned.len() + kept.len());
    for (name, shape, data) in &owned {
        views.push((name.clone(), TensorView::new(out, shape.clone(), data).map_err(st_err(what))?));
    }
    views.extend(kept);
    safetensors::serialize(views, None).map_err(st_err(what))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn buffer(tensors: &[(&str, Vec<usize>, Vec<f32>)]) -> Vec<u8> {
        let data: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
            .iter()
            .map(|(n, s, v)| (n.to_string(), s.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect()))
            .collect();
        let views: Vec<(String, TensorView<'_>)> =
            data.iter().map(|(n, s, d)| (n.clone(), TensorView::new(Dtype::F32, s.clone(), d).unwrap())).collect();
        safetensors::serialize(views, None).unwrap()
    }

    fn read(bytes: &[u8], name: &str) -> (Dtype, Vec<usize>, Vec<f32>) {
        let st = SafeTensors::deserialize(bytes).unwrap();
        let v = st.tensor(name).unwrap();
        (v.dtype(), v.shape().to_vec(), floats(&v).unwrap())
    }

    fn weights(n: usize, seed: u32) -> Vec<f32> {
        (0..n).map(|i| ((i as u32).wrapping_mul(2654435761).wrapping_add(seed) % 2001) as f32 / 1000.0 - 1.0).collect()
    }

    #[test]
    fn int8_and_int4_widen_within_their_steps() {
        let w8 = weights(6 * 40, 1);
        let w4 = weights(4 * 64, 2);
        let bias = weights(6, 3);
        let src = buffer(&[
            ("a.weight", vec![6, 40], w8.clone()),
            ("b.weight", vec![4, 64], w4.clone()),
            ("a.bias", vec![6], bias.clone()),
        ]);
        let q = quantize(&src, "test", |name, _| match name {
            "a.weight" => Some(Scheme::Int8),
            "b.weight" => Some(Scheme::Int4 { group: 32 }),
            _ => None,
        })
        .unwrap();
        assert!(is_quantized(&q) && !is_quantized(&src));
        assert!(q.len() < src.len() / 2, "{} of {} bytes", q.len(), src.len());
        let wide = widen(q, Dtype::F32, "test").unwrap();
        assert!(!is_quantized(&wide));
        let st = SafeTensors::deserialize(&wide).unwrap();
        assert_eq!(st.len(), 3, "scales or shapes left in the widened buffer");
        for (name, orig, cols, levels) in [("a.weight", &w8, 40, 127.0), ("b.weight", &w4, 32, 7.0 * 0.625)] {
            let (dtype, _, got) = read(&wide, name);
            assert_eq!(dtype, Dtype::F32);
            for (row, (g, o)) in got.chunks(cols).zip(orig.chunks(cols)).enumerate() {
                let max = o.iter().fold(0f32, |m, x| m.max(x.abs()));
                let step = max / levels;
                let worst = g.iter().zip(o).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
                // int8: within half a step; int4: the scale may clip, to at most 0.625 of the largest value.
                let bound = if levels > 100.0 { 0.5 * step * 1.01 } else { max - 7.0 * max / 7.0 * 0.625 + 0.5 * step };
                assert!(worst <= bound + 1e-6, "{name} group {row}: error {worst} against {bound}");
            }
        }
        let (_, shape, b) = read(&wide, "a.bias");
        assert_eq!(shape, vec![6]);
        assert!(b.iter().zip(&bias).all(|(x, y)| (x - y).abs() < 1e-3), "kept tensor changed beyond f16");
    }

    #[test]
    fn a_plain_buffer_comes_back_unchanged() {
        let src = buffer(&[("w", vec![2, 2], vec![1.0, 2.0, 3.0, 4.0])]);
        assert_eq!(widen(src.clone(), Dtype::F16, "plain").unwrap(), src);
    }

    #[test]
    fn hostile_buffers_are_errors() {
        let src = buffer(&[("w", vec![4, 64], weights(256, 5))]);
        let q = quantize(&src, "t", |_, _| Some(Scheme::Int4 { group: 32 })).unwrap();
        assert_eq!(q, quantize(&src, "t", |_, _| Some(Scheme::Int4 { group: 32 })).unwrap(), "not deterministic");
        let st = SafeTensors::deserialize(&q).unwrap();
        let meta = SafeTensors::read_metadata(&q).unwrap().1.metadata().clone();
        // Shapes that lie about the stored values: too many, an odd group, too few, negative.
        for lie in [vec![4i64, 6_400_000_000], vec![4, 63], vec![1, 64], vec![-4, -64], vec![1; 9]] {
            let dims: Vec<u8> = lie.iter().flat_map(|d| d.to_le_bytes()).collect();
            let mut views: Vec<(String, TensorView<'_>)> =
                st.tensors().into_iter().filter(|(n, _)| n != "w.qshape").collect();
            views.push(("w.qshape".into(), TensorView::new(Dtype::I64, vec![lie.len()], &dims).unwrap()));
            let forged = safetensors::serialize(views, meta.clone()).unwrap();
            let e = widen(forged, Dtype::F32, "forged").unwrap_err();
            assert!(e.to_string().contains("tensor w"), "{lie:?}: {e}");
        }
        // The shape removed.
        let views: Vec<(String, TensorView<'_>)> = st.tensors().into_iter().filter(|(n, _)| n != "w.qshape").collect();
        let e = widen(safetensors::serialize(views, meta.clone()).unwrap(), Dtype::F32, "forged").unwrap_err();
        assert!(e.to_string().contains("shape is missing"), "{e}");
        // Cut short, or no safetensors at all: an error, not a panic.
        let mut cut = q.clone();
        cut.truncate(q.len() - 10);
        assert!(widen(cut, Dtype::F32, "cut").is_err());
        assert!(widen(b"not safetensors".to_vec(), Dtype::F32, "junk").is_err());
        assert!(quantize(&src, "t", |_, _| Some(Scheme::Int4 { group: 48 })).is_err());
    }
}
