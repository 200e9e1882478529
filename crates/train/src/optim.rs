//! AdamW with decoupled weight decay and savable moments.
//!
//! The update is candle-nn's `AdamW` (PyTorch semantics, defaults β = 0.9/0.999, ε = 1e-8,
//! weight decay 0.01), re-implemented because candle-nn keeps its moments private, so a
//! checkpoint could not hold them and `--resume` would restart the moments from zero. A test
//! checks that both give the same parameters step by step.

use std::collections::{BTreeMap, HashMap};

use candle_core::{backprop::GradStore, DType, Tensor, Var};

use crate::{Result, TrainError};

/// AdamW hyper-parameters.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamWParams {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    /// Learning-rate multipliers of single variables (checkpoint names; the rest take `lr`):
    /// zero-started condition paths learn faster than the pretrained body (`train
    /// --zero-started-lr-scale`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub lr_scale: BTreeMap<String, f64>,
}

impl Default for AdamWParams {
    /// The official optimiser: lr 1e-4, torch defaults.
    fn default() -> Self {
        AdamWParams { lr: 1e-4, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.01, lr_scale: BTreeMap::new() }
    }
}

struct Slot {
    name: String,
    /// This variable's multiplier of `lr` (1 unless [`AdamWParams::lr_scale`] names it).
    lr_scale: f64,
    var: Var,
    m: Var,
    v: Var,
}

/// AdamW over named variables (names are the checkpoint's tensor names).
pub struct AdamW {
    slots: Vec<Slot>,
    step_t: usize,
    pub params: AdamWParams,
}

impl AdamW {
    /// Optimises every variable of `vars` (sorted by name for a stable order).
    pub fn new(vars: &HashMap<String, Var>, params: AdamWParams) -> Result<Self> {
        let sorted: BTreeMap<&String, &Var> = vars.iter().collect();
        let mut slots = Vec::with_capacity(sorted.len());
        for (name, var) in sorted {
            if var.dtype() != DType::F32 {
                return Err(TrainError::invalid(
                    "optimizer",
                    format!("variable {name} is {:?}, only f32 is trained", var.dtype()),
                ));
            }
            let m = Var::zeros(var.shape(), var.dtype(), var.device())?;
            let v = Var::zeros(var.shape(), var.dtype(), var.device())?;
            let lr_scale = params.lr_scale.get(name.as_str()).copied().unwrap_or(1.0);
            slots.push(Slot { name: name.clone(), lr_scale, var: var.clone(), m, v });
        }
        if let Some(name) = params.lr_scale.keys().find(|n| !vars.contains_key(n.as_str())) {
            return Err(TrainError::invalid("optimizer", format!("lr_scale names {name}, which this model has not")));
        }
        if let Some((name, k)) = params.lr_scale.iter().find(|(_, k)| !(k.is_finite() && **k > 0.0)) {
            return Err(TrainError::invalid("optimizer", format!("lr_scale of {name} is {k}, not a positive number")));
        }
        Ok(AdamW { slots, step_t: 0, params })
    }

    /// Number of updates applied so far (the bias-correction counter).
    pub fn step_count(&self) -> usize {
        self.step_t
    }

    /// Names of the variables that received no gradient in `grads` (a cut graph shows up here).
    pub fn missing_grads(&self, grads: &GradStore) -> Vec<String> {
        self.slots.iter().filter(|s| grads.get(s.var.as_tensor()).is_none()).map(|s| s.name.clone()).collect()
    }

    /// One update from `grads`. Variables without a gradient are left unchanged.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step_t += 1;
        let p = &self.params;
        let t = self.step_t as i32;
        let scale_m = 1.0 / (1.0 - p.beta1.powi(t));
        let scale_v = 1.0 / (1.0 - p.beta2.powi(t));
        for s in &self.slots {
            let Some(g) = grads.get(s.var.as_tensor()) else { continue };
            let m = ((s.m.as_tensor() * p.beta1)? + (g * (1.0 - p.beta1))?)?;
            let v = ((s.v.as_tensor() * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?;
            let m_hat = (&m * scale_m)?;
            let v_hat = (&v * scale_v)?;
            let lr = p.lr * s.lr_scale;
            let decayed = (s.var.as_tensor() * (1.0 - lr * p.weight_decay))?;
            let update = (m_hat / (v_hat.sqrt()? + p.eps)?)?;
            let next = (decayed - (update * lr)?)?;
            s.m.set(&m)?;
            s.v.set(&v)?;
            s.var.set(&next)?;
        }
        Ok(())
    }

    /// The moments as named tensors (`m.NAME`, `v.NAME`) plus the step counter as `step` (one f64).
    pub fn state_tensors(&self) -> Result<BTreeMap<String, Tensor>> {
        let mut out = BTreeMap::new();
        for s in &self.slots {
            out.insert(format!("m.{}", s.name), s.m.as_tensor().clone());
            out.insert(format!("v.{}", s.name), s.v.as_tensor().clone());
        }
        let dev = self.slots.first().map(|s| s.var.device().clone()).unwrap_or(candle_core::Device::Cpu);
        out.insert("step".to_string(), Tensor::new(&[self.step_t as f64], &dev)?);
        Ok(out)
    }

    /// Restores moments and the step counter written by [`AdamW::state_tensors`]; every
    /// variable's moments must be present with its shape.
    pub fn load_state(&mut self, mut tensors: HashMap<String, Tensor>) -> Result<()> {
        let bad = |reason: String| TrainError::invalid("optimizer state", reason);
        let step = tensors.remove("step").ok_or_else(|| bad("no `step` tensor".into()))?;
        let step = step.to_dtype(DType::F64)?.flatten_all()?.to_vec1::<f64>()?;
        let step = *step.first().ok_or_else(|| bad("`step` is empty".into()))?;
        if !(step.is_finite() && step >= 0.0) {
            return Err(bad(format!("`step` = {step}")));
        }
        for s in &self.slots {
            for (key, slot) in [(format!("m.{}", s.name), &s.m), (format!("v.{}", s.name), &s.v)] {
                let t = tensors.remove(&key).ok_or_else(|| bad(format!("tensor `{key}` is missing")))?;
                if t.dims() != slot.dims() || t.dtype() != slot.dtype() {
                    return Err(bad(format!(
                        "tensor `{key}` is {:?} {:?}, expected {:?} {:?}",
                        t.dtype(),
                        t.dims(),
                        slot.dtype(),
                        slot.dims()
                    )));
                }
                // Read on the CPU; the slots live where the model does.
                let t = if t.device().same_device(slot.device()) { t } else { t.to_device(slot.device())? };
                slot.set(&t)?;
            }
        }
        if let Some(extra) = tensors.keys().min() {
            return Err(bad(format!("tensor `{extra}` belongs to no variable of this model")));
        }
        self.step_t = step as usize;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use candle_nn::Optimizer;

    #[test]
    fn matches_candle_nn_adamw() {
        let dev = Device::Cpu;
        let init = Tensor::new(&[[0.5f32, -1.0, 2.0], [0.1, 0.2, -0.3]], &dev).unwrap();
        let a = Var::from_tensor(&init).unwrap();
        let b = Var::from_tensor(&init).unwrap();
        let mut ours =
            AdamW::new(&HashMap::from([("w".to_string(), a.clone())]), AdamWParams { lr: 0.05, ..Default::default() })
                .unwrap();
        let mut theirs = candle_nn::AdamW::new(
            vec![b.clone()],
            candle_nn::ParamsAdamW { lr: 0.05, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.01 },
        )
        .unwrap();
        let x = Tensor::new(&[[1.0f32], [2.0], [-1.0]], &dev).unwrap();
        for _ in 0..20 {
            let la = a.as_tensor().matmul(&x).unwrap().sqr().unwrap().sum_all().unwrap();
            ours.step(&la.backward().unwrap()).unwrap();
            let lb = b.as_tensor().matmul(&x).unwrap().sqr().unwrap().sum_all().unwrap();
            theirs.backward_step(&lb).unwrap();
        }
        let da = a.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let db = b.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_ne!(da, init.flatten_all().unwrap().to_vec1::<f32>().unwrap());
        for (p, q) in da.iter().zip(&db) {
            assert!((p - q).abs() < 1e-6, "{p} vs {q}");
        }
    }

    #[test]
    fn state_round_trip_continues_identically() {
        let dev = Device::Cpu;
        let init = Tensor::new(&[1.0f32, -2.0, 3.0], &dev).unwrap();
        let run = |resume_at: Option<usize>| -> Vec<f32> {
            let w = Var::from_tensor(&init).unwrap();
            let vars = HashMap::from([("w".to_string(), w.clone())]);
            let mut opt = AdamW::new(&vars, AdamWParams { lr: 0.1, ..Default::default() }).unwrap();
            for i in 0..10 {
                if Some(i) == resume_at {
                    let state: HashMap<String, Tensor> = opt.state_tensors().unwrap().into_iter().collect();
                    let w2 = Var::from_tensor(w.as_tensor()).unwrap();
                    let mut opt2 =
                        AdamW::new(&HashMap::from([("w".to_string(), w2.clone())]), opt.params.clone()).unwrap();
                    opt2.load_state(state).unwrap();
                    assert_eq!(opt2.step_count(), i);
                    // Continue with the restored optimiser on the restored variable.
                    for _ in i..10 {
                        let l = w2.as_tensor().sqr().unwrap().sum_all().unwrap();
                        opt2.step(&l.backward().unwrap()).unwrap();
                    }
                    return w2.as_tensor().to_vec1::<f32>().unwrap();
                }
                let l = w.as_tensor().sqr().unwrap().sum_all().unwrap();
                opt.step(&l.backward().unwrap()).unwrap();
            }
            w.as_tensor().to_vec1::<f32>().unwrap()
        };
        assert_eq!(run(None), run(Some(4)));
    }

    #[test]
    fn lr_scale_speeds_up_the_named_variable_only() {
        let dev = Device::Cpu;
        let start = Tensor::new(&[1.0f32, -2.0], &dev).unwrap();
        let (a, b) = (Var::from_tensor(&start).unwrap(), Var::from_tensor(&start).unwrap());
        let vars = HashMap::from([("a".to_string(), a.clone()), ("b".to_string(), b.clone())]);
        let params = AdamWParams {
            lr: 0.01,
            weight_decay: 0.0,
            lr_scale: BTreeMap::from([("b".to_string(), 10.0)]),
            ..Default::default()
        };
        let mut opt = AdamW::new(&vars, params.clone()).unwrap();
        let l = (a.as_tensor().sqr().unwrap().sum_all().unwrap() + b.as_tensor().sqr().unwrap().sum_all().unwrap())
            .unwrap();
        opt.step(&l.backward().unwrap()).unwrap();
        // Adam's first step moves every coordinate by lr against its gradient's sign.
        let moved = |v: &Var| -> Vec<f32> {
            let now = v.as_tensor().to_vec1::<f32>().unwrap();
            now.iter().zip([1.0f32, -2.0]).map(|(n, s)| (n - s).abs()).collect()
        };
        for (da, db) in moved(&a).into_iter().zip(moved(&b)) {
            assert!((da - 0.01).abs() < 1e-5, "{da}");
            assert!((db - 0.1).abs() < 1e-4, "{db}");
        }
        let mut unknown = params.clone();
        unknown.lr_scale.insert("c".into(), 2.0);
        assert!(AdamW::new(&vars, unknown).err().unwrap().to_string().contains("c"));
        let mut negative = params;
        negative.lr_scale.insert("a".into(), -1.0);
        assert!(AdamW::new(&vars, negative).err().unwrap().to_string().contains("positive"));
    }

    #[test]
    fn load_state_rejects_missing_and_extra() {
        let dev = Device::Cpu;
        let w = Var::zeros(3, DType::F32, &dev).unwrap();
        let mut opt = AdamW::new(&HashMap::from([("w".to_string(), w)]), AdamWParams::default()).unwrap();
        let mut st: HashMap<String, Tensor> =
            opt.state_tensors().unwrap().into_iter().map(|(k, v)| (k, v.copy().unwrap())).collect();
        st.remove("v.w");
        let e = opt.load_state(st.clone()).unwrap_err().to_string();
        assert!(e.contains("v.w"), "{e}");
        st.insert("v.w".into(), Tensor::zeros(3, DType::F32, &dev).unwrap());
        st.insert("m.extra".into(), Tensor::zeros(3, DType::F32, &dev).unwrap());
        assert!(opt.load_state(st).unwrap_err().to_string().contains("m.extra"));
    }
}
