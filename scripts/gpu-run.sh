#!/usr/bin/env bash
# The one script for the GPU machine (one H100/H200, 16 cores, Python with PyTorch, no Rust, no
# network). It is sent with: the `motionlab` built here with `--features cuda`
# (scripts/build-cuda.sh), a prepared-data shard (`motionlab prepare --shard-of`), and the
# checkpoint to resume; or one tarball of the three (scripts/gpu-pack.sh). It runs for MINUTES:
#   1. facts: GPU, driver, CPU cores, the CUDA libraries the binary needs and where they were found;
#   2. a short `motionlab bench` on the checkpoint's weights: candle CUDA, candle CPU (all cores)
#      and the wgpu runtime (NVIDIA's Vulkan driver), with the ratios;
#   3. `motionlab train --resume --device cuda` until the time is up, checkpoints every few minutes;
# and leaves everything in $OUT: bench.txt, train.log, nvidia-smi.csv, facts.txt, run/ (the
# resumed checkpoint with losses.csv, validation.csv, losses.png), summary.txt.
#
#   bash scripts/gpu-run.sh                                   # on the GPU machine
#   PAYLOAD=gpu-payload.tar.xz bash scripts/gpu-run.sh        # unpack the tarball first
#   DEVICE=cpu MINUTES=1 BIN=target/release/motionlab DATA=.cache/shard CKPT=.cache/ckpt-tiny \
#       bash scripts/gpu-run.sh                               # the dry run on a CPU (docs/GPU.md)
#
# Knobs (environment): MINUTES (20), DEVICE (cuda), BIN, DATA, CKPT, OUT ($OUT or gpu-out),
# BENCH_STEPS (50), BENCH_FRAMES (196), BENCH_MAX_S (a quarter of MINUTES, 300 at most), BATCH (the checkpoint's), LR,
# CHECKPOINT_MINUTES (5), FRESH_OPTIMIZER (1 when the checkpoint has no optimizer.safetensors),
# TRAIN_ARGS (more `motionlab train` options), SKIP_BENCH=1.
set -uo pipefail
cd "$(dirname "$0")/.."
T0=$(date +%s)
MINUTES=${MINUTES:-20}
DEVICE=${DEVICE:-cuda}
OUT=${OUT:-gpu-out}
BENCH_STEPS=${BENCH_STEPS:-50}
BENCH_FRAMES=${BENCH_FRAMES:-196}
# The bench takes at most a quarter of the time (5 minutes at most); the end keeps a sixth (a minute at
# most) for the last checkpoint and the summary.
BENCH_MAX_S=${BENCH_MAX_S:-$(( MINUTES * 15 < 300 ? MINUTES * 15 : 300 ))}
RESERVE_S=$(( MINUTES * 10 < 60 ? MINUTES * 10 : 60 ))
CHECKPOINT_MINUTES=${CHECKPOINT_MINUTES:-5}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
# wgpu's Vulkan/GL loaders want a runtime directory.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
log() { echo "== [$(( $(date +%s) - T0 )) s] $*" | tee -a "$OUT/facts.txt"; }
fail() { echo "gpu-run: $*" | tee -a "$OUT/ERROR.txt" >&2; exit 2; }

# 0. The payload.
if [ -n "${PAYLOAD:-}" ]; then
    [ -f "$PAYLOAD" ] || fail "PAYLOAD=$PAYLOAD is not a file"
    mkdir -p gpu-payload && tar -xf "$PAYLOAD" -C gpu-payload || fail "cannot unpack $PAYLOAD"
    log "unpacked $PAYLOAD into gpu-payload/"
fi
first() { for p in "$@"; do [ -e "$p" ] && { echo "$p"; return; }; done; echo "$1"; }
BIN=${BIN:-$(first gpu-payload/motionlab target-cuda/release/motionlab motionlab)}
DATA=${DATA:-$(first gpu-payload/shard shard)}
CKPT=${CKPT:-$(first gpu-payload/checkpoint checkpoint)}
[ -x "$BIN" ] || fail "no motionlab binary at BIN=$BIN (build it with scripts/build-cuda.sh)"
[ -f "$DATA/manifest.json" ] || fail "no prepared data at DATA=$DATA (motionlab prepare --shard-of DIR -o SHARD)"
[ -f "$CKPT/train_state.json" ] || fail "no training checkpoint at CKPT=$CKPT (a directory written by motionlab train)"

# 1. Facts, and the CUDA libraries. The binary links libcuda.so.1 (the driver) and the CUDA 13
#    libraries cuBLAS, cuBLASLt, cuRAND, NVRTC and the runtime; PyTorch's wheels carry them under
#    site-packages/nvidia/. Every lib folder found there is put on LD_LIBRARY_PATH.
log "gpu-run: device $DEVICE, $MINUTES minutes, binary $BIN, data $DATA, checkpoint $CKPT, out $OUT"
log "host: $(nproc) cores, $(free -g 2>/dev/null | awk '/Mem:/ {print $2 " GiB"}') memory, $(uname -r)"
if command -v nvidia-smi >/dev/null; then
    nvidia-smi --query-gpu=name,driver_version,memory.total,compute_cap --format=csv 2>&1 | tee -a "$OUT/facts.txt"
else
    log "no nvidia-smi on PATH"
fi
if [ "$DEVICE" != cpu ]; then
    PYLIBS=$(python3 - 2>/dev/null <<'EOF'
import glob, os, site, sys
roots = set(site.getsitepackages() + [site.getusersitepackages()])
try:
    import nvidia
    roots.update(os.path.dirname(p) for p in nvidia.__path__)
except Exception:
    pass
try:
    import torch
    roots.add(os.path.dirname(os.path.dirname(torch.__file__)))
    print("# torch", torch.__version__, "cuda", torch.version.cuda, file=sys.stderr)
except Exception:
    pass
dirs = []
for r in roots:
    dirs += glob.glob(os.path.join(r, "nvidia", "*", "lib")) + glob.glob(os.path.join(r, "nvidia", "cu*", "lib"))
    dirs += glob.glob(os.path.join(r, "torch", "lib"))
print(":".join(sorted(set(d for d in dirs if os.path.isdir(d)))))
EOF
)
    SHIPPED=$(dirname "$BIN")/cuda-lib
    export LD_LIBRARY_PATH=${SHIPPED}:${PYLIBS}${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
    python3 -c 'import torch; print("torch", torch.__version__, "built for CUDA", torch.version.cuda, "| cuda available:", torch.cuda.is_available())' 2>&1 | tee -a "$OUT/facts.txt"
fi
ldd "$BIN" > "$OUT/ldd.txt" 2>&1
grep -E 'cuda|cublas|curand|nvrtc' "$OUT/ldd.txt" | tee -a "$OUT/facts.txt"
if grep -q "not found" "$OUT/ldd.txt"; then
    fail "the binary cannot start, libraries not found: $(grep 'not found' "$OUT/ldd.txt" | awk '{print $1}' | tr '\n' ' ')
  libcuda.so.1 comes with the NVIDIA driver (>= 580 for CUDA 13); the others from the CUDA 13 wheels
  (pip install nvidia-cublas nvidia-curand nvidia-cuda-nvrtc nvidia-cuda-runtime, or a cu13 PyTorch),
  or put them beside the binary in $(dirname "$BIN")/cuda-lib/ (scripts/gpu-pack.sh CUDA_LIBS=1)"
fi

# The checkpoint is resumed in $OUT/run, so everything written comes back and the input stays as sent.
RUN=$OUT/run
if [ ! -f "$RUN/train_state.json" ]; then
    mkdir -p "$RUN" && cp -r "$CKPT"/. "$RUN"/ || fail "cannot copy $CKPT to $RUN"
fi
CONFIG=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["config_name"] or "")' "$RUN/train_state.json" 2>/dev/null)
log "checkpoint: config ${CONFIG:-custom}, step $(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$RUN/train_state.json" 2>/dev/null)"

# 2. The benchmark: candle on the GPU and on every core, wgpu on the GPU's Vulkan driver.
if [ "${SKIP_BENCH:-0}" != 1 ] && [ -n "$CONFIG" ]; then
    devices=$([ "$DEVICE" = cpu ] && echo cpu || echo "$DEVICE,cpu")
    log "bench: candle on $devices and wgpu, $BENCH_FRAMES frames, $BENCH_STEPS steps (at most $BENCH_MAX_S s)"
    timeout -k 10 "$BENCH_MAX_S" "$BIN" bench --checkpoint "$RUN" --config "$CONFIG" --device "$devices" \
        --steps "$BENCH_STEPS" --frames "$BENCH_FRAMES" 2>&1 | tee "$OUT/bench.txt"
    log "bench exit ${PIPESTATUS[0]}"
else
    log "bench skipped (SKIP_BENCH=1 or a custom config)"
fi

# 3. Training until the time is up, less RESERVE_S for the last checkpoint and the summary.
left=$(( MINUTES * 60 - ($(date +%s) - T0) - RESERVE_S ))
if [ "$left" -lt 30 ]; then
    log "no time left to train ($left s)"
else
    if command -v nvidia-smi >/dev/null && [ "$DEVICE" != cpu ]; then
        nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used,power.draw --format=csv -l 15 > "$OUT/nvidia-smi.csv" 2>&1 &
        SMI=$!
    fi
    fresh=${FRESH_OPTIMIZER:-$([ -f "$RUN/optimizer.safetensors" ] && echo 0 || echo 1)}
    args=(train --data "$DATA" --out "$RUN" --resume --device "$DEVICE" --minutes "$(awk "BEGIN {print $left / 60}")"
          --checkpoint-minutes "$CHECKPOINT_MINUTES")
    [ -n "${BATCH:-}" ] && args+=(--batch "$BATCH")
    [ -n "${LR:-}" ] && args+=(--lr "$LR")
    [ "$fresh" = 1 ] && args+=(--fresh-optimizer)
    # shellcheck disable=SC2206
    args+=(${TRAIN_ARGS:-})
    # The trainer's malloc settings set here, so that it does not re-run itself (a re-run child
    # would not hear timeout's SIGINT).
    export GLIBC_TUNABLES=${GLIBC_TUNABLES:-glibc.malloc.mmap_threshold=4294967295:glibc.malloc.trim_threshold=4294967295:glibc.malloc.top_pad=1073741824}
    log "train: $BIN ${args[*]}"
    # The trainer stops itself at --minutes (counted from its first step); past the reserve, SIGINT
    # (the trainer answers Ctrl-C with a checkpoint), then a hard stop.
    timeout -s INT -k 60 $(( left + RESERVE_S )) "$BIN" "${args[@]}" 2>&1 | tee "$OUT/train.log"
    log "train exit ${PIPESTATUS[0]}"
    [ -n "${SMI:-}" ] && kill "$SMI" 2>/dev/null
fi

# 4. Summary.
{
    echo "device $DEVICE, $MINUTES minutes, $(( $(date +%s) - T0 )) s used"
    grep -E '^(candle|wgpu|ratio)' "$OUT/bench.txt" 2>/dev/null
    grep -E '^(steps |  mean loss)' "$OUT/train.log" 2>/dev/null
    echo "checkpoint: $RUN (step $(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$RUN/train_state.json" 2>/dev/null))"
} > "$OUT/summary.txt"
log "summary:"; cat "$OUT/summary.txt"
