#!/usr/bin/env bash
# One GPU session on a lent machine (see DEVELOPERS.md): unpack the carried Warp wheel,
# then run the CUDA check and the kernel benchmark, saving their output under $OUT.
# --quick (little device time left): the benchmark at the issue's main size only.
# --diag: after the benchmark, registers / local memory / store widths of the sampling
# kernels (cuda_diag.py), and Nsight Compute metrics where ncu is installed.
set -u
cp .gpu/b/* /tmp/wp/ && mkdir -p /tmp/site && cat /tmp/wp/part_* | xz -d -T0 | tar -C /tmp/site -xf - || exit 1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
mkdir -p "$out"
bench=(--repeats 5 --stream 10000x1000000)
diag=0
for arg in "$@"; do
    case $arg in
        --quick) bench=(--repeats 3 --sizes 1024x100000) ;;
        --diag) diag=1 ;;
    esac
done
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$out/gpu.txt"
date -u | tee -a "$out/gpu.txt"
python3 -c "import torch; print('torch', torch.__version__)" 2>&1 | tee -a "$out/gpu.txt"
timeout 90 python3 benchmarks/cuda_check.py 2>&1 | tee "$out/cuda_check.txt"
timeout 300 python3 benchmarks/bench_kernels.py --device cuda "${bench[@]}" --json "$out/gpu.json" \
    2>&1 | tee "$out/bench_gpu.txt"
if [ $diag = 1 ]; then
    timeout 120 python3 benchmarks/cuda_diag.py --ptx /tmp/ptx_cache 2>&1 | tee "$out/diag.txt"
    ncu=$(command -v ncu || ls /usr/local/cuda*/bin/ncu /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
    echo "ncu: ${ncu:-not installed}" | tee -a "$out/diag.txt"
    if [ -n "$ncu" ]; then
        metrics=gpu__time_duration.sum,dram__throughput.avg.pct_of_peak_sustained_elapsed,sm__throughput.avg.pct_of_peak_sustained_elapsed,smsp__inst_executed.sum,sm__warps_active.avg.pct_of_peak_sustained_active,l1tex__t_requests_pipe_lsu_mem_global_op_st.sum,l1tex__t_sectors_pipe_lsu_mem_global_op_st.sum,lts__t_sectors_op_write.sum,smsp__issue_active.avg.pct_of_peak_sustained_active
        for v in held:plain:0 held:vector:1 nlerp:plain:0 nlerp:vector:1 slerp:plain:0 slerp:vector:1 bezier:plain:0 bezier:vector:1; do
            echo "== $v" | tee -a "$out/diag.txt"
            timeout 60 "$ncu" --metrics $metrics -k regex:sample -c 1 \
                python3 benchmarks/cuda_diag.py --launch $v --repeats 1 2>&1 | grep -v "^==PROF==" | tail -14 | tee -a "$out/diag.txt"
        done
    fi
fi
