#!/usr/bin/env bash
# Every figure of the README's "Measured" section, one command after the other (about 120 minutes on a 2-core
# machine; the timing benchmarks first, while the machine is quiet). Each writes JSON plus a Markdown table into
# OUT (default results/all) and its console output into OUT/NAME.log.
#
#     bash scripts/measure_all.sh [OUT]
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-results/all}
DATASET=data/dataset
mkdir -p "$OUT"

measure() {  # NAME COMMAND...: run it, log it, say how long it took
    local name=$1
    shift
    echo "$name: started $(date +%T), load $(cut -d' ' -f1 /proc/loadavg)"
    local start=$SECONDS
    "$@" > "$OUT/$name.log" 2>&1
    echo "$name: exit $? after $((SECONDS - start)) s"
}

tigrasp=.venv/bin/tigrasp
measure bench_reconstruct $tigrasp bench reconstruct --dataset $DATASET --out "$OUT/bench_reconstruct.json"
measure bench_pipeline $tigrasp bench pipeline --dataset $DATASET --out "$OUT/bench_pipeline.json"
measure bench_service $tigrasp bench service --out "$OUT/bench_service.json"
measure bench_pipeline_withheld $tigrasp bench pipeline --dataset $DATASET --withhold-viewpoint \
    --out "$OUT/bench_pipeline_withheld.json"
measure bench_reconstruct_pairs $tigrasp bench reconstruct --dataset $DATASET --pair-views \
    --out "$OUT/bench_reconstruct_pairs.json"
measure eval_transfer $tigrasp eval transfer --dataset $DATASET --out "$OUT/eval_transfer.json"
measure eval_transfer_pairs $tigrasp eval transfer --dataset $DATASET --pair-views \
    --out "$OUT/eval_transfer_pairs.json"
for gripper in pg70 wsg50; do
    sweep=()
    [ $gripper = wsg50 ] && sweep=(--k-u-sweep 0.8)  # the K_u sweep is the paper's, with its hand
    for views in 1 2; do
        measure "eval_grasps_${gripper}_views$views" $tigrasp eval grasps --dataset $DATASET --gripper $gripper \
            "${sweep[@]}" --max-views $views --out "$OUT/eval_grasps_${gripper}_views$views.json"
        measure "eval_novel_${gripper}_views$views" $tigrasp eval novel --dataset $DATASET --gripper $gripper \
            --max-views $views --out "$OUT/eval_novel_${gripper}_views$views.json"
    done
    measure "eval_grasps_${gripper}_pairs" $tigrasp eval grasps --dataset $DATASET --gripper $gripper \
        "${sweep[@]}" --pair-views --out "$OUT/eval_grasps_${gripper}_pairs.json"
done
for views in 1 2; do
    measure "eval_novel_low_wsg50_views$views" $tigrasp eval novel --dataset $DATASET --gripper wsg50 \
        --elevation 5,15 --max-views $views --out "$OUT/eval_novel_low_wsg50_views$views.json"
done
for gripper in pg70 wsg50; do
    measure "sim_$gripper" $tigrasp sim --dataset $DATASET --trials 5 --gripper $gripper --out "$OUT/sim_$gripper.json"
    measure "frame_check_$gripper" .venv/bin/python scripts/frame_check.py --yaw 137 --height 0.75 \
        --gripper $gripper --compare
done
measure frame_check_camera_pg70 .venv/bin/python scripts/frame_check.py --camera-frame --gripper pg70 --compare
measure frame_check_camera_wsg50 .venv/bin/python scripts/frame_check.py --camera-frame --gripper wsg50 --compare
measure frame_check_far_no_table .venv/bin/python scripts/frame_check.py --far 1 --no-table --compare
measure frame_check_camera_no_table .venv/bin/python scripts/frame_check.py --camera-frame --no-table
measure frame_check_camera_table_in_cloud .venv/bin/python scripts/frame_check.py --camera-frame --no-table \
    --with-table
measure viewpoint_check .venv/bin/python scripts/viewpoint_check.py
measure selection_check .venv/bin/python scripts/selection_check.py
measure selection_check_whole_surface .venv/bin/python scripts/selection_check.py --whole-surface
measure frame_check_withheld .venv/bin/python scripts/frame_check.py --yaw 137 --height 0.75 --withhold-viewpoint \
    --compare
measure frame_check_camera_withheld .venv/bin/python scripts/frame_check.py --camera-frame --withhold-viewpoint \
    --compare
measure eval_transfer_withheld $tigrasp eval transfer --dataset $DATASET --modes class --methods default,icp \
    --withhold-viewpoint --out "$OUT/eval_transfer_withheld.json"
measure eval_grasps_wsg50_withheld $tigrasp eval grasps --dataset $DATASET --gripper wsg50 --k-u-sweep 0.8 \
    --withhold-viewpoint --out "$OUT/eval_grasps_wsg50_withheld.json"
measure eval_grasps_pg70_withheld $tigrasp eval grasps --dataset $DATASET --withhold-viewpoint \
    --out "$OUT/eval_grasps_pg70_withheld.json"
measure eval_transfer_pairs_withheld $tigrasp eval transfer --dataset $DATASET --pair-views --modes class \
    --methods default --withhold-viewpoint --out "$OUT/eval_transfer_pairs_withheld.json"
for gripper in pg70 wsg50; do
    measure "eval_novel_${gripper}_withheld" $tigrasp eval novel --dataset $DATASET --gripper $gripper \
        --withhold-viewpoint --out "$OUT/eval_novel_${gripper}_withheld.json"
done
for gripper in pg70 wsg50; do
    for fault in "noise-mm 0" "noise-mm 1.5" "noise-mm 3" "flying 0.03" "edge-flying 0.5"; do
        read -r option value <<< "$fault"
        measure "sensor_${gripper}_${option}_$value" .venv/bin/python scripts/sensor_check.py --gripper $gripper \
            "--$option" "$value"
        measure "sensor_${gripper}_${option}_${value}_dropped" .venv/bin/python scripts/sensor_check.py \
            --gripper $gripper "--$option" "$value" --drop-flying-pixels
    done
done
measure handle_yaw .venv/bin/python scripts/handle_yaw.py
measure scale_sweep .venv/bin/python scripts/scale_sweep.py
measure stability_check .venv/bin/python scripts/stability_check.py
measure sparse_check .venv/bin/python scripts/sparse_check.py
for gripper in pg70 wsg50; do
    for fault in "offset-mm 0" "offset-mm -5" "offset-mm -10" "offset-mm 5" "tilt-deg 3" "base-cut-mm 10"; do
        read -r option value <<< "$fault"
        for margin in 0.002 0.012; do
            measure "table_${gripper}_${option}_${value}_margin$margin" .venv/bin/python scripts/table_check.py \
                --gripper $gripper "--$option" "$value" --table-margin $margin
        done
    done
done
for gripper in pg70 wsg50; do
    for noise in 1.5 3; do
        measure "table_${gripper}_table-points_$noise" .venv/bin/python scripts/table_check.py --gripper $gripper \
            --table-points $noise
    done
done
for gripper in pg70 wsg50; do  # the object alone, no plane sent: the hand above its lowest point, or free
    measure "table_${gripper}_no-plane" .venv/bin/python scripts/table_check.py --gripper $gripper --no-plane
    measure "table_${gripper}_no-plane_no-imply" .venv/bin/python scripts/table_check.py --gripper $gripper \
        --no-plane --no-imply
done
for noise in 0.5 1.5 3; do
    measure "table_pg70_table-points_${noise}_no-plane" .venv/bin/python scripts/table_check.py \
        --table-points $noise --no-plane
done
measure table_pg70_table-points_0.5_no-plane_no-estimate .venv/bin/python scripts/table_check.py \
    --table-points 0.5 --no-plane --no-estimate
measure table_pg70_tilt-deg_-3 .venv/bin/python scripts/table_check.py --tilt-deg -3
measure table_pg70_base-cut-mm_20 .venv/bin/python scripts/table_check.py --base-cut-mm 20
