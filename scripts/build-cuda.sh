#!/usr/bin/env bash
# Builds `motionlab` with candle's CUDA backend (`--features cuda`) on a machine with no GPU and no CUDA
# install: the CUDA 13.0 compiler and libraries come from NVIDIA's wheels on PyPI, in a venv.
# Idempotent: a second run reuses the venv, the link directory and the target directory.
#
#   bash scripts/build-cuda.sh                # -> $CARGO_TARGET_DIR/release/motionlab (default target-cuda/)
#   CUDA_COMPUTE_CAP=80 bash scripts/build-cuda.sh   # another GPU generation (default 90: H100/H200)
#
# Why CUDA 13.0 and not the *-cu12 wheels: nvidia-cuda-nvcc-cu12 (12.4 up to 12.9.86) ships ptxas and
# libnvvm but no `nvcc` driver binary; the CUDA 13 wheel `nvidia-cuda-nvcc` ships nvcc itself. candle 0.11.1
# uses cudarc 0.19.10, which knows CUDA 11.4 to 13.4; 13.0 is the oldest 13.x, so the PTX it emits
# (ISA 9.0) asks the least of the driver: NVIDIA driver >= 580 on the GPU machine. See docs/GPU.md.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)

VENV=${CUDA_VENV:-$ROOT/.cache/cuda-venv}
CUDA_HOME_DIR=${CUDA_HOME_DIR:-$ROOT/.cache/cuda-home}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target-cuda}
export CUDA_COMPUTE_CAP=${CUDA_COMPUTE_CAP:-90}
NICE=${NICE:-nice -n 19}
# One CUDA release for every wheel (cublas and curand number themselves apart).
WHEELS=(
    "nvidia-cuda-nvcc==13.0.88"
    "nvidia-cuda-crt==13.0.88"
    "nvidia-nvvm==13.0.88"
    "nvidia-cuda-cccl==13.0.85"
    "nvidia-cuda-runtime==13.0.96"
    "nvidia-cuda-nvrtc==13.0.88"
    "nvidia-cublas==13.0.2.14"
    "nvidia-curand==10.4.0.35"
)

say() { echo "== build-cuda: $*"; }

# 1. The wheels.
if [ ! -x "$VENV/bin/python" ]; then
    say "venv $VENV"
    $NICE python3 -m venv "$VENV"
fi
if ! "$VENV/bin/pip" freeze 2>/dev/null | grep -qx "nvidia-cuda-nvcc==13.0.88"; then
    say "pip install ${WHEELS[*]}"
    $NICE "$VENV/bin/pip" install --progress-bar off "${WHEELS[@]}"
fi
CU=$("$VENV/bin/python" -c 'import nvidia, os; print(os.path.join(list(nvidia.__path__)[0], "cu13"))')
[ -x "$CU/bin/nvcc" ] || { echo "build-cuda: no nvcc at $CU/bin/nvcc" >&2; exit 1; }

# 2. A CUDA_HOME laid out as cudarc's and cudaforge's build scripts look for it: bin/nvcc, include/,
#    lib/ with the unversioned names the linker wants, and lib/stubs/libcuda.so. The wheels carry no
#    driver library (it comes with the NVIDIA driver), so the stub is made here: one empty function per
#    driver entry point that cudarc declares, with the driver's soname, so the binary asks for
#    libcuda.so.1 and the real driver answers at run time.
mkdir -p "$CUDA_HOME_DIR/lib/stubs"
for d in bin include nvvm; do ln -sfn "$CU/$d" "$CUDA_HOME_DIR/$d"; done
for lib in libcudart.so.13 libcublas.so.13 libcublasLt.so.13 libcurand.so.10 libnvrtc.so.13; do
    ln -sfn "$CU/lib/$lib" "$CUDA_HOME_DIR/lib/$lib"
    ln -sfn "$CU/lib/$lib" "$CUDA_HOME_DIR/lib/${lib%.so.*}.so"
done
STUB=$CUDA_HOME_DIR/lib/stubs/libcuda.so
if [ ! -f "$STUB" ]; then
    say "driver stub $STUB"
    $NICE cargo fetch --quiet
    CUDARC_SRC=$(ls -d "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/cudarc-0.19.10 | head -1)
    grep -ohE '^\s+fn cu[A-Za-z0-9_]+\(' "$CUDARC_SRC/src/driver/sys/mod.rs" \
        | sed -E 's/^\s+fn (cu[A-Za-z0-9_]+)\(/\1/' | sort -u \
        | awk '{ print "void " $1 "(void) {}" }' > "$CUDA_HOME_DIR/lib/stubs/libcuda-stub.c"
    $NICE gcc -shared -fPIC -Wl,-soname,libcuda.so.1 -o "$STUB" "$CUDA_HOME_DIR/lib/stubs/libcuda-stub.c"
fi

# 3. The build.
export CUDA_HOME=$CUDA_HOME_DIR CUDA_ROOT=$CUDA_HOME_DIR CUDA_PATH=$CUDA_HOME_DIR
export PATH=$CUDA_HOME_DIR/bin:$PATH
export NVCC=$CUDA_HOME_DIR/bin/nvcc
export CUDARC_CUDA_VERSION=13000
# libcublas.so.13 names libcublasLt.so.13 etc.: GNU ld looks for such dependencies of a library on
# LD_LIBRARY_PATH (RUSTFLAGS is left alone, so the crates that do not see CUDA are shared with a CPU build).
export LD_LIBRARY_PATH=$CUDA_HOME_DIR/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
say "$(nvcc --version | tail -2 | head -1); compute capability $CUDA_COMPUTE_CAP; target $CARGO_TARGET_DIR"
$NICE cargo build --release -p cli --features cuda "$@"

BIN=$CARGO_TARGET_DIR/release/motionlab
say "built $BIN ($(du -h "$BIN" | cut -f1))"
echo "   it needs at run time: $(readelf -d "$BIN" | sed -n 's/.*NEEDED.*\[\(.*\)\]/\1/p' | grep -E 'cu|nvrtc' | tr '\n' ' ')"
echo "   (the NVIDIA driver's libcuda.so.1, the others from the nvidia-* CUDA 13 wheels; scripts/gpu-run.sh finds them)"
