//! The `wasm-bindgen` API the page calls (wasm32 only). Motions cross the boundary as flat
//! `Float32Array`s of `frames × 22 × 3` (see [`crate::flat`]); errors as JS `Error`s whose
//! message is the typed error's text.

use wasm_bindgen::prelude::*;

use std::cell::RefCell;
use std::rc::Rc;

use crate::engine::{self, Generation, Inputs, Manifest, Model, Recipe, StudioError, StyleLibrary};
use crate::flat::{from_flat, to_flat};
use crate::gpu_backend::{BackendInfo, GpuEngine, GpuRunError};
use crate::share;
use motion::JointMotion;

fn js(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

#[wasm_bindgen(start)]
pub fn start() {
    console_error_panic_hook::set_once();
}

/// The backend state shared with the futures of `init_gpu` and `run_gpu`.
struct GpuState {
    engine: Option<Rc<GpuEngine>>,
    info: BackendInfo,
    /// The f16 weights kept from `load` until `init_gpu` uploads them.
    weights: Option<Vec<u8>>,
    /// A generation finished on the GPU (or handed back on fallback): (generation id, state).
    finished: Option<(u64, Generation)>,
}

/// The studio session: the model, the text encoder, the backend and the generation in progress.
#[wasm_bindgen]
pub struct Studio {
    manifest: Manifest,
    model: Option<Rc<Model>>,
    encoder: Option<text::TextEncoder>,
    gen: Option<Generation>,
    gen_id: u64,
    gpu: Rc<RefCell<GpuState>>,
    /// The style encoder and centroids (models that have them; see `load_style`).
    style: Option<StyleLibrary>,
    /// The style clip: its file name and style embedding (`set_style_clip`).
    style_clip: Option<(String, Vec<f32>)>,
    /// The last finished generation's note (`generation::Finished::note`), or "".
    note: String,
}

#[wasm_bindgen]
impl Studio {
    /// Parses `manifest.json`.
    #[wasm_bindgen(constructor)]
    pub fn new(manifest_json: &[u8]) -> Result<Studio, JsError> {
        let gpu =
            GpuState { engine: None, info: BackendInfo::cpu("WebGPU not tried yet"), weights: None, finished: None };
        let manifest = Manifest::from_json(manifest_json).map_err(js)?;
        manifest.require_text_encoder().map_err(js)?;
        Ok(Studio {
            manifest,
            model: None,
            encoder: None,
            gen: None,
            gen_id: 0,
            gpu: Rc::new(RefCell::new(gpu)),
            style: None,
            style_clip: None,
            note: String::new(),
        })
    }

    /// The files to fetch: JSON `[{name, bytes, sha256}]`.
    pub fn files(&self) -> String {
        serde_json::to_string(&self.manifest.files).expect("serialises")
    }

    /// The manifest's model description (name, config, trained, origin) as JSON.
    pub fn describe(&self) -> String {
        serde_json::json!({ "name": self.manifest.name, "config": self.manifest.config, "trained": self.manifest.trained, "origin": self.manifest.origin, "bytes": self.manifest.total_bytes(), "text_following": self.manifest.text_following }).to_string()
    }

    /// Loads the model from the fetched files (each checked against the manifest's sha256).
    pub fn load(
        &mut self,
        mft: &[u8],
        stats: &[u8],
        instructions: &[u8],
        minilm: Vec<u8>,
        tokenizer: &[u8],
        minilm_config: &[u8],
    ) -> Result<(), JsError> {
        let m = &self.manifest;
        m.verify(engine::MINILM_WEIGHTS, &minilm).map_err(js)?;
        m.verify(engine::MINILM_TOKENIZER, tokenizer).map_err(js)?;
        m.verify(engine::MINILM_CONFIG, minilm_config).map_err(js)?;
        self.model = Some(Rc::new(Model::from_web_files(m, mft, stats, instructions).map_err(js)?));
        self.encoder = Some(text::TextEncoder::from_bytes(minilm, tokenizer, minilm_config).map_err(js)?);
        self.gpu.borrow_mut().weights = Some(mft.to_vec());
        Ok(())
    }

    /// Whether the model directory has a style encoder (the style tasks need one).
    pub fn has_style_encoder(&self) -> bool {
        self.manifest.has_style_encoder()
    }

    /// Loads the style encoder and centroids (`style_encoder.json`, `style_encoder.safetensors`,
    /// `style_centroids.safetensors` or empty when the manifest lists none), each checked
    /// against the manifest. Returns the style labels as a JSON array. A model without a
    /// style encoder fails with the reason the style tasks are not available.
    pub fn load_style(&mut self, config_json: &[u8], weights: &[u8], centroids: &[u8]) -> Result<String, JsError> {
        let c = if centroids.is_empty() { None } else { Some(centroids) };
        let lib = StyleLibrary::from_files(&self.manifest, config_json, weights, c).map_err(js)?;
        let labels = serde_json::to_string(&lib.labels()).expect("serialises");
        self.style = Some(lib);
        Ok(labels)
    }

    /// Why the style tasks cannot run (empty when they can).
    pub fn style_unavailable(&self) -> String {
        match &self.style {
            Some(_) => String::new(),
            None => StudioError::NoStyleEncoder { model: self.manifest.name.clone() }.to_string(),
        }
    }

    /// Makes a motion (flat joint positions, 20 fps; e.g. a dropped BVH) the style clip of the
    /// style tasks, under its file name (the recipe's `style_clip`).
    pub fn set_style_clip(&mut self, flat: &[f32], name: &str) -> Result<(), JsError> {
        let lib = self.style.as_ref().ok_or_else(|| js(self.style_unavailable()))?;
        let poses = from_flat(flat).map_err(js)?;
        let e = lib.clip_embedding(&poses).map_err(js)?;
        self.style_clip = Some((name.chars().take(200).collect(), e));
        Ok(())
    }

    /// Tries the GPU backend (after `load`): a WebGPU adapter with the limits the kernels need,
    /// and the weights uploaded. Resolves to the backend JSON (see [`Studio::backend`]); on any
    /// failure the CPU path stays in use and the JSON's `reason` says why. A software adapter
    /// (SwiftShader, no GPU) is refused unless `allow_software` (it is ~30x slower than the
    /// CPU path; for tests).
    pub fn init_gpu(&self, allow_software: bool) -> js_sys::Promise {
        let state = self.gpu.clone();
        let config = self.manifest.config.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            let weights = state.borrow_mut().weights.take();
            let info = match weights {
                None => BackendInfo::cpu("the model is not loaded yet"),
                Some(w) => match GpuEngine::open(&config, &w, gpu::BackendChoice::Auto, allow_software).await {
                    Ok(e) => {
                        let info = e.info().clone();
                        state.borrow_mut().engine = Some(Rc::new(e));
                        info
                    }
                    Err(reason) => BackendInfo::cpu(reason),
                },
            };
            let json = info.to_json();
            state.borrow_mut().info = info;
            Ok(JsValue::from_str(&json))
        })
    }

    /// The backend in use as JSON `{kind, name, reason}`: kind `"webgpu"` with the adapter's
    /// name, or `"cpu"` with name `"CPU (candle)"` and the reason the GPU is not used.
    pub fn backend(&self) -> String {
        self.gpu.borrow().info.to_json()
    }

    /// Runs the generation begun with `begin` on the GPU, all steps queued at once;
    /// `on_step(done, total)` is called as steps complete (return `false` to cancel). Resolves
    /// to `"done"` (then call `finish`), `"cancelled"`, or `"fallback"`: the GPU failed (the
    /// reason is in `backend()`), the CPU path is used from now on, and the generation is
    /// ready for `step()`.
    pub fn run_gpu(&mut self, on_step: js_sys::Function) -> Result<js_sys::Promise, JsError> {
        let engine =
            self.gpu.borrow().engine.clone().ok_or_else(|| js("the GPU backend is not in use (see backend())"))?;
        let model = self.model.clone().ok_or_else(|| js("the model is not loaded"))?;
        let mut gen = self.gen.take().ok_or_else(|| js("no generation in progress"))?;
        let state = self.gpu.clone();
        let id = self.gen_id;
        Ok(wasm_bindgen_futures::future_to_promise(async move {
            let mut cb = |a: usize, b: usize| {
                let r = on_step.call2(&JsValue::NULL, &JsValue::from(a as u32), &JsValue::from(b as u32));
                // Only an explicit `false` cancels (a callback returning nothing continues).
                !matches!(r, Ok(v) if v.as_bool() == Some(false))
            };
            let outcome = engine.run(&model, &mut gen, &mut cb).await;
            let mut st = state.borrow_mut();
            let status = match outcome {
                Ok(()) => "done",
                Err(GpuRunError::Cancelled { .. }) => "cancelled",
                Err(GpuRunError::Failed(reason)) => {
                    st.engine = None;
                    st.info = BackendInfo::cpu(format!("{} failed: {reason}", st.info.name));
                    "fallback"
                }
            };
            if status != "cancelled" {
                st.finished = Some((id, gen));
            }
            Ok(JsValue::from_str(status))
        }))
    }

    /// Starts a generation from a recipe (JSON, see [`Recipe`]); `source` is the current motion
    /// (flat) or empty. Encodes the text when the task has one.
    pub fn begin(&mut self, recipe_json: &str, source: &[f32]) -> Result<(), JsError> {
        let model = self.model.as_ref().ok_or_else(|| js("the model is not loaded yet"))?;
        let recipe: Recipe = serde_json::from_str(recipe_json).map_err(|e| js(format!("recipe: {e}")))?;
        let mut inputs = Inputs::default();
        if !source.is_empty() {
            inputs.source = Some(from_flat(source).map_err(js)?);
        }
        let encode = |text: &str| -> Result<(Vec<f32>, usize), JsError> {
            let enc = self.encoder.as_ref().ok_or_else(|| js("the text encoder is not loaded"))?;
            let e = enc.encode(text).map_err(js)?;
            Ok((e.tokens.flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(js)?, e.ids.len()))
        };
        if !recipe.text.trim().is_empty() && recipe.task.contains("text") {
            inputs.text_tokens = Some(encode(&recipe.text)?);
        }
        if recipe.needs_walk_text() {
            inputs.path_text_tokens = Some(encode(engine::PATH_WALK_TEXT)?);
        }
        let clip = self.style_clip.as_ref().filter(|(n, _)| *n == recipe.style_clip).map(|(_, e)| e.as_slice());
        inputs.style = StyleLibrary::resolve(self.style.as_ref(), &self.manifest.name, &recipe, clip).map_err(js)?;
        self.gen = Some(engine::start(model, &recipe, &inputs).map_err(js)?);
        self.gen_id += 1;
        self.gpu.borrow_mut().finished = None;
        Ok(())
    }

    /// One Euler step on the CPU; true when done.
    pub fn step(&mut self) -> Result<bool, JsError> {
        self.reclaim_gpu_generation();
        let model = self.model.as_ref().ok_or_else(|| js("the model is not loaded"))?;
        let g = self.gen.as_mut().ok_or_else(|| js("no generation in progress"))?;
        g.step(model).map_err(js)
    }

    /// `[done, total]` steps of the generation in progress.
    pub fn progress(&mut self) -> Vec<u32> {
        self.reclaim_gpu_generation();
        self.gen
            .as_ref()
            .map(|g| {
                let (a, b) = g.progress();
                vec![a as u32, b as u32]
            })
            .unwrap_or_default()
    }

    /// Drops the generation in progress.
    pub fn cancel(&mut self) {
        self.gen = None;
        self.gpu.borrow_mut().finished = None;
    }

    /// The finished motion (flat joint positions).
    pub fn finish(&mut self) -> Result<Vec<f32>, JsError> {
        self.reclaim_gpu_generation();
        let model = self.model.as_ref().ok_or_else(|| js("the model is not loaded"))?;
        let g = self.gen.take().ok_or_else(|| js("no generation in progress"))?;
        let shown = g.finish_shown(model).map_err(js)?;
        self.note = shown.note.unwrap_or_default();
        Ok(to_flat(&shown.motion))
    }

    /// What the user should know about the last finished generation (how its path was
    /// followed), or "".
    pub fn note(&self) -> String {
        self.note.clone()
    }
}

impl Studio {
    /// Takes back the generation a GPU run finished (or handed back on fallback).
    fn reclaim_gpu_generation(&mut self) {
        let done = self.gpu.borrow_mut().finished.take();
        if let Some((id, g)) = done {
            if id == self.gen_id && self.gen.is_none() {
                self.gen = Some(g);
            }
        }
    }
}

/// A BVH file's text → flat 22-joint positions at 20 fps.
#[wasm_bindgen]
pub fn import_bvh(text: &str) -> Result<Vec<f32>, JsError> {
    let m = motion::io::bvh::import_bvh(text).map_err(js)?;
    Ok(to_flat(&m))
}

/// Flat positions → the same poses in the model's canonical frame (retargeted onto its
/// skeleton, first pelvis above the origin, facing +Z): the poses in-betweening pins when its
/// keyframes come from a library clip (`Recipe::keyframe_clip`).
#[wasm_bindgen]
pub fn canonical_motion(flat: &[f32]) -> Result<Vec<f32>, JsError> {
    let poses = from_flat(flat).map_err(js)?;
    let (_, g) = motion::features::process(&poses, motion::features::ExtractMode::Hml3d).map_err(js)?;
    Ok(to_flat(&JointMotion::new(motion::FPS, g)))
}

/// Flat positions → BVH text (animatable 22-joint rig).
#[wasm_bindgen]
pub fn export_bvh(flat: &[f32]) -> Result<String, JsError> {
    Ok(motion::io::bvh_export::export_bvh(&JointMotion::new(motion::FPS, from_flat(flat).map_err(js)?)))
}

/// Flat positions → binary glTF 2.0 (.glb): the 22 joints as a skin, the motion's fitted
/// rotations and pelvis track as an animation at `fps` (20, 30 or 60), a skinned mannequin.
#[wasm_bindgen]
pub fn export_glb(flat: &[f32], fps: u32) -> Result<Vec<u8>, JsError> {
    let m = JointMotion::new(motion::FPS, from_flat(flat).map_err(js)?);
    motion::io::gltf::export_glb(&m, &motion::io::gltf::GlbOptions { fps: Some(fps) }).map_err(js)
}

/// Flat positions written on the skeleton of an imported BVH file (`rig_text`): its joint names,
/// hierarchy, offsets, channels, unit and up axis, at the rig file's own frame rate. The report
/// (`{driven, kept, reference_frame, root_scale, fps, frames, warnings}`) says what was driven.
#[wasm_bindgen]
pub fn export_on_rig(flat: &[f32], rig_text: &str) -> Result<RigExport, JsError> {
    let m = JointMotion::new(motion::FPS, from_flat(flat).map_err(js)?);
    let rig = motion::io::bvh::parse_bvh(rig_text).map_err(js)?;
    let out = motion::io::bvh_rig::export_on_rig(&m, &rig, &Default::default()).map_err(js)?;
    let report =
        serde::Serialize::serialize(&out.report, &serde_wasm_bindgen::Serializer::json_compatible()).map_err(js)?;
    Ok(RigExport { text: out.text, report })
}

/// A motion written on a user's rig: the BVH text and what the export did.
#[wasm_bindgen]
pub struct RigExport {
    text: String,
    report: JsValue,
}

#[wasm_bindgen]
impl RigExport {
    pub fn text(&self) -> String {
        self.text.clone()
    }
    pub fn report(&self) -> JsValue {
        self.report.clone()
    }
}

/// Flat positions → motion JSON.
#[wasm_bindgen]
pub fn export_json(flat: &[f32]) -> Result<String, JsError> {
    Ok(motion::io::json::export_json(&JointMotion::new(motion::FPS, from_flat(flat).map_err(js)?)))
}

/// Flat positions + recipe JSON → URL fragment (without `#`).
#[wasm_bindgen]
pub fn share_encode(flat: &[f32], recipe: &str) -> Result<String, JsError> {
    share::encode(&JointMotion::new(motion::FPS, from_flat(flat).map_err(js)?), recipe).map_err(js)
}

/// A decoded share link.
#[wasm_bindgen]
pub struct SharedMotion {
    motion: Vec<f32>,
    recipe: String,
}

#[wasm_bindgen]
impl SharedMotion {
    pub fn motion(&self) -> Vec<f32> {
        self.motion.clone()
    }
    pub fn recipe(&self) -> String {
        self.recipe.clone()
    }
}

/// The tables the page reads instead of keeping copies (`engine::PageTables` as JSON): joints,
/// limb chains, frame rate, tasks, path joints, camera defaults.
#[wasm_bindgen]
pub fn page_tables() -> String {
    serde_json::to_string(&engine::page_tables()).expect("the tables serialise")
}

/// URL fragment → motion and recipe, or an error saying what is wrong with the link.
#[wasm_bindgen]
pub fn share_decode(fragment: &str) -> Result<SharedMotion, JsError> {
    let s = share::decode(fragment).map_err(|e| js(StudioError::from(e)))?;
    Ok(SharedMotion { motion: to_flat(&s.motion), recipe: s.recipe })
}

/// An imported BVH: the motion (flat, 20 fps) and its mapping report.
#[wasm_bindgen]
pub struct ImportedBvh {
    motion: Vec<f32>,
    report: JsValue,
}

#[wasm_bindgen]
impl ImportedBvh {
    pub fn motion(&self) -> Vec<f32> {
        self.motion.clone()
    }
    /// `{file, joints, channels_per_frame, frames, frame_time_s, fps, duration_s,
    /// output_frames_20fps, mapping: {joints: [{joint, source, decided}], unit, up_axis, ...,
    /// warnings}, text}`.
    pub fn report(&self) -> JsValue {
        self.report.clone()
    }
}

/// A BVH file's text → the motion and the mapping report (source joint → our joint or
/// "interpolated", unit, up axis, frame time, frames, duration, warnings). A file that is not a
/// humanoid fails with the motion core's error naming what could not be found.
#[wasm_bindgen]
pub fn import_bvh_report(text: &str, file_name: &str) -> Result<ImportedBvh, JsError> {
    let bvh = motion::io::bvh::parse_bvh(text).map_err(js)?;
    let (m, map) = motion::io::bvh::bvh_to_motion(&bvh).map_err(js)?;
    let report = motion::io::report::ImportReport::new(file_name, &bvh, &m, map.report());
    // The page reads the fields and shows `text`, the table `motionlab inspect` prints.
    let mut value = serde_json::to_value(&report).map_err(js)?;
    value["text"] = serde_json::Value::String(report.to_string());
    let report = serde::Serialize::serialize(&value, &serde_wasm_bindgen::Serializer::json_compatible()).map_err(js)?;
    // What the page shows, edits and exports is the motion on one rigid skeleton (the report
    // says how far that moved it from the file's joints).
    Ok(ImportedBvh { motion: to_flat(&motion::rigid::fit_rigid(&m).motion), report })
}
