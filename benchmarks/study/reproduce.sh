#!/usr/bin/env bash
# The whole evaluation study behind docs/RESULTS.md, with wastegan commands only:
#
#   1. render plant train (the only labeled data the GANs and segmenters use) / val / test, and lab test;
#   2. train the GANs (wastegan, semanticgan and the ablations no_limc, no_genxl) at the study resolution;
#   3. generate max(RATIOS) x N_TRAIN synthetic pairs from each;
#   4. KID of each GAN against plant test, on the encoder features of the real-only segmenter;
#   5. the ratio sweep of the segmenter for every synthetic source and seed, tested on plant and lab test;
#   6. pick the best wasteGAN and semanticGAN ratio by mean VALIDATION mIoU over seeds (no test peeking);
#   7. the paper's robot protocol for no-aug, best wasteGAN, best semanticGAN and the oracle;
#   8. collect everything into RESULTS.md + results.json + figures/ (benchmarks/study/collect_results.py);
#   9. ship the robot segmenters with their cards as the demo's models (models/segmenters/; not at quick scale).
#
#   SCALE=full  WORK=out/study       bash benchmarks/study/reproduce.sh   # the study as specified (~2 CPU-days)
#   SCALE=cpu   WORK=out/study_cpu   bash benchmarks/study/reproduce.sh   # the 2-core budget behind docs/RESULTS.md
#   SCALE=quick WORK=/tmp/study_quick bash benchmarks/study/reproduce.sh  # minutes; writes $WORK/docs/
#   SCALE=gpu   WORK=out/study_gpu   bash benchmarks/study/reproduce.sh   # the paper's 256², 160 k steps, on CUDA
#
# SCALE=gpu first measures the GPU (benchmarks/bench_gan.py --device cuda, unless $BENCH_GAN_JSON exists) and
# prints the expected time of every stage (benchmarks/study/project_gpu.py). GPUS > 1 trains the GANs as Ray
# tasks, one GPU each (wastegan gan train-many), and spreads the sweep cells over the GPUs (seg sweep
# --executor ray); NPROC > 1 instead trains each GAN on NPROC GPUs with torchrun (global batch GAN_BATCH).
#
# Every variable below can be set in the environment to override its scale default. Every step resumes:
# re-running after an interruption continues where it stopped (renders skip complete frames, GAN training
# resumes its checkpoint, generation skips written samples, sweep cells with results are skipped, trials
# append to results.jsonl). Use a fresh WORK when changing a setting that shapes a result (SEG_SCALE, CROP, presets,
# counts of steps/epochs); the commands refuse to mix runs made with other settings.
set -euo pipefail
cd "$(dirname "$0")/../.."
WG=${WG:-.venv/bin/wastegan}
PY=${PY:-.venv/bin/python}
SCALE=${SCALE:-full}

case "$SCALE" in
  full)  : "${SEG_SCALE:=160}" "${CROP:=128}" "${GAN_SUFFIX:=}" "${GAN_STEPS:=2000}" "${GAN_BATCH:=8}" "${N_TRAIN:=100}" "${N_VAL:=40}" "${N_TEST:=300}" \
           "${N_LAB:=100}" "${RATIOS:=0,1,2.5,5,10,25}" "${SEEDS:=0,1,2}" "${SEG_PRESET:=default}" \
           "${RUNS:=58}" "${PAPER_ONLY_RUNS:=10}" "${WORK:=out/study}" "${DOCS:=docs}" \
           "${THREADS:=2}" "${WORKERS:=2}" ;;
  # cpu: the *_cpu GAN presets (collapse guard, CPU widths, lr and EMA chosen for the 2-core budget)
  # on 64² patches of frames at short side 160, the segmenters' default scale.
  cpu)   : "${SEG_SCALE:=160}" "${CROP:=64}" "${GAN_SUFFIX:=_cpu}" "${GAN_STEPS:=6000}" "${GAN_BATCH:=8}" \
           "${N_TRAIN:=100}" "${N_VAL:=40}" "${N_TEST:=300}" \
           "${N_LAB:=100}" "${SEEDS:=0,1,2}" "${SEG_PRESET:=default}" "${RUNS:=58}" \
           "${PAPER_ONLY_RUNS:=10}" "${WORK:=out/study_cpu}" "${DOCS:=docs}" "${THREADS:=1}" "${WORKERS:=2}" \
           "${CHECKPOINT_EVERY:=250}" "${EPOCH_SIZE:=real}" "${SAMPLER_semanticgan:=raw}"
         # SAMPLER_semanticgan raw: chosen on plant VAL (WORK/quality/sampler_choice): the 6000-step semanticGAN's
         # training weights have KID -0.012 and pair consistency 0.219 there, its EMA generator with the mask
         # prior 0.110 and 0.171; wasteGAN's EMA generator with the prior is the better one (0.005 / 0.285
         # against 0.076 / 0.280 for its training weights)
         # Three seeds at every ratio of both paper GANs (real-only, wasteGAN and semanticGAN at ratios 1, 2.5,
         # 5 and 10) and for each ablation against wasteGAN at ratio 1, seed by seed: 36 cells; every cell
         # trains the real-only cell's steps (EPOCH_SIZE real). A cell takes 17-48 min of one core, by machine
         # (benchmarks/study/README.md); ratio 25 is left to the full scale.
         : "${SWEEP_PLAN:=wastegan,semanticgan:0,1,2.5,5,10:0,1,2 no_limc,no_genxl,no_guard:1:0,1,2}" ;;
  quick) : "${SEG_SCALE:=32}" "${CROP:=32}" "${GAN_SUFFIX:=}" "${GAN_STEPS:=4}" "${GAN_BATCH:=2}" "${N_TRAIN:=6}" "${N_VAL:=2}" "${N_TEST:=4}" \
           "${N_LAB:=3}" "${RATIOS:=0,1}" "${SEEDS:=0}" "${SEG_PRESET:=tiny}" "${EPOCHS:=1}" "${RUNS:=4}" \
           "${PAPER_ONLY_RUNS:=2}" "${WORK:=out/study_quick}" "${THREADS:=1}" "${WORKERS:=2}" ;;
  # gpu: the paper's setting on CUDA GPUs: 256² patches of frames at short side 256, 160 k GAN steps at
  # batch 8 (GAN_STEPS=40000 runs a quarter of them), all ratios up to 25 at three seeds, the paper presets.
  gpu)   : "${SEG_SCALE:=256}" "${CROP:=256}" "${GAN_SUFFIX:=}" "${GAN_STEPS:=160000}" "${GAN_BATCH:=8}" \
           "${N_TRAIN:=100}" "${N_VAL:=40}" "${N_TEST:=300}" "${N_LAB:=100}" "${RATIOS:=0,1,2.5,5,10,25}" \
           "${SEEDS:=0,1,2}" "${SEG_PRESET:=default}" "${RUNS:=58}" "${PAPER_ONLY_RUNS:=10}" \
           "${WORK:=out/study_gpu}" "${THREADS:=2}" "${WORKERS:=2}" "${CHECKPOINT_EVERY:=2000}" \
           "${DEVICE:=cuda}" ;;
  *) echo "SCALE must be 'full', 'cpu', 'quick' or 'gpu', got '$SCALE'" >&2; exit 2 ;;
esac
: "${EPOCHS:=$($PY -c "from wastegan.seg.train import load_preset; print(load_preset('$SEG_PRESET').epochs)")}"
# Segmenter epoch: "all" (every real and synthetic patch: a ratio-r cell trains (1 + r) x the real-only steps,
# the paper's protocol) or "real" (the real frames' patch count drawn from the mixed pool: every cell trains
# the same steps, so a gain of augmentation is not a gain of longer training; the cpu scale's default)
: "${EPOCH_SIZE:=all}"
if [ "$EPOCH_SIZE" != all ] && [ "$EPOCH_SIZE" != real ]; then echo "EPOCH_SIZE must be 'all' or 'real', got '$EPOCH_SIZE'" >&2; exit 2; fi
: "${DEVICE:=cpu}"                            # --device of GAN training, generation and the sweep (cpu: as measured)
: "${GPUS:=1}"                                # > 1: GANs and sweep cells as Ray tasks over that many GPUs
: "${NPROC:=1}"                               # > 1: each GAN trained by torchrun on NPROC GPUs (GAN_BATCH global)
: "${GPUS_PER_CELL:=1}"                       # GPUs per sweep cell / GAN run with GPUS > 1 (0.5: two per GPU)
: "${BENCH_GAN_JSON:=$WORK/bench_gan_$DEVICE.json}"
: "${DOCS:=$WORK/docs}"                       # quick runs never touch the repository's docs/
if [ "$GAN_SUFFIX" = _cpu ]; then : "${GANS:=wastegan semanticgan no_limc no_genxl no_guard}"
else : "${GANS:=wastegan semanticgan no_limc no_genxl}"; fi
: "${N_UNLABELED:=$((4 * N_TRAIN))}"          # unlabeled plant frames for semanticGAN's image discriminator
: "${SEED:=0}"                                # data, GAN and protocol seed
: "${RENDER_JOBS:=2}"                         # render the plant splits and the other sets as that many jobs (1 or 2)
: "${KID_N:=1000}"                            # images per set for KID (capped at the set sizes)
: "${CHECKPOINT_EVERY:=50}"                   # GAN checkpoint interval (steps): an interruption loses little
: "${TRIAL_BUDGET:=300}"                      # seconds per robot trial before it is stopped
# The tuned operating point of every learned robot segmenter: sim tune on scenes of another protocol seed
# (validation), keeping the trial with the best A_G among those with FPR <= FPR_LIMIT; then the same trials
# as the default operating point, so A_C / A_G compare at equal FPR. TUNE_TRIALS=0 skips it.
: "${FPR_LIMIT:=0.1}" "${TUNE_SEED:=$((SEED + 1000))}"
if [ "$SCALE" = quick ]; then : "${TUNE_TRIALS:=2}" "${TUNE_RUNS:=2}" "${TUNE_PAPER_ONLY:=1}"
else : "${TUNE_TRIALS:=12}" "${TUNE_RUNS:=12}" "${TUNE_PAPER_ONLY:=10}"; fi
# GAN training overrides of the presets' train section (empty: the preset's own value).
: "${GAN_LR:=}" "${GAN_LR_MAPPING:=}" "${GAN_EMA:=}" "${GAN_SAMPLE_EVERY:=}"
# The sweep as space-separated SOURCES:RATIOS:SEEDS groups (comma lists); default: every GAN at every
# ratio and seed. Cells shared by groups (the real-only ones) train once.
: "${SWEEP_PLAN:=${GANS// /,}:$RATIOS:$SEEDS}"
# The weights every GAN's pairs are drawn from (its sampler file, `gan export`): ema or raw, and whether the
# mask prior correction (argmax class shares matched to the real train split) is applied. SAMPLER_<gan>
# overrides one GAN, e.g. SAMPLER_semanticgan=raw (the 6000-step CPU semanticGAN's EMA generator drew
# washed-out images and no metal; its training weights were better on every figure, docs/gan/).
: "${SAMPLER_WEIGHTS:=ema}" "${SAMPLER_PRIOR:=1}"
# Where the robot segmenters (and the generators' sampler files) are shipped as the demo's models.
if [ "$SCALE" = quick ] || [ "$SCALE" = gpu ]; then : "${SHIP:=}"; else : "${SHIP:=models/segmenters}"; fi
: "${SHIP_GANS:=${SHIP:+models/gans}}"
: "${UNTIL:=report}"                          # gans / sweep: stop after that stage (split a run across jobs)
# Robot trials of some roles only (space-separated: no_aug wastegan semanticgan oracle), while other jobs
# still train the rest: trains no sweep cell, runs those roles' trials, tuning and tuned trials, then stops
# before the report. The trial folders resume and merge, so the final plain run adds only the missing roles.
: "${TRIAL_ROLES:=}"
# A work folder restored from a pack whose frames this machine renders with other bytes (the same scenes; the
# renderer's floating point differs across CPUs): ALLOW_DATA_DRIFT=1 goes on and records the difference in
# WORK/data_drift.jsonl, which the report cites. Unset, such a folder is refused.
: "${ALLOW_DATA_DRIFT:=0}"
export OMP_NUM_THREADS=$THREADS OMP_WAIT_POLICY=PASSIVE

PLANT=$WORK/data/plant
LAB=$WORK/data/lab
SWEEP=$WORK/sweep
FIRST_SEED=${SEEDS%%,*}
# Every ratio of the plan, for the report and the synthetic set size.
RATIOS=$($PY -c "
plan = '$SWEEP_PLAN'.split()
print(','.join(f'{r:g}' for r in sorted({float(r) for g in plan for r in g.split(':')[1].split(',')})))")
MAX_RATIO=$($PY -c "print(max(float(r) for r in '$RATIOS'.split(',')))")
N_GEN=$($PY -c "print(max(1, round($MAX_RATIO * $N_TRAIN)))")
mkdir -p "$WORK/presets" "$WORK/quality" "$WORK/logs"
TIMINGS=$WORK/timings.jsonl

stage() {  # NAME CMD...: run CMD and append its wall seconds to timings.jsonl
  local name=$1; shift
  local t0 t1
  t0=$(date +%s.%N)
  echo "== $name" >&2
  "$@"
  t1=$(date +%s.%N)
  printf '{"stage": "%s", "seconds": %.1f, "finished": "%s"}\n' "$name" "$($PY -c "print($t1 - $t0)")" \
    "$(date -Iseconds)" >> "$TIMINGS"
}

# The settings of this run, for the report (rewritten each run: the latest invocation's settings).
$PY - "$WORK/study.json" <<EOF
import sys
from wastegan.atomic import write_json
write_json(sys.argv[1], {
    "scale": "$SCALE", "seg_scale": $SEG_SCALE, "crop": $CROP, "gan_presets": [g + "$GAN_SUFFIX" for g in "$GANS".split()],
    "gan_steps": $GAN_STEPS, "gan_batch": $GAN_BATCH, "unlabeled_frames": $N_UNLABELED,
    "gans": "$GANS".split(), "frames": {"plant_train": $N_TRAIN, "plant_val": $N_VAL, "plant_test": $N_TEST,
                                        "lab_test": $N_LAB},
    "synthetic_pairs": $N_GEN, "ratios": [float(r) for r in "$RATIOS".split(",")],
    "seeds": [int(s) for s in "$SEEDS".split(",")], "seed": $SEED, "seg_preset": "$SEG_PRESET",
    "seg_epochs": $EPOCHS, "seg_epoch_size": "$EPOCH_SIZE", "trial_runs": $RUNS, "paper_only_runs": $PAPER_ONLY_RUNS, "kid_n": $KID_N,
    "tuning": {"fpr_limit": $FPR_LIMIT, "seed": $TUNE_SEED, "trials": $TUNE_TRIALS, "runs_per_trial": $TUNE_RUNS,
               "paper_only_runs": $TUNE_PAPER_ONLY},
    "threads": $THREADS, "workers": $WORKERS, "device": "$DEVICE", "gpus": $GPUS, "nproc": $NPROC,
    "sweep_plan": [{"sources": g.split(":")[0].split(","), "ratios": [float(r) for r in g.split(":")[1].split(",")],
                    "seeds": [int(s) for s in g.split(":")[2].split(",")]} for g in "$SWEEP_PLAN".split()],
    "gan_train_overrides": {k: float(v) for k, v in (("lr_g", "$GAN_LR"), ("lr_d", "$GAN_LR"),
                            ("lr_mapping", "$GAN_LR_MAPPING"), ("ema_decay", "$GAN_EMA")) if v},
    "command": "SCALE=$SCALE WORK=$WORK bash benchmarks/study/reproduce.sh",
})
EOF

# --- 0. the GPU projection: expected time per stage from measured GPU step times ----------------------
if [ "$SCALE" = gpu ]; then
  if [ ! -f "$BENCH_GAN_JSON" ]; then
    gan_presets=$(for g in $GANS; do printf '%s,' "$g$GAN_SUFFIX"; done)
    $PY benchmarks/bench_gan.py --device "$DEVICE" --presets "${gan_presets%,}" --train-resolution "$CROP" \
        --batch "$GAN_BATCH" --train-steps 5 --json "$BENCH_GAN_JSON" > "$WORK/logs/bench_gan.log" \
      || echo "no GPU measurement: bench_gan.py --device $DEVICE failed (see $WORK/logs/bench_gan.log)" >&2
  fi
  $PY benchmarks/study/project_gpu.py --study "$WORK/study.json" --gan-json "$BENCH_GAN_JSON" \
      ${BENCH_SEG_JSON:+--seg-json "$BENCH_SEG_JSON"} --gpus "$GPUS" --json "$WORK/projection.json" \
    | tee "$WORK/projection.md"
fi

# Jobs of a split run (UNTIL=sweep ...) share the data, the GANs' pairs and the KID results: each job renders
# (or checks), draws and scores them in turn under a blocking lock on the work folder, so two jobs started
# together wait for each other instead of one failing on a dataset folder's own lock; the later one then
# finds everything done.
shared_lock() { exec 9>"$WORK/.shared_stages.lock"; flock 9; }
shared_unlock() { flock -u 9; exec 9>&-; }

# --- 1. data ----------------------------------------------------------------------------------------
render_plant() {  # the labeled plant splits (one dataset root: one render at a time)
  stage render_plant_train $WG data render --domain plant --split train --n "$N_TRAIN" --seed "$SEED" --out "$PLANT"
  stage render_plant_val $WG data render --domain plant --split val --n "$N_VAL" --seed "$SEED" --out "$PLANT"
  stage render_plant_test $WG data render --domain plant --split test --n "$N_TEST" --seed "$SEED" --out "$PLANT"
}
# The unlabelled plant frames feed semanticGAN's training only: once it has finished (a run carried from
# another machine), they are not rendered again (about a quarter of the data stage).
gan_steps_done() {  # NAME: the training steps that GAN's finished run recorded (0: none)
  $PY -c "import json,pathlib; p=pathlib.Path('$WORK/gan/$1/summary.json'); \
print(json.loads(p.read_text())['steps'] if p.is_file() else 0)"
}
NEED_UNLABELED=0
for gan in $GANS; do
  if [ "$gan" = semanticgan ] && [ "$(gan_steps_done "$gan")" -lt "$GAN_STEPS" ]; then NEED_UNLABELED=1; fi
done
render_others() {  # lab test and the unlabelled plant frames (two other roots)
  stage render_lab_test $WG data render --domain lab --split test --n "$N_LAB" --seed "$SEED" --out "$LAB"
  if [ "$NEED_UNLABELED" = 1 ]; then
    stage render_plant_unlabeled $WG data render --domain plant --split train --n "$N_UNLABELED" --seed "$((SEED + 7))" \
        --out "$WORK/data/plant_unlabeled"
  fi
}
shared_lock
if [ "$RENDER_JOBS" -gt 1 ]; then  # the two groups side by side: about half the wall time on two cores
  render_plant & plant_job=$!
  render_others & others_job=$!
  wait "$plant_job"; wait "$others_job"
else
  render_plant; render_others
fi
$WG data check "$PLANT"
$WG data check "$LAB"
not_rendered=(); [ "$NEED_UNLABELED" = 1 ] || not_rendered=(--not-rendered data/plant_unlabeled/train)
[ "$ALLOW_DATA_DRIFT" = 1 ] && not_rendered+=(--allow-drift)
$PY benchmarks/study/carry.py verify --work "$WORK" "${not_rendered[@]}"  # a run carried from another machine: the same frames?
shared_unlock

# --- 5a. the segmenter preset and the real-only cell (its encoder is the KID feature network) --------
SEG_YAML=$WORK/presets/segmenter.yaml
$PY - "$SEG_YAML" <<EOF
import sys
from wastegan.config import save_yaml
from wastegan.seg.train import load_preset
save_yaml(load_preset("$SEG_PRESET", scale=$SEG_SCALE, crop=$CROP, epochs=$EPOCHS, epoch_size="$EPOCH_SIZE"),
          sys.argv[1])
EOF
sweep() {  # SOURCES RATIOS SEEDS (comma lists)
  local sources=() name
  for name in ${1//,/ }; do sources+=(--synthetic "$name=$WORK/synthetic/$name"); done
  local spread=(); [ "$GPUS" -gt 1 ] && spread=(--executor ray --gpus-per-cell "$GPUS_PER_CELL")
  $WG seg sweep --real "$PLANT" "${sources[@]}" --ratios "$2" --seeds "$3" --test "lab=$LAB" \
      --preset "$SEG_YAML" --threads "$THREADS" --out "$SWEEP" --device "$DEVICE" "${spread[@]}"
}
stage sweep_real_only sweep "" 0 "$FIRST_SEED"
FEATURES=$(ls "$SWEEP"/cells/*/real/ratio_0/seed_"$FIRST_SEED"/best.pt | head -n 1)
# The feature network of the KID curve each GAN logs while it trains (default: the same one). A run that
# changes its segmenter recipe after some GANs have trained keeps theirs here, so every curve stays comparable.
: "${MONITOR_FEATURES:=$FEATURES}"
# Frames accepted with other bytes (ALLOW_DATA_DRIFT=1): how much does that move a carried result? The real-only
# seed-0 segmenter (carried whole) scored again on this machine's plant test, beside its carried test.json.
if [ -f "$WORK/data_drift.jsonl" ] && [ ! -f "$WORK/drift_check/metrics.json" ]; then
  shared_lock
  [ -f "$WORK/drift_check/metrics.json" ] || stage drift_check $WG seg eval --checkpoint "$FEATURES" --data "$PLANT" \
      --split test --device "$DEVICE" --out "$WORK/drift_check"
  shared_unlock
fi

# --- 2./3. GANs and their synthetic sets ------------------------------------------------------------
if [ $((GAN_BATCH % NPROC)) -ne 0 ]; then echo "GAN_BATCH=$GAN_BATCH is not a multiple of NPROC=$NPROC" >&2; exit 2; fi
GAN_RANK_BATCH=$((GAN_BATCH / NPROC))        # train.batch_size is per process under torchrun
PLAN=$WORK/presets/gan_runs.yaml; echo "runs:" > "$PLAN"
sampler_flags() {  # NAME: the `gan export` weights and prior flags configured for that GAN
  local weights_var="SAMPLER_$1" weights
  weights=${!weights_var:-$SAMPLER_WEIGHTS}
  printf '%s\n' --weights "$weights"
  if [ "$SAMPLER_PRIOR" = 1 ] && [ "$weights" = ema ]; then printf '%s\n' --mask-prior "$PLANT"; fi
}
generate() {  # NAME: export the GAN's sampler file (weights and prior as configured), then draw its pairs
  local flags
  mapfile -t flags < <(sampler_flags "$1")
  shared_lock
  [ -f "$WORK/gan/$1/sampler.pt" ] || stage "gan_export_$1" $WG gan export --checkpoint "$WORK/gan/$1/checkpoint.pt" \
      "${flags[@]}" --out "$WORK/gan/$1/sampler.pt"
  stage "gan_generate_$1" $WG gan generate --checkpoint "$WORK/gan/$1/sampler.pt" --n "$N_GEN" \
      --out "$WORK/synthetic/$1" --seed "$SEED" --device "$DEVICE"
  shared_unlock
}
for gan in $GANS; do
  preset=$WORK/presets/gan_$gan.yaml   # the named preset at the study's scale and patch size
  $PY - "$gan" "$preset" <<EOF
import sys
from wastegan.config import save_yaml
from wastegan.gan.config import load_preset
train = {"batch_size": $GAN_RANK_BATCH, "checkpoint_every": $CHECKPOINT_EVERY,
         "sample_every": int("$GAN_SAMPLE_EVERY" or max($CHECKPOINT_EVERY, $GAN_STEPS // 4))}
train.update({k: float(v) for k, v in (("lr_g", "$GAN_LR"), ("lr_d", "$GAN_LR"), ("lr_mapping", "$GAN_LR_MAPPING"),
                                       ("ema_decay", "$GAN_EMA")) if v})
save_yaml(load_preset(sys.argv[1] + "$GAN_SUFFIX", {"model": {"resolution": $CROP, "scale": $SEG_SCALE},
                                                    "train": train}), sys.argv[2])
EOF
  run=$WORK/gan/$gan
  done_steps=$(gan_steps_done "$gan")
  unlabeled=""; [ "$gan" = semanticgan ] && unlabeled="--unlabeled $WORK/data/plant_unlabeled"
  if [ "$GPUS" -gt 1 ]; then  # trained below, all at once as Ray tasks
    printf '  - {out: "%s", data: "%s", steps: %s, preset: "%s", seed: %s, kid_features: "%s"%s}\n' "$run" "$PLANT" \
      "$GAN_STEPS" "$preset" "$SEED" "$MONITOR_FEATURES" "${unlabeled:+, unlabeled: \"$WORK/data/plant_unlabeled\"}" >> "$PLAN"
    continue
  fi
  if [ "$done_steps" -lt "$GAN_STEPS" ]; then
    resume=""; [ -f "$run/checkpoint.pt" ] && resume="--resume"
    if [ "$NPROC" -gt 1 ]; then train=("${TORCHRUN:-.venv/bin/torchrun}" --standalone --nproc_per_node "$NPROC" -m wastegan_cli)
    else read -ra train <<< "$WG"; fi
    stage "gan_train_$gan" "${train[@]}" gan train --data "$PLANT" --preset "$preset" --steps "$GAN_STEPS" --out "$run" \
        --seed "$SEED" --kid-features "$MONITOR_FEATURES" --threads "$THREADS" --device "$DEVICE" $resume $unlabeled
  fi
  generate "$gan"
done
if [ "$GPUS" -gt 1 ]; then
  stage gan_train_all $WG gan train-many --plan "$PLAN" --executor ray --gpus-per-run "$GPUS_PER_CELL" --device "$DEVICE"
  for gan in $GANS; do generate "$gan"; done
fi
[ "$UNTIL" = gans ] && exit 0

# --- 4. GAN quality: KID vs plant test, plus the real-train reference --------------------------------
kid() {  # NAME ARGS...
  local name=$1; shift
  shared_lock
  [ -f "$WORK/quality/$name.json" ] || stage "kid_$name" $WG gan quality --real "$PLANT" --features "$FEATURES" \
      --n "$KID_N" --seed "$SEED" --out "$WORK/quality/$name.json" "$@"
  shared_unlock
}
kid real_train --synthetic "$PLANT" --synthetic-split train --scale "$SEG_SCALE" --crop "$CROP"
for gan in $GANS; do kid "$gan" --synthetic "$WORK/synthetic/$gan" --pair-consistency; done

# --- 5b. the full sweep -----------------------------------------------------------------------------
if [ -z "$TRIAL_ROLES" ]; then  # (a TRIAL_ROLES job leaves the cells to the jobs that train them)
  for group in $SWEEP_PLAN; do
    IFS=: read -r g_sources g_ratios g_seeds <<< "$group"
    stage "sweep_$g_sources" sweep "$g_sources" "$g_ratios" "$g_seeds"
  done
fi
[ "$UNTIL" = sweep ] && exit 0

# --- 6. selection by validation mIoU; 7. robot trials ------------------------------------------------
$PY benchmarks/study/collect_results.py select --work "$WORK" ${TRIAL_ROLES:+--roles "${TRIAL_ROLES// /,}"}
# Every role's segmenters, one per seed ("ROLE NAME=CHECKPOINT"; the oracle once), on the same scenes.
mapfile -t segmenters < <($PY -c "
import json
for role, info in json.load(open('$WORK/selection.json'))['roles'].items():
    for run in info['seeds']:
        print(f\"{role} {run['trial_name']}={run['checkpoint']}\")")
trial_args=(); for s in "${segmenters[@]}"; do trial_args+=(--segmenter "${s#* }"); done
stage trials $WG sim trials "${trial_args[@]}" --runs "$RUNS" --paper-only-runs "$PAPER_ONLY_RUNS" \
    --workers "$WORKERS" --seed "$SEED" --time-budget "$TRIAL_BUDGET" --out "$WORK/trials"

# --- 7b. tuned operating points (FPR <= FPR_LIMIT on the validation protocol seed), then their trials --
# One operating point per role, tuned with its first seed's segmenter and used by every seed's.
tuned_args=(); declare -A tuned_role=()
if [ "$TUNE_TRIALS" -gt 0 ]; then
  for s in "${segmenters[@]}"; do
    role=${s%% *}; spec=${s#* }; name=${spec%%=*}; ckpt=${spec#*=}
    [ "$role" = oracle ] && continue
    params=$WORK/tune/$role/best_params_fpr$FPR_LIMIT.yaml  # sim tune names it by --max-fpr (as %g)
    if [ -z "${tuned_role[$role]+set}" ]; then
      tuned_role[$role]=1
      stage "tune_$role" $WG sim tune --segmenter "$ckpt" --trials "$TUNE_TRIALS" --max-fpr "$FPR_LIMIT" \
          --runs-per-trial "$TUNE_RUNS" --paper-only-runs "$TUNE_PAPER_ONLY" --seed "$TUNE_SEED" \
          --workers "$WORKERS" --time-budget "$TRIAL_BUDGET" --out "$WORK/tune/$role" || true
      [ -f "$params" ] || echo "no operating point of $role met FPR <= $FPR_LIMIT on the validation scenes (see $WORK/tune/$role)" >&2
    fi
    if [ -f "$params" ]; then tuned_args+=(--segmenter "${name}_tuned=$ckpt" --segmenter-values "${name}_tuned=$params"); fi
  done
fi
if [ ${#tuned_args[@]} -gt 0 ]; then
  stage trials_tuned $WG sim trials "${tuned_args[@]}" --runs "$RUNS" --paper-only-runs "$PAPER_ONLY_RUNS" \
      --workers "$WORKERS" --seed "$SEED" --time-budget "$TRIAL_BUDGET" --out "$WORK/trials_tuned"
fi

if [ -n "$TRIAL_ROLES" ]; then echo "robot trials of $TRIAL_ROLES done; the report waits for every role" >&2; exit 0; fi

# --- 8. the report ----------------------------------------------------------------------------------
$PY benchmarks/study/collect_results.py report --work "$WORK" --docs "$DOCS"

# --- 9. the robot segmenters become the demo's models -------------------------------------------------
if [ -n "$SHIP" ]; then $PY benchmarks/study/write_card.py --work "$WORK" --out "$SHIP"; fi
if [ -n "$SHIP_GANS" ]; then  # the paper's two GANs (float16 weights), with the quality figures of their pairs on the cards
  for gan in wastegan semanticgan; do
    mapfile -t flags < <(sampler_flags "$gan")
    source_file=$WORK/gan/$gan/checkpoint.pt  # a run carried without it (carry.py): its sampler file, copied
    [ -f "$source_file" ] || source_file=$WORK/gan/$gan/sampler.pt
    $WG gan export --checkpoint "$source_file" "${flags[@]}" --half \
        --quality "$WORK/quality/$gan.json" --out "$SHIP_GANS/${gan}${GAN_SUFFIX}.pt" \
        --command "SCALE=$SCALE bash benchmarks/study/reproduce.sh   # stages gan_train_$gan, gan_export_$gan"
  done
fi
