//! Does a checkpoint use its conditions? Flow loss (σ-floor 0.2 weighting) on a validation batch
//! of a hinted task with the true hint, with the hint of another item (rolled by one) and with
//! no hint; and of the masked-reconstruction and text tasks with and without their source / text.
//! All items share one flow time σ (`SIGMA`, default 0.9): near σ = 1 the conditions carry most
//! of the information, so a model that uses them has a clearly lower loss with them.
//!
//! `SIGMA=0.6 cargo run --release -p train --example hint_probe -- DATA_DIR CHECKPOINT_DIR`
use candle_core::{Device, Tensor};
use data::dataset::PreparedSet;
use data::task::Task;
use mft::{flow_loss_with_weighted, LossWeight};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use train::batch::Batcher;
use train::set::TrainSet;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let data = std::path::Path::new(&args[1]);
    let ckpt = std::path::Path::new(&args[2]);
    let dev = Device::Cpu;
    let prepared = PreparedSet::open(data)?;
    let p = TrainSet::from_prepared(&prepared)?;
    let texts = text::cache::EmbeddingCache::load(&data.join("text_cache.safetensors"))?;
    let loaded = mft::checkpoint::load(ckpt, &dev)?;
    let batcher = Batcher::with_selection(&p.set, &texts, &dev, &p.val)?;
    for task in [Task::Trajectory, Task::Inbetween, Task::MaskedReconstruction, Task::Text] {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let b = 32;
        let batch = batcher.batch(task, b, &mut rng)?;
        let (bb, t, c) = batch.x0.dims3()?;
        let sig: f32 = std::env::var("SIGMA").ok().and_then(|s| s.parse().ok()).unwrap_or(0.9);
        let sigma = Tensor::from_vec(vec![sig; bb], bb, &dev)?;
        let eps = Tensor::randn(0f32, 1f32, (bb, t, c), &dev)?;
        let w = LossWeight::SigmaFloor(0.2);
        let l_true = flow_loss_with_weighted(&loaded.model, &batch, &sigma, &eps, w)?.to_scalar::<f32>()?;
        let mut line = format!("{task:>24}: true {l_true:.4}");
        if let Some((h, m)) = &batch.hint {
            let rolled = Tensor::cat(&[&h.narrow(0, 1, bb - 1)?, &h.narrow(0, 0, 1)?], 0)?;
            let mut b2 = batch.clone();
            b2.hint = Some((rolled, m.clone()));
            let l_roll = flow_loss_with_weighted(&loaded.model, &b2, &sigma, &eps, w)?.to_scalar::<f32>()?;
            let mut b3 = batch.clone();
            b3.hint = None;
            let l_none = flow_loss_with_weighted(&loaded.model, &b3, &sigma, &eps, w)?.to_scalar::<f32>()?;
            let hv = h.abs()?.sum_all()?.to_scalar::<f32>()?;
            let mv = m.sum_all()?.to_scalar::<f32>()?;
            line += &format!(" | rolled hint {l_roll:.4} | no hint {l_none:.4} | sum|h| {hv:.1} valid frames {mv}");
        }
        if let Some((s, m)) = &batch.source {
            let mut b3 = batch.clone();
            b3.source = None;
            let l_none = flow_loss_with_weighted(&loaded.model, &b3, &sigma, &eps, w)?.to_scalar::<f32>()?;
            line += &format!(
                " | no source {l_none:.4} (src frames {})",
                m.sum_all()?.to_scalar::<f32>()? / s.dim(0)? as f32
            );
        }
        if batch.text.is_some() {
            let mut b3 = batch.clone();
            b3.text = None;
            let l_none = flow_loss_with_weighted(&loaded.model, &b3, &sigma, &eps, w)?.to_scalar::<f32>()?;
            line += &format!(" | no text {l_none:.4}");
        }
        println!("{line}");
    }
    Ok(())
}
