#!/usr/bin/env bash
# Packs what scripts/gpu-run.sh needs on the GPU machine into one tarball (xz), and says whether it
# fits the size the machine accepts (64 MiB by default):
#   gpu-payload/motionlab     the CUDA build (scripts/build-cuda.sh)
#   gpu-payload/shard/        a prepared-data shard (motionlab prepare --shard-of DIR --max-mb N -o SHARD)
#   gpu-payload/checkpoint/   the run to resume, without optimizer.safetensors unless KEEP_OPTIMIZER=1
#                             (gpu-run.sh then resumes with --fresh-optimizer)
#   gpu-payload/cuda-lib/     with CUDA_LIBS=1: libcudart, libcurand, libnvrtc from the build venv
#                             (cuBLAS is too large to send; it comes from the machine's PyTorch)
#
#   BIN=target-cuda/release/motionlab DATA=.cache/shard CKPT=runs/default bash scripts/gpu-pack.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target-cuda/release/motionlab}
DATA=${DATA:-.cache/shard}
CKPT=${CKPT:?CKPT=checkpoint directory to resume}
OUTFILE=${OUTFILE:-gpu-payload.tar.xz}
LIMIT_MB=${LIMIT_MB:-64}
STAGE=$(mktemp -d)
trap 'rm -rf "$STAGE"' EXIT
P=$STAGE/gpu-payload
mkdir -p "$P/checkpoint"
cp "$BIN" "$P/motionlab"
cp -r "$DATA" "$P/shard"
for f in "$CKPT"/*; do
    case "$(basename "$f")" in
        optimizer.safetensors) [ "${KEEP_OPTIMIZER:-0}" = 1 ] && cp "$f" "$P/checkpoint/" ;;
        *) cp -r "$f" "$P/checkpoint/" ;;
    esac
done
if [ "${CUDA_LIBS:-0}" = 1 ]; then
    CU=$(.cache/cuda-venv/bin/python -c 'import nvidia, os; print(os.path.join(list(nvidia.__path__)[0], "cu13"))')
    mkdir -p "$P/cuda-lib"
    cp -L "$CU"/lib/libcudart.so.13 "$CU"/lib/libcurand.so.10 "$CU"/lib/libnvrtc.so.13 "$CU"/lib/libnvrtc-builtins.so.13.0 "$P/cuda-lib/"
fi
tar -C "$STAGE" -cf - gpu-payload | xz -T0 -6 > "$OUTFILE"
du -sh "$P"/* | sed 's/^/  /'
MB=$(( $(stat -c %s "$OUTFILE") / 1048576 ))
echo "$OUTFILE: $MB MiB (limit $LIMIT_MB MiB)"
[ "$MB" -lt "$LIMIT_MB" ] || { echo "gpu-pack: over the limit: a smaller shard (--max-mb), or the checkpoint without optimizer" >&2; exit 1; }
