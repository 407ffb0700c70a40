#!/usr/bin/env bash
# GPU smoke check of the SCALE=gpu path, for a machine with a CUDA GPU, in at most about 8 minutes:
#   1. the device and the libraries see the GPU (one line each);
#   2. bench_gan.py --device cuda: generation s/sample and training s/step of wastegan at 256², beside
#      the paper's 0.12 s/sample (RTX 4090);
#   3. a short wasteGAN training at 256² (20 steps, --device cuda), its s/step from the run's summary;
#   4. one segmenter epoch on the GPU (--device cuda), its wall seconds;
#   5. with several GPUs, two DDP steps under torchrun (one process per GPU).
# Every stage has its own time limit (timeout), so one that hangs cannot eat the others' time.
#
#   bash benchmarks/gpu_check.sh            # OUT=out/gpu_check PY=.venv/bin/python by default
#   DEVICE=cpu STEPS=2 bash benchmarks/gpu_check.sh   # the same plumbing on a CPU (slow, no GPU figures)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OUT=${OUT:-out/gpu_check}
DEVICE=${DEVICE:-cuda}
STEPS=${STEPS:-20}
WASTEGAN="$PY -m wastegan_cli"
mkdir -p "$OUT"
stage() { echo; echo "== $1 ($(date +%T))"; }

stage "device"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || echo "nvidia-smi: not available"
DEVICE=$DEVICE $PY - <<'EOF'
import os
import torch
if os.environ["DEVICE"] != "cpu":
    assert torch.cuda.is_available(), "CUDA is not available to torch: this check needs a CUDA GPU (or DEVICE=cpu)"
print(f"torch {torch.__version__}, CUDA {torch.version.cuda}, {torch.cuda.device_count()} GPU(s):",
      ", ".join(torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())))
EOF
GPUS=$($PY -c "import torch; print(torch.cuda.device_count())")

stage "data: 24 plant frames (640x480; the GANs cut 256² patches at short side 256)"
timeout 180 $WASTEGAN data render --domain plant --split train --n 16 --seed 0 --out "$OUT/data"
timeout 120 $WASTEGAN data render --domain plant --split val --n 8 --seed 1 --out "$OUT/data"

stage "bench_gan.py --device $DEVICE (wastegan, 256² patches)"
timeout 150 $PY benchmarks/bench_gan.py --device $DEVICE --presets wastegan --train-resolution 256 --repeats 3 \
    --train-steps 3 --json "$OUT/bench_gan.json"

stage "wasteGAN training at 256², $STEPS steps"
timeout 150 $WASTEGAN gan train --device $DEVICE --data "$OUT/data" --preset wastegan --resolution 256 --scale 256 \
    --steps "$STEPS" --out "$OUT/gan"
$PY - "$OUT/gan/summary.json" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
print(f"wasteGAN 256² training: {s['seconds_per_step']:.3f} s/step (the preset's batch)")
EOF

stage "one segmenter epoch ($DEVICE)"
start=$(date +%s)
timeout 120 $WASTEGAN seg train --device $DEVICE --real "$OUT/data" --epochs 1 --out "$OUT/seg"
echo "segmenter epoch (default preset, 16 frames): $(( $(date +%s) - start )) s including start-up"

if [ "$DEVICE" != cpu ] && [ "$GPUS" -gt 1 ]; then
    stage "two DDP steps on $GPUS GPUs"
    timeout 120 $PY -m torch.distributed.run --standalone --nproc_per_node "$GPUS" -m wastegan_cli gan train \
        --device $DEVICE --data "$OUT/data" --preset wastegan --resolution 256 --scale 256 --steps 2 --out "$OUT/ddp"
else
    echo; echo "== one GPU: no DDP step"
fi
echo; echo "gpu_check: done ($(date +%T)); outputs in $OUT"
