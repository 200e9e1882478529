//! `export-web`: write a web model directory; `studio`: build the wasm app, make sure a model is
//! exported, and serve the static page on 127.0.0.1.

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use studio::export::{export_web, ExportOptions, WeightsSource};

/// The wasm-bindgen version the studio crate pins (must equal the CLI's).
const WASM_BINDGEN: &str = "0.2.130";

#[derive(Args)]
pub struct ExportWebArgs {
    /// Checkpoint directory written by `motionlab train` (config.json, model.safetensors, stats, instructions).
    #[arg(long, conflicts_with = "random")]
    pub checkpoint: Option<PathBuf>,
    /// Export a randomly initialised model of this config (mft-tiny, mft-s, mft-l) instead.
    #[arg(long)]
    pub random: Option<String>,
    /// Seed of the random initialisation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Installed text encoder [default: $MOTIONLAB_TEXT_ENCODER, else <workspace>/.cache/minilm].
    #[arg(long)]
    pub minilm: Option<PathBuf>,
    /// BVH files for normalisation statistics when the checkpoint has none
    /// [default: the first 8 clips of shared/bandai-namco/dataset-1].
    #[arg(long)]
    pub stats_bvh: Vec<PathBuf>,
    /// Output directory, e.g. web/models/default.
    #[arg(short, long)]
    pub output: PathBuf,
}

#[derive(Args)]
pub struct NotesArgs {
    /// Web model directory whose manifest.json gets the notes, e.g. web/models/default.
    #[arg(long)]
    pub model: PathBuf,
    /// `motionlab eval`'s results.json for this model, with the `following` section.
    #[arg(long)]
    pub results: PathBuf,
}

/// `motionlab notes`: writes what an evaluation measured of a web model's text following into
/// its manifest (the page shows it next to the text box). The results must be of this model's
/// weights (their sha256 is checked).
pub fn notes(a: NotesArgs) -> Result<()> {
    let path = a.model.join(generation::bundle::MANIFEST_FILE);
    let mut m = generation::Manifest::from_json(&std::fs::read(&path).with_context(|| path.display().to_string())?)
        .with_context(|| path.display().to_string())?;
    let report: eval::bench::Report =
        serde_json::from_slice(&std::fs::read(&a.results).with_context(|| a.results.display().to_string())?)
            .with_context(|| format!("{}: not a results.json of `motionlab eval`", a.results.display()))?;
    let weights = m.file(m.weights_file()).map(|f| f.sha256.clone()).unwrap_or_default();
    if report.checkpoint_sha256 != weights {
        bail!(
            "{} measured weights with sha256 {}, but {} holds {}: evaluate this model (`motionlab eval --checkpoint {} --sections following`)",
            a.results.display(),
            report.checkpoint_sha256,
            a.model.display(),
            weights,
            a.model.display()
        );
    }
    let command = format!(
        "motionlab eval --sections following ({}, evaluator sha256 {}…)",
        report.date,
        &report.evaluator_sha256[..report.evaluator_sha256.len().min(8)]
    );
    let Some(t) = eval::following::text_following(&report.sections, &command) else {
        bail!("{} has no per-content text following: run eval with --sections following", a.results.display());
    };
    println!("follows well: {}", t.well.join(", "));
    println!("follows poorly: {}", t.poorly.join(", "));
    m.text_following = Some(t);
    std::fs::write(&path, serde_json::to_string_pretty(&m)?).with_context(|| path.display().to_string())?;
    println!("-> {}", path.display());
    Ok(())
}

pub fn workspace_root() -> PathBuf {
    let cwd = std::env::current_dir().unwrap_or_default();
    if cwd.join("index.html").is_file() && cwd.join("crates/studio").is_dir() {
        return cwd;
    }
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).canonicalize().unwrap_or(cwd)
}

fn default_stats_bvh() -> Vec<PathBuf> {
    let shared =
        std::env::var_os("MOTIONLAB_SHARED").map(PathBuf::from).unwrap_or_else(|| workspace_root().join("../shared"));
    let dir = shared.join("data/bandai-namco/dataset-1/data");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|r| {
            r.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "bvh")).collect()
        })
        .unwrap_or_default();
    v.sort();
    v.truncate(8);
    v
}

pub fn export(a: ExportWebArgs) -> Result<()> {
    let weights = match (a.checkpoint, a.random) {
        (Some(c), None) => WeightsSource::Checkpoint(c),
        (None, Some(cfg)) => WeightsSource::Random { config: cfg, seed: a.seed },
        _ => bail!("give --checkpoint DIR or --random CONFIG"),
    };
    let stats_bvh = if a.stats_bvh.is_empty() { default_stats_bvh() } else { a.stats_bvh };
    let t0 = Instant::now();
    let m = export_web(&ExportOptions {
        weights,
        minilm: a.minilm.unwrap_or_else(text::weights::default_dir),
        stats_bvh,
        out: a.output.clone(),
    })?;
    println!(
        "wrote {} ({} files, {} bytes, {:.1} s; origin {}{})",
        a.output.display(),
        m.files.len(),
        m.total_bytes(),
        t0.elapsed().as_secs_f64(),
        m.origin,
        if m.trained { "" } else { ", untrained" }
    );
    for f in &m.files {
        println!("  {:<32} {:>10} bytes  sha256 {}", f.name, f.bytes, f.sha256);
    }
    Ok(())
}

#[derive(Args)]
pub struct StudioArgs {
    /// Port on 127.0.0.1.
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// Model directory name under web/models/ that the page loads by default.
    #[arg(long, default_value = "default")]
    pub model: String,
    /// Checkpoint to export when web/models/<model> does not exist
    /// [default: runs/default if it holds a checkpoint, else a randomly initialised mft-s].
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Skip building the wasm app (use the web/pkg/ already there).
    #[arg(long)]
    pub no_build: bool,
    /// Build and export, then exit without serving.
    #[arg(long)]
    pub no_serve: bool,
}

fn run(cmd: &mut Command, what: &str) -> Result<()> {
    let st = cmd.status().with_context(|| format!("running {what}"))?;
    if !st.success() {
        bail!("{what} failed ({st})");
    }
    Ok(())
}

fn wasm_bindgen_version() -> Option<String> {
    let out = Command::new("wasm-bindgen").arg("--version").output().ok()?;
    Some(String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Builds crates/studio for wasm32 and runs wasm-bindgen into web/pkg/.
pub fn build_wasm(root: &Path) -> Result<()> {
    let targets = Command::new("rustup").args(["target", "list", "--installed"]).output();
    if let Ok(o) = targets {
        if !String::from_utf8_lossy(&o.stdout).contains("wasm32-unknown-unknown") {
            eprintln!("installing the wasm32-unknown-unknown target (rustup target add)…");
            run(Command::new("rustup").args(["target", "add", "wasm32-unknown-unknown"]), "rustup target add")?;
        }
    }
    if !wasm_bindgen_version().is_some_and(|v| v.ends_with(WASM_BINDGEN)) {
        eprintln!("installing wasm-bindgen-cli {WASM_BINDGEN} (cargo install, about 7 minutes on 2 cores)…");
        run(
            Command::new("cargo").args(["install", "wasm-bindgen-cli", "--version", WASM_BINDGEN]),
            "cargo install wasm-bindgen-cli",
        )?;
    }
    eprintln!("building the studio for wasm32 (release)…");
    let t0 = Instant::now();
    run(
        Command::new("cargo").current_dir(root).args([
            "build",
            "-p",
            "studio",
            "--release",
            "--target",
            "wasm32-unknown-unknown",
        ]),
        "cargo build -p studio --target wasm32-unknown-unknown",
    )?;
    let target = std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| root.join("target"));
    let wasm = target.join("wasm32-unknown-unknown/release/studio.wasm");
    // web/pkg/ is rebuilt only when cargo's module changed: the stamp holds the sha256 of the module
    // web/pkg/ was made from (and whether wasm-opt ran), so a later start skips wasm-bindgen and
    // the minutes of wasm-opt.
    let out = root.join("web/pkg/studio_bg.wasm");
    let stamp = root.join("web/pkg/.built-from");
    let input =
        studio::engine::sha256_hex(&std::fs::read(&wasm).with_context(|| format!("reading {}", wasm.display()))?);
    let opt_off = std::env::var("MOTIONLAB_WASM_OPT").is_ok_and(|v| v == "off");
    let want = format!("{input} {}\n", if opt_off { "unoptimised" } else { "wasm-opt" });
    if out.is_file() && std::fs::read_to_string(&stamp).is_ok_and(|s| s == want) {
        eprintln!("web/pkg/ is up to date with the studio module ({:.0} s)", t0.elapsed().as_secs_f64());
        return Ok(());
    }
    let _ = std::fs::remove_file(&stamp);
    run(
        Command::new("wasm-bindgen").args(["--target", "web", "--out-dir"]).arg(root.join("web/pkg")).arg(&wasm),
        "wasm-bindgen",
    )?;
    let size = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
    eprintln!("web/pkg/studio_bg.wasm: {size} bytes ({:.0} s)", t0.elapsed().as_secs_f64());
    if opt_off {
        eprintln!("skipping wasm-opt (MOTIONLAB_WASM_OPT=off): the module is served as wasm-bindgen wrote it");
    } else if !optimise_wasm(root, &out)? {
        // No wasm-opt here: no stamp, so a start after installing one optimises.
        return Ok(());
    }
    std::fs::write(&stamp, want).with_context(|| format!("writing {}", stamp.display()))
}

/// The oldest binaryen whose output of wasm-bindgen 0.2.130 modules loads (108 breaks them).
const WASM_OPT_MIN_VERSION: u32 = 116;

/// A usable `wasm-opt`: $MOTIONLAB_WASM_OPT (a path; `off` skips the step), npm's binaryen under tests/browser or the root, then PATH.
fn find_wasm_opt(root: &Path) -> std::result::Result<(PathBuf, u32), String> {
    let mut candidates: Vec<PathBuf> = std::env::var_os("MOTIONLAB_WASM_OPT").map(PathBuf::from).into_iter().collect();
    candidates.push(root.join("tests/browser/node_modules/.bin/wasm-opt"));
    candidates.push(root.join("node_modules/.bin/wasm-opt"));
    candidates.push(PathBuf::from("wasm-opt"));
    let mut seen = Vec::new();
    for c in candidates {
        let Ok(o) = Command::new(&c).arg("--version").output() else { continue };
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        // "wasm-opt version 132 (version_132)"
        let v = text.split_whitespace().skip_while(|w| *w != "version").nth(1).and_then(|w| w.parse::<u32>().ok());
        match v {
            Some(v) if v >= WASM_OPT_MIN_VERSION => return Ok((c, v)),
            Some(v) => seen.push(format!("{} is version {v}, older than {WASM_OPT_MIN_VERSION}", c.display())),
            None => seen.push(format!("{} printed no version", c.display())),
        }
    }
    Err(if seen.is_empty() { "no wasm-opt found".into() } else { seen.join("; ") })
}

/// Shrinks the wasm with binaryen's `wasm-opt -Oz` when a recent one is installed
/// (`npm install` in tests/browser brings binaryen 132); otherwise says how to get one and
/// leaves the module as wasm-bindgen wrote it. Returns whether it ran.
fn optimise_wasm(root: &Path, wasm: &Path) -> Result<bool> {
    let (tool, version) = match find_wasm_opt(root) {
        Ok(t) => t,
        Err(why) => {
            eprintln!("skipping wasm-opt ({why}); for a smaller download: (cd tests/browser && npm ci), or set MOTIONLAB_WASM_OPT");
            return Ok(false);
        }
    };
    let before = std::fs::metadata(wasm).map(|m| m.len()).unwrap_or(0);
    let tmp = wasm.with_extension("opt.wasm");
    eprintln!("wasm-opt {version} -Oz ({})…", tool.display());
    let t0 = Instant::now();
    run(
        Command::new(&tool)
            .arg("-Oz")
            .args([
                "--enable-bulk-memory",
                "--enable-nontrapping-float-to-int",
                "--enable-sign-ext",
                "--enable-mutable-globals",
                "--enable-reference-types",
                "--enable-multivalue",
            ])
            .arg(wasm)
            .arg("-o")
            .arg(&tmp),
        "wasm-opt",
    )?;
    std::fs::rename(&tmp, wasm).with_context(|| format!("replacing {}", wasm.display()))?;
    let after = std::fs::metadata(wasm).map(|m| m.len()).unwrap_or(0);
    eprintln!("web/pkg/studio_bg.wasm: {before} -> {after} bytes after wasm-opt ({:.0} s)", t0.elapsed().as_secs_f64());
    Ok(true)
}

pub fn studio(a: StudioArgs) -> Result<()> {
    let root = workspace_root();
    if !a.model.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) || a.model.contains("..") {
        bail!("model name {:?}: use letters, digits, '-', '_' and '.'", a.model);
    }
    if !a.no_build {
        build_wasm(&root)?;
    } else if !root.join("web/pkg/studio.js").is_file() {
        bail!("web/pkg/studio.js is missing: run without --no-build first");
    }
    let model_dir = root.join("web/models").join(&a.model);
    if model_dir.join(generation::bundle::MANIFEST_FILE).is_file() {
        complete_text_encoder(&model_dir)?;
    }
    if !model_dir.join(generation::bundle::MANIFEST_FILE).is_file() {
        let default_ckpt = root.join("runs/default");
        let ckpt = a.checkpoint.clone().or_else(|| default_ckpt.join("config.json").is_file().then_some(default_ckpt));
        let (weights, what) = match ckpt {
            Some(c) => (WeightsSource::Checkpoint(c.clone()), format!("checkpoint {}", c.display())),
            None => (
                WeightsSource::Random { config: "mft-s".into(), seed: 0 },
                "a randomly initialised mft-s (no trained checkpoint found; motions will be noise)".into(),
            ),
        };
        eprintln!("exporting {what} to {}…", model_dir.display());
        let minilm = text::weights::default_dir();
        if !minilm.join(text::weights::MODEL_F16).is_file() {
            bail!("the text encoder is not installed in {}: run `motionlab text-encoder` first", minilm.display());
        }
        export_web(&ExportOptions { weights, minilm, stats_bvh: default_stats_bvh(), out: model_dir.clone() })?;
    }
    write_library(&root)?;
    write_service_worker(&root)?;
    precompress(&root)?;
    if a.no_serve {
        return Ok(());
    }
    serve(&root, a.port, &a.model)
}

/// The keyframe library's clips: CMU ASF/AMC trials of the shared sample (trial, label). The
/// Bandai-Namco files must not be shipped in a public build, so the library is made from the
/// CMU sample, converted to BVH by the motion core.
const LIBRARY: [(&str, &str); 4] =
    [("02_01", "walk"), ("07_05", "slow walk"), ("09_06", "run"), ("05_03", "dance: sideways arabesque, turn step")];

/// Writes `web/library/` (the keyframe library, index.json + BVH) from the shared CMU sample
/// when it is missing; a made-again folder, kept out of git.
fn write_library(root: &Path) -> Result<()> {
    let dir = root.join("web/library");
    if dir.join("index.json").is_file() {
        return Ok(());
    }
    let shared = std::env::var_os("MOTIONLAB_SHARED").map(PathBuf::from).unwrap_or_else(|| root.join("../shared"));
    let subjects = shared.join("data/cmu-asfamc/subjects");
    if !subjects.is_dir() {
        eprintln!(
            "no keyframe library: {} is missing (the page then offers only the current motion's poses)",
            subjects.display()
        );
        return Ok(());
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut clips = Vec::new();
    for (trial, label) in LIBRARY {
        let subject = trial.split('_').next().unwrap_or_default();
        let sdir = subjects.join(subject);
        let m = crate::cmd_motion::load_motion(
            &sdir.join(format!("{trial}.amc")),
            Some(&sdir.join(format!("{subject}.asf"))),
        )?;
        let file = format!("cmu-{trial}.bvh");
        crate::cmd_motion::save_motion(&m, &dir.join(&file), &Default::default())?;
        clips.push(serde_json::json!({ "file": file, "label": format!("{label} (CMU {trial})"), "frames": m.len(), "fps": m.fps }));
    }
    let index = serde_json::json!({ "format": "motionlab-library/1", "clips": clips });
    std::fs::write(dir.join("index.json"), serde_json::to_string_pretty(&index)?)
        .with_context(|| format!("cannot write {}/index.json", dir.display()))?;
    std::fs::write(
        dir.join("README.md"),
        "# Keyframe library\n\nMade by `motionlab studio` from the CMU Graphics Lab Motion Capture sample (ASF/AMC converted to BVH\nby the motion core); the studio offers these clips as the source of pinned poses for in-betweening.\n\nThe data used in this project was obtained from mocap.cs.cmu.edu. The database was created with funding\nfrom NSF EIA-0196217.\n",
    )
    .with_context(|| format!("cannot write {}/README.md", dir.display()))?;
    eprintln!("keyframe library: {} clips from {} -> {}", clips.len(), subjects.display(), dir.display());
    Ok(())
}

/// A model directory shipped in the repository lists the text encoder's files but does not
/// carry them (`motionlab text-encoder` makes them again): copies each missing one from the
/// installed encoder and checks it against the manifest's sha256.
fn complete_text_encoder(model_dir: &Path) -> Result<()> {
    use studio::engine::{Manifest, MINILM_CONFIG, MINILM_TOKENIZER, MINILM_WEIGHTS};
    let mpath = model_dir.join(generation::bundle::MANIFEST_FILE);
    let manifest = Manifest::from_json(&std::fs::read(&mpath).with_context(|| format!("reading {}", mpath.display()))?)
        .with_context(|| format!("{}", mpath.display()))?;
    let minilm = text::weights::default_dir();
    for (name, src) in [
        (MINILM_WEIGHTS, text::weights::MODEL_QUANT),
        (MINILM_TOKENIZER, text::weights::TOKENIZER),
        (MINILM_CONFIG, text::weights::CONFIG),
    ] {
        let dst = model_dir.join(name);
        if manifest.file(name).is_none() || dst.is_file() {
            continue;
        }
        let from = minilm.join(src);
        let bytes = std::fs::read(&from).with_context(|| {
            format!(
                "{} needs the text encoder: run `motionlab text-encoder` first ({} is missing)",
                model_dir.display(),
                from.display()
            )
        })?;
        manifest.verify(name, &bytes).with_context(|| {
            format!(
                "the installed text encoder ({}) is not the one {} was exported with",
                from.display(),
                model_dir.display()
            )
        })?;
        if let Some(parent) = dst.parent() {
            std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
        }
        std::fs::write(&dst, &bytes).with_context(|| format!("writing {}", dst.display()))?;
        eprintln!("{}: text encoder file {name} copied from {}", model_dir.display(), from.display());
    }
    Ok(())
}

fn mime(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "js" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "wasm" => "application/wasm",
        "json" => "application/json",
        "png" => "image/png",
        "svg" => "image/svg+xml",
        "webmanifest" => "application/manifest+json",
        "bvh" | "txt" => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// A small static file server for the studio (GET/HEAD only, files under `root`).
pub fn serve(root: &Path, port: u16, model: &str) -> Result<()> {
    let listener = TcpListener::bind(("127.0.0.1", port)).with_context(|| format!("binding 127.0.0.1:{port}"))?;
    let q = if model == "default" { String::new() } else { format!("?model={model}") };
    println!("MotionLab Studio: http://127.0.0.1:{port}/index.html{q}   (Ctrl-C stops)");
    let root = root.to_path_buf();
    for stream in listener.incoming().flatten() {
        let root = root.clone();
        std::thread::spawn(move || {
            let _ = handle(stream, &root);
        });
    }
    Ok(())
}

fn handle(mut stream: TcpStream, root: &Path) -> std::io::Result<()> {
    let mut reader = BufReader::new(stream.try_clone()?);
    let mut line = String::new();
    reader.read_line(&mut line)?;
    let (mut accept, mut if_none_match) = (String::new(), String::new());
    for _ in 0..100 {
        let mut h = String::new();
        if reader.read_line(&mut h)? == 0 || h == "\r\n" || h == "\n" {
            break;
        }
        if let Some((name, value)) = h.split_once(':') {
            match name.trim().to_ascii_lowercase().as_str() {
                "accept-encoding" => accept = value.trim().to_ascii_lowercase(),
                "if-none-match" => if_none_match = value.trim().to_string(),
                _ => {}
            }
        }
    }
    let mut parts = line.split_whitespace();
    let (method, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or("/"));
    let path = target.split(['?', '#']).next().unwrap_or("/");
    let rel = if path == "/" { "index.html" } else { path.trim_start_matches('/') };
    let ok_path = !rel.split('/').any(|c| c == ".." || c.starts_with('.'))
        && (rel == "index.html" || rel == SERVICE_WORKER || rel.starts_with("web/"));
    let file = root.join(rel);
    let head = method == "HEAD";
    if method != "GET" && !head {
        return respond(&mut stream, "405 Method Not Allowed", &[("Content-Type", "text/plain")], b"GET only", false);
    }
    let meta = match std::fs::metadata(&file) {
        Ok(m) if ok_path && m.is_file() => m,
        _ => return respond(&mut stream, "404 Not Found", &[("Content-Type", "text/plain")], b"not found", head),
    };
    // A precompressed sibling (`motionlab studio` writes them) when the browser takes it and it is
    // not older than the file.
    let mut encoding = None;
    for (token, ext) in [("br", "br"), ("gzip", "gz")] {
        let enc_path = PathBuf::from(format!("{}.{ext}", file.display()));
        if accept.split(',').any(|t| t.split(';').next().unwrap_or("").trim() == token)
            && is_fresh_copy(&file, &enc_path)
        {
            encoding = Some((token, enc_path));
            break;
        }
    }
    let modified = meta.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).unwrap_or_default();
    let etag = format!("\"{:x}-{:x}-{}\"", meta.len(), modified.as_nanos(), encoding.as_ref().map_or("id", |e| e.0));
    let mut headers = vec![("Content-Type", mime(&file)), ("Cache-Control", "no-cache"), ("Vary", "Accept-Encoding")];
    if let Some((token, _)) = &encoding {
        headers.push(("Content-Encoding", token));
    }
    let etag_header = etag.clone();
    headers.push(("ETag", etag_header.as_str()));
    if if_none_match.split(',').any(|t| t.trim() == etag) {
        return respond(&mut stream, "304 Not Modified", &headers, b"", true);
    }
    let body = match &encoding {
        Some((_, p)) => std::fs::read(p),
        None => std::fs::read(&file),
    };
    match body {
        Ok(body) => respond(&mut stream, "200 OK", &headers, &body, head),
        Err(_) => respond(&mut stream, "404 Not Found", &[("Content-Type", "text/plain")], b"not found", head),
    }
}

fn respond(s: &mut TcpStream, code: &str, headers: &[(&str, &str)], body: &[u8], head: bool) -> std::io::Result<()> {
    let mut h = format!("HTTP/1.1 {code}\r\nContent-Length: {}\r\nConnection: close\r\n", body.len());
    for (k, v) in headers {
        h.push_str(&format!("{k}: {v}\r\n"));
    }
    h.push_str("\r\n");
    s.write_all(h.as_bytes())?;
    if !head {
        s.write_all(body)?;
    }
    Ok(())
}

/// Whether the precompressed `copy` of `file` exists and is not older than it (the one rule for
/// writing copies and for serving them).
fn is_fresh_copy(file: &Path, copy: &Path) -> bool {
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    matches!((modified(file), modified(copy)), (Some(f), Some(c)) if c >= f)
}

/// The service worker's path at the root of the page (its scope is the page's folder).
const SERVICE_WORKER: &str = "sw.js";

/// The files the service worker keeps for offline use (paths under the root).
fn shell_files(root: &Path) -> Vec<String> {
    let mut v: Vec<String> = [
        "index.html",
        "web/app.js",
        "web/style.css",
        "web/app.webmanifest",
        "web/icon.svg",
        "web/pkg/studio.js",
        "web/pkg/studio_bg.wasm",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    v.retain(|f| root.join(f).is_file());
    v
}

/// Writes `/sw.js` from `web/sw.src.js`: its version is the sha256 of the shell files and of
/// every model manifest, so that a new build or a new model installs a new worker (and an
/// unchanged page is served from the worker's cache, with nothing downloaded).
fn write_service_worker(root: &Path) -> Result<()> {
    let src = root.join("web/sw.src.js");
    let template = std::fs::read_to_string(&src).with_context(|| format!("reading {}", src.display()))?;
    let files = shell_files(root);
    // The version: the sha256 of the files' names and sha256s, in order.
    let mut digests = String::new();
    for f in &files {
        let bytes = std::fs::read(root.join(f)).with_context(|| format!("reading {f}"))?;
        digests.push_str(&format!("{f} {}\n", studio::engine::sha256_hex(&bytes)));
    }
    let mut manifests: Vec<PathBuf> = std::fs::read_dir(root.join("web/models"))
        .map(|r| {
            r.filter_map(|e| e.ok())
                .map(|e| e.path().join(generation::bundle::MANIFEST_FILE))
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    manifests.sort();
    for m in &manifests {
        let bytes = std::fs::read(m).with_context(|| format!("reading {}", m.display()))?;
        let rel = m.strip_prefix(root).unwrap_or(m);
        digests.push_str(&format!("{} {}\n", rel.display(), studio::engine::sha256_hex(&bytes)));
    }
    let version = studio::engine::sha256_hex(digests.as_bytes())[..16].to_string();
    let list = serde_json::to_string(&files).expect("a list of strings serialises");
    let out = template.replace("__VERSION__", &version).replace("__FILES__", &list);
    let dst = root.join(SERVICE_WORKER);
    if std::fs::read_to_string(&dst).ok().as_deref() != Some(out.as_str()) {
        std::fs::write(&dst, out).with_context(|| format!("writing {}", dst.display()))?;
    }
    Ok(())
}

/// Writes a brotli (`.br`) and a gzip (`.gz`) copy next to every file the page downloads (the
/// shell, the service worker, the keyframe library and the model directories), where a copy is
/// missing or older than its file; the server sends them with `Content-Encoding`. A static host
/// can serve the same files (README, "Static hosting").
fn precompress(root: &Path) -> Result<()> {
    let mut files: Vec<PathBuf> = shell_files(root).iter().map(|f| root.join(f)).collect();
    files.push(root.join(SERVICE_WORKER));
    let mut stack = vec![root.join("web/models"), root.join("web/library")];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if !matches!(p.extension().and_then(|x| x.to_str()), Some("br" | "gz" | "md")) {
                files.push(p);
            }
        }
    }
    let t0 = Instant::now();
    let (mut made, mut raw, mut br_total) = (0usize, 0u64, 0u64);
    for f in files.iter().filter(|f| f.is_file()) {
        raw += std::fs::metadata(f)?.len();
        // Read only when a copy must be made: an unchanged page starts without reading its files.
        let mut data: Option<Vec<u8>> = None;
        for ext in ["br", "gz"] {
            let dst = PathBuf::from(format!("{}.{ext}", f.display()));
            if is_fresh_copy(f, &dst) {
                if ext == "br" {
                    br_total += std::fs::metadata(&dst)?.len();
                }
                continue;
            }
            if data.is_none() {
                data = Some(std::fs::read(f).with_context(|| format!("reading {}", f.display()))?);
            }
            let data = data.as_deref().expect("read above");
            let packed = if ext == "br" {
                let mut out = Vec::new();
                let params = brotli::enc::BrotliEncoderParams { quality: 9, lgwin: 22, ..Default::default() };
                brotli::BrotliCompress(&mut &data[..], &mut out, &params)?;
                br_total += out.len() as u64;
                out
            } else {
                let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
                enc.write_all(data)?;
                enc.finish()?
            };
            let tmp = PathBuf::from(format!("{}.partial", dst.display()));
            std::fs::write(&tmp, &packed).with_context(|| format!("writing {}", tmp.display()))?;
            std::fs::rename(&tmp, &dst).with_context(|| format!("writing {}", dst.display()))?;
            made += 1;
        }
    }
    if made > 0 {
        eprintln!(
            "precompressed {made} files ({:.1} MB of files, {:.1} MB as brotli; {:.0} s)",
            raw as f64 / 1e6,
            br_total as f64 / 1e6,
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
