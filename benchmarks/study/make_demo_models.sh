#!/usr/bin/env bash
# Produce the small segmenters that `wastegan demo` ships in models/segmenters/, with wastegan
# commands only: render the plant data, train wasteGAN and semanticGAN on the 100 labeled train
# frames, generate RATIO x 100 synthetic pairs from each, train the default segmenter on real only and
# on real + synthetic, evaluate on the plant test split and write each checkpoint with its card.
#
#   WORK=/tmp/wastegan_study STEPS=400 RATIO=1 bash benchmarks/study/make_demo_models.sh
#
# Every step resumes: re-running after an interruption continues where it stopped.
set -euo pipefail
cd "$(dirname "$0")/../.."
WG=${WG:-.venv/bin/wastegan}
WORK=${WORK:-out/study}
STEPS=${STEPS:-400}          # GAN steps (batch 8); the CPU budget, not convergence, sets this
RATIO=${RATIO:-1}            # synthetic pairs per real frame
SIZE=${SIZE:-64}             # GAN resolution = segmenter image_size
EPOCHS=${EPOCHS:-20}
SEED=${SEED:-0}
TEST_N=${TEST_N:-300}
DATA=$WORK/data/plant
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} OMP_WAIT_POLICY=PASSIVE

$WG data render --domain plant --split train --n 100 --seed "$SEED" --out "$DATA"
$WG data render --domain plant --split val --n 40 --seed "$SEED" --out "$DATA"
$WG data render --domain plant --split test --n "$TEST_N" --seed "$SEED" --out "$DATA"

for gan in wastegan semanticgan; do
  resume=""; [ -f "$WORK/gan_$gan/checkpoint.pt" ] && resume="--resume"
  $WG gan train --data "$DATA" --preset "benchmarks/study/${gan}_cpu${SIZE}.yaml" --steps "$STEPS" \
      --out "$WORK/gan_$gan" --seed "$SEED" $resume
  n=$(python3 -c "print(round($RATIO * 100))")
  $WG gan generate --checkpoint "$WORK/gan_$gan/checkpoint.pt" --n "$n" --out "$WORK/synthetic_$gan" --seed "$SEED"
done

train() {  # NAME [--synthetic ROOT --ratio R]
  local name=$1; shift
  local resume=""; [ -f "$WORK/seg_$name/last.pt" ] && resume="--resume"
  [ -f "$WORK/seg_$name/best.pt" ] && [ -f "$WORK/seg_$name/summary.json" ] && return 0
  $WG seg train --real "$DATA" "$@" --image-size "$SIZE" --epochs "$EPOCHS" --seed "$SEED" \
      --threads "$OMP_NUM_THREADS" --out "$WORK/seg_$name" $resume
}
train no_aug
train wastegan_aug --synthetic "$WORK/synthetic_wastegan" --ratio "$RATIO"
train semanticgan_aug --synthetic "$WORK/synthetic_semanticgan" --ratio "$RATIO"

mkdir -p models/segmenters
for name in no_aug wastegan_aug semanticgan_aug; do
  $WG seg eval --checkpoint "$WORK/seg_$name/best.pt" --data "$DATA" --split test --out "$WORK/eval_$name"
  cp "$WORK/seg_$name/best.pt" "models/segmenters/$name.pt"
  .venv/bin/python benchmarks/study/write_card.py --name "$name" --run "$WORK/seg_$name" \
      --eval "$WORK/eval_$name/metrics.json" --work "$WORK" --steps "$STEPS" --ratio "$RATIO" --size "$SIZE" \
      --out "models/segmenters/$name.md"
done
echo "wrote models/segmenters/{no_aug,wastegan_aug,semanticgan_aug}.{pt,md}"
