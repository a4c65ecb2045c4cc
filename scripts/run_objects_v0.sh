#!/bin/bash
# Reproduce docs/results.md on the real NeuTouch Objects-v0 release (the product path:
# zip -> bags with `lsn-ros convert` -> `lsn-ros crossval --bags`), then regenerate the doc.
#
#   bash scripts/run_objects_v0.sh [WORK_DIR]        (default /tmp/lsn_objects_v0)
#
# Epochs per model are set below (EPOCHS_*). Hybrid_LIF_GNN runs its default 50 epochs
# (one lr step, at 40) at the precision `--precision auto` picks (PRECISION_LIF): bf16 mixed
# precision where the CPU computes bf16 natively, fp32 elsewhere (emulated bf16 is ~9x
# slower; docs/precision.md). The records in docs/results.md ran bf16 on a CPU with native
# bf16: PRECISION_LIF=bf16 reproduces them bitwise. The SRM models run their full published 500
# epochs, TactileSGNet its 50 and CNN-3D its 200; the other comparison rows ran shortened
# (see docs/results.md "Runs").
# Long runs use `crossval --jobs 2`: two worker processes of one torch thread each (on a
# 2-core box one thread per process is fastest), then the fifth round on both cores.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/setup_env.sh"
W="${1:-/tmp/lsn_objects_v0}"
mkdir -p "$W" "$ROOT/docs/results"
EPOCHS_LIF=${EPOCHS_LIF:-50}   # = the default recipe
EPOCHS_SRM=${EPOCHS_SRM:-500}
EPOCHS_SHORT=${EPOCHS_SHORT:-15}  # TactileSGNet-MLP, temporal spiking GNN rows
PRECISION_LIF=${PRECISION_LIF:-auto}  # auto | fp32 | bf16 (lsn-ros crossval --precision)
if [ ! -d "$W/Ev-Objects" ]; then  # ../shared/data, $LSN_ROS_DATA or the fetch cache
  ZIP=$(lsn-ros data path ev-objects 2>/dev/null) || ZIP=$(lsn-ros data fetch ev-objects)
  unzip -q "$ZIP" -d "$W"
fi
[ -d "$W/bags/train" ] || lsn-ros convert tactilesgnet "$W/Ev-Objects" "$W/bags"
BAGS=("$W/bags/train" "$W/bags/test")
cv() {  # model epochs json [extra args]
  local m=$1 e=$2 j=$3; shift 3
  nice -n 5 lsn-ros crossval --bags "${BAGS[@]}" --threshold 0 --n-bins 250 \
    --cache-dir "$W/cache" --name Objects-v0 --model "$m" --splits 5 --epochs "$e" \
    --threads 1 --json "$j" "$@"
}
two() {  # model epochs name [extra args]: `crossval --jobs 2` (rounds {0,2} || {1,3}, then
  # round 4 on both cores; saves round 4)
  local m=$1 e=$2 n=$3; shift 3
  cv "$m" "$e" "$ROOT/docs/results/crossval_${n}.json" --jobs 2 --checkpoint "$W/${n}_r4.pt" \
    "$@" > "$W/cv_${n}.log" 2>&1
}
two hybrid_lif_gnn "$EPOCHS_LIF" hybrid_lif_gnn --precision "$PRECISION_LIF"
two hybrid_srm_fc "$EPOCHS_SRM" hybrid_srm_fc
two tactile_snn "$EPOCHS_SRM" tactile_snn
two location_tactile_snn "$EPOCHS_SRM" location_tactile_snn
two tactile_sgnet "$EPOCHS_LIF" tactile_sgnet
cv temporal_sgnn "$EPOCHS_SHORT" "$W/cv_tg_a.json" --rounds 0 1 > "$W/cv_tg_a.log" 2>&1 &
cv temporal_sgnn "$EPOCHS_SHORT" "$W/cv_tg_b.json" --rounds 2 3 > "$W/cv_tg_b.log" 2>&1 &
cv temporal_sgnn "$EPOCHS_SHORT" "$W/cv_tg_c.json" --rounds 4 > "$W/cv_tg_c.log" 2>&1 &
wait
lsn-ros crossval --merge "$W"/cv_tg_{a,b,c}.json --json "$ROOT/docs/results/crossval_temporal_sgnn.json"
# the strong linear anchor (closed-form, no epochs; replaces the old logreg row) on
# Objects-v0 and on the second dataset: its 18 hardest classes, derived from round 0's
# training part only (scripts/derive_hard_classes.py -> objects_v0_hard_classes.json)
HARD_JSON="$ROOT/docs/results/objects_v0_hard_classes.json"
[ -f "$HARD_JSON" ] || python "$ROOT/scripts/derive_hard_classes.py" "$W/Ev-Objects" --out "$HARD_JSON"
HARD=$(python -c "import json,sys; print(' '.join(map(str, json.load(open(sys.argv[1]))['hard_classes'])))" "$HARD_JSON")
cv anchor 0 "$ROOT/docs/results/crossval_anchor.json" > "$W/cv_anchor.log" 2>&1
nice -n 5 lsn-ros crossval --bags "${BAGS[@]}" --threshold 0 --n-bins 250 --cache-dir "$W/cache" \
  --name Objects-v0-hard18 --class-subset $HARD --model anchor --splits 5 --threads 1 \
  --json "$ROOT/docs/results/crossval_anchor_hard18.json" > "$W/cv_anchor_hard18.log" 2>&1
# both hybrids with their defaults on the second dataset (`crossval --jobs 2`)
for m in hybrid_lif_gnn hybrid_srm_fc; do
  extra=(); [ "$m" = hybrid_lif_gnn ] && extra=(--precision "$PRECISION_LIF")
  nice -n 5 lsn-ros crossval --bags "${BAGS[@]}" --threshold 0 --n-bins 250 \
    --cache-dir "$W/cache" --name Objects-v0-hard18 --class-subset $HARD --model "$m" \
    --splits 5 --jobs 2 "${extra[@]}" --json "$ROOT/docs/results/crossval_${m}_hard18.json" \
    > "$W/cv_${m}_hard18.log" 2>&1
done
two cnn3d 200 cnn3d
# the remaining comparison rows (run last, two processes at a time)
cv tactile_sgnet_mlp "$EPOCHS_SHORT" "$ROOT/docs/results/crossval_tactile_sgnet_mlp.json" > /dev/null 2>&1 &
cv gru_mlp 30 "$ROOT/docs/results/crossval_gru_mlp.json" > /dev/null 2>&1
cv recurrent_gnn 10 "$ROOT/docs/results/crossval_recurrent_gnn_linear.json" > /dev/null 2>&1
wait
for a in elu leaky_relu; do
  cv recurrent_gnn 10 "$ROOT/docs/results/crossval_recurrent_gnn_$a.json" \
    --model-arg activation=$a > /dev/null 2>&1 &
done
wait
# timestep-wise accuracy and energy of the last round's models, on that round's test split
for m in hybrid_lif_gnn hybrid_srm_fc; do
  lsn-ros eval --checkpoint "$W/${m}_r4.pt" --bags "${BAGS[@]}" --cache-dir "$W/cache" --heldout \
    --timestep-stride 10 --json "$ROOT/docs/results/eval_$m.json"
  lsn-ros energy --checkpoint "$W/${m}_r4.pt" --bags "${BAGS[@]}" --cache-dir "$W/cache" --heldout \
    --json "$ROOT/docs/results/energy_$m.json"
done
python "$ROOT/scripts/make_results.py"
